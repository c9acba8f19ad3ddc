"""Plots: the time-position graph of thesis Ch. 4.1.2 step 8, with the drive on a second axis."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from idmbench.errors import ConfigError
from idmbench.recording import Recording


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only; no display on lab servers and CI
    import matplotlib.pyplot as plt

    return plt


def check_plot_path(path: str | Path) -> Path:
    p = Path(path)
    if p.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise ConfigError(f"plot file {p}: use .png, .svg or .pdf")
    return p


def plot_recordings(recordings: Sequence[Recording], out: str | Path, title: str | None = None) -> Path:
    """Position (um) over time (ms) for each recording, drive voltage (V) on the right axis."""
    out = check_plot_path(out)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 4.8), constrained_layout=True)
    ax_v = ax.twinx()
    for i, rec in enumerate(recordings):
        color = f"C{i % 10}"
        label = rec.name or f"recording {i + 1}"
        ax.plot(rec.t_s * 1e3, rec.x_m * 1e6, color=color, lw=1.2, label=f"{label} ({rec.setup})")
        ax_v.plot(rec.t_s * 1e3, rec.drive_v, color=color, lw=0.6, alpha=0.35)
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("position (um)")
    ax_v.set_ylabel("drive voltage (V), faint")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize="small")
    ax.set_title(title or "time-position graph")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=120)
    except OSError as exc:
        raise ConfigError(f"cannot write plot {out}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return out
