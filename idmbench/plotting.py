"""Plots: the time-position graph of thesis Ch. 4.1.2 step 8, with the drive on a second axis, and
the planar stage's x-y path and rotation over time (thesis Fig. 3.4-3.6)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from idmbench.errors import ConfigError
from idmbench.recording import PlanarRecording, Recording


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
    return _save(plt, fig, out)


def _save(plt, fig, out: Path) -> Path:
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=120)
    except OSError as exc:
        raise ConfigError(f"cannot write plot {out}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return out


def plot_planar(recordings: Sequence[PlanarRecording], out: str | Path, title: str | None = None) -> Path:
    """Planar runs: the x-y path of the plate centre (um, equal axes), x and y (um) and theta
    (mdeg) over time (ms), recordings overlaid (thesis Fig. 3.4-3.6)."""
    import math

    out = check_plot_path(out)
    plt = _pyplot()
    fig = plt.figure(figsize=(11, 5.2), constrained_layout=True)
    grid = fig.add_gridspec(2, 2, width_ratios=(1, 1.4))
    ax_xy = fig.add_subplot(grid[:, 0])
    ax_t = fig.add_subplot(grid[0, 1])
    ax_th = fig.add_subplot(grid[1, 1], sharex=ax_t)
    for i, rec in enumerate(recordings):
        color = f"C{i % 10}"
        label = rec.name or f"recording {i + 1}"
        ms = rec.t_s * 1e3
        ax_xy.plot(rec.x_m * 1e6, rec.y_m * 1e6, color=color, lw=1.2, label=label)
        ax_t.plot(ms, rec.x_m * 1e6, color=color, lw=1.0, label=f"{label}: x")
        ax_t.plot(ms, rec.y_m * 1e6, color=color, lw=1.0, ls="--", label=f"{label}: y")
        ax_th.plot(ms, rec.theta_rad * 180e3 / math.pi, color=color, lw=1.0, label=label)
    ax_xy.set_xlabel("x (um)")
    ax_xy.set_ylabel("y (um)")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_title("path of the plate centre")
    ax_t.set_ylabel("x (solid), y (dashed) (um)")
    ax_th.set_ylabel("theta (mdeg, CCW)")
    ax_th.set_xlabel("time (ms)")
    for ax in (ax_xy, ax_t, ax_th):
        ax.grid(True, alpha=0.3)
    ax_xy.legend(loc="best", fontsize="small")
    fig.suptitle(title or "planar stage: x-y path and rotation")
    return _save(plt, fig, out)
