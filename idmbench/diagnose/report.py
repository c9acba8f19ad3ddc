"""The diagnosis on disk: per-recording plots (measured vs nominal vs explained, residuals
before and after) and a Markdown page that links them, plus the JSON."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from idmbench.diagnose.engine import Diagnosis
from idmbench.errors import ConfigError
from idmbench.model.effects import LIBRARY


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name) or "recording"


def report_folder(d, out_dir: str | Path):
    """Create ``out_dir``, write ``diagnosis.json`` there; (the folder, pyplot on the Agg backend).
    Shared by the 1-D and the planar reports (planar_report.py)."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot write report to {out}: {exc.strerror or exc}") from None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "diagnosis.json").write_text(json.dumps(d.as_json(), indent=2, default=float))
    return out, plt


def write_report(d: Diagnosis, out_dir: str | Path) -> Path:
    """Write ``report.md``, ``diagnosis.json`` and one PNG per recording into ``out_dir``."""
    out, plt = report_folder(d, out_dir)
    images = []
    for i, p in enumerate(d.preps):
        t = np.arange(len(p.x)) / p.fs_hz * 1e3
        r0, r1 = d.nominal.resid[i], d.final.resid[i]
        x = p.x - np.mean(p.x)
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True, constrained_layout=True,
                                       gridspec_kw={"height_ratios": [2, 1]})
        ax1.plot(t, x * 1e6, color="k", lw=1.0, label="measured")
        ax1.plot(t, (x - r0) * 1e6, color="C3", lw=0.8, ls="--", label="nominal model (refitted)")
        if d.selected:
            ax1.plot(t, (x - r1) * 1e6, color="C2", lw=0.8, ls=":", label="with " + " + ".join(c.name for c in d.selected))
        ax1.set_ylabel("position (um)")
        ax1.legend(fontsize="small", loc="best")
        ax1.set_title(f"{p.name} ({p.setup})")
        ax1.grid(alpha=0.3)
        ax2.plot(t, r0 * 1e9, color="C3", lw=0.7, label=f"residual, nominal: {d.nominal.rms_of(i) * 1e9:.3g} nm rms")
        if d.selected:
            ax2.plot(t, r1 * 1e9, color="C2", lw=0.7, label=f"residual, explained: {d.final.rms_of(i) * 1e9:.3g} nm rms")
        disc = d.discovered
        if disc is not None and disc.found:
            rd = disc.resid[i]
            ax2.plot(t, rd * 1e9, color="C0", lw=0.7,
                     label=f"residual, with the discovered term: {float(np.sqrt(np.mean(rd * rd))) * 1e9:.3g} nm rms")
        ax2.axhspan(-d.noise_floor_m * 1e9, d.noise_floor_m * 1e9, color="0.85", label="noise floor")
        ax2.set_xlabel("time (ms)")
        ax2.set_ylabel("residual (nm)")
        ax2.legend(fontsize="small", loc="best")
        ax2.grid(alpha=0.3)
        name = f"{i:02d}-{_safe(p.name)}.png"
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        images.append((p.name, name))
    (out / "report.md").write_text(markdown(d, images))
    return out / "report.md"


def discovered_markdown(disc: dict) -> list[str]:
    """The "Discovered" section: a term outside the library (diagnose/discover.py)."""
    lines = ["## Discovered outside the library", ""]
    if not disc["found"]:
        return lines + [f"Nothing found: {disc['notes'][-1] if disc['notes'] else ''}", ""]
    lines += ["| term | equation | library | share of the residual |", "|---|---|---|---|"]
    for t in disc["terms"]:
        lines.append(f"| {t['name']} | {t['equation']} | {t['library']} | {t['contribution']:.0%} |")
    fit = disc["fit"]
    lines += ["", f"Re-simulated with the terms (k = {fit['k']:.5g} N/m, c = {fit['c']:.5g} N s/m, d = {fit['d']:.5g} m/V, "
              f"mu = {fit['mu']:.4g} refitted alongside): rms {disc['rms_before_m'] * 1e9:.4g} -> "
              f"{disc['rms_after_m'] * 1e9:.4g} nm; held-out residual (leave one recording out) x{disc['cv_ratio']:.2f}. "
              f"{disc['method']}.", ""]
    return lines


def markdown(d: Diagnosis, images: list[tuple[str, str]], what=lambda name: LIBRARY[name].what) -> str:
    """The report page; ``what(name)``: one line on a candidate (the planar stage has its own)."""
    j = d.as_json()
    lines = ["# Diagnosis", "", f"**Verdict: {j['verdict']}**", "",
             f"- noise floor: {j['noise_floor_m'] * 1e9:.3g} nm",
             f"- rms after refitting the nominal parameters: {j['rms_nominal_m'] * 1e9:.4g} nm",
             f"- rms with the selected effects: {j['rms_final_m'] * 1e9:.4g} nm"]
    if j.get("stage") == "planar":
        lines.append(f"- planar stage; residual: {j['residual']}")
    lines.append("")
    nf = j["nominal_fit"]
    lines += ["## Nominal refit", "", "| k (N/m) | c (N s/m) | d (m/V) | mu |", "|---|---|---|---|",
              f"| {nf['k']:.5g} | {nf['c']:.5g} | {nf['d']:.5g} | {nf['mu']:.5g} |", ""]
    if j["effects"]:
        lines += ["## Missing physics", "", "| effect | parameters | delta BIC | equivalent to | evidence |", "|---|---|---|---|---|"]
        for e in j["effects"]:
            ps = ", ".join(f"{k} = {v:.4g} +- {e['stderr'].get(k, float('nan')):.2g}" for k, v in e["params"].items())
            lines.append(f"| {e['name']} | {ps} | {e['delta_ic']:.1f} | {', '.join(e['equivalent_to']) or '-'} | {e['evidence']} |")
        lines.append("")
    if j.get("discovered"):
        lines += discovered_markdown(j["discovered"])
    lines += ["## Candidates", "", "| effect | what | rms (nm) | delta BIC | parameters |", "|---|---|---|---|---|"]
    for c in j["candidates"]:
        ps = ", ".join(f"{k} = {v:.4g}" for k, v in c["params"].items())
        lines.append(f"| {c['name']} | {what(c['name'])} | {c['rms_m'] * 1e9:.4g} | {c['delta_ic']:.1f} | {ps} |")
    lines += ["", "## Where", ""]
    lines += [f"- {p}" for p in j["patterns"]]
    lines += [f"- **{loc['recording']}** ({loc['t_start_s']:.4f}-{loc['t_end_s']:.4f} s): {loc['what']}" for loc in j["locations"]]
    if j["warnings"]:
        lines += ["", "## Warnings", ""] + [f"- {w}" for w in j["warnings"]]
    lines += ["", "## Recordings", "", "| recording | setup | rms nominal (nm) | rms final (nm) |", "|---|---|---|---|"]
    for name, r in j["recordings"].items():
        lines.append(f"| {name} | {r['setup']} | {r['rms_nominal_m'] * 1e9:.4g} | {r['rms_final_m'] * 1e9:.4g} |")
    lines += [""] + [f"### {name}\n\n![{name}]({img})\n" for name, img in images]
    return "\n".join(lines) + "\n"
