"""The planar diagnosis on disk (``idmbench diagnose --report DIR`` on planar recordings): per
recording a PNG of the residual in x, y and R theta before (the refitted nominal model) and after
the selected effects, over the noise floor; ``report.md`` linking them (report.py's page) and
``diagnosis.json``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from idmbench.diagnose.planar import CANDIDATES, PlanarDiagnosis
from idmbench.diagnose.report import _safe, markdown, report_folder
from idmbench.model.constants import FS_HZ

AXES = ("x", "y", "R theta")


def write_planar_report(d: PlanarDiagnosis, out_dir: str | Path) -> Path:
    """Write ``report.md``, ``diagnosis.json`` and one PNG per recording into ``out_dir``; the page's path."""
    out, plt = report_folder(d, out_dir)
    after = " + ".join(c.name for c in d.selected)
    images = []
    for i, p in enumerate(d.preps):
        t = np.arange(p.n) / FS_HZ * 1e3
        r0, r1 = d.nominal.resid[i], d.final.resid[i]
        fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True, constrained_layout=True)
        for a, (ax, name) in enumerate(zip(axes, AXES)):
            ax.plot(t, r0[:, a] * 1e9, color="C3", lw=0.7,
                    label=f"nominal model (refitted): {np.sqrt(np.mean(r0[:, a] ** 2)) * 1e9:.3g} nm rms")
            if d.selected:
                ax.plot(t, r1[:, a] * 1e9, color="C2", lw=0.7,
                        label=f"with {after}: {np.sqrt(np.mean(r1[:, a] ** 2)) * 1e9:.3g} nm rms")
            ax.axhspan(-d.noise_floor_m * 1e9, d.noise_floor_m * 1e9, color="0.85", label="noise floor")
            ax.set_ylabel(f"residual {name} (nm)")
            ax.legend(fontsize="small", loc="best")
            ax.grid(alpha=0.3)
        axes[0].set_title(f"{p.name} (planar): model - measured, each axis' mean removed")
        axes[-1].set_xlabel("time (ms)")
        name = f"{i:02d}-{_safe(p.name)}.png"
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        images.append((p.name, name))
    page = out / "report.md"
    page.write_text(markdown(d, images, what=lambda n: CANDIDATES[n].what))
    return page
