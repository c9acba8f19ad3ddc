"""Tracked poses: from pixels to metres, the poses CSV (``#`` metadata header like recordings),
the JSON summary, and the plot."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from idmbench.camera.track import FramePose
from idmbench.errors import CameraError

COLUMNS = ("frame", "t_s", "x_m", "y_m", "theta_deg", "x_se_m", "y_se_m", "theta_se_deg", "ok")


def pose_rows(poses: Sequence[FramePose], pixel_size_m: float, times_s: Sequence[float | None]) -> list[dict[str, Any]]:
    """One dict per frame in object-space units (m, deg)."""
    rows = []
    for p, t in zip(poses, times_s):
        rows.append({"frame": p.frame, "t_s": t, "x_m": p.x_px * pixel_size_m, "y_m": p.y_px * pixel_size_m,
                     "theta_deg": math.degrees(p.theta_rad), "x_se_m": p.x_se_px * pixel_size_m,
                     "y_se_m": p.y_se_px * pixel_size_m, "theta_se_deg": math.degrees(p.theta_se_rad),
                     "ok": int(p.ok), "reason": p.reason})
    return rows


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.9e}"
    return str(v)


def write_poses_csv(path: str | os.PathLike, rows: list[dict[str, Any]], meta: dict[str, Any]) -> Path:
    p = Path(path)
    lines = [f"# {k}: {v}" for k, v in meta.items()]
    lines.append(",".join(COLUMNS))
    for r in rows:
        lines.append(",".join(_fmt(r[c]) for c in COLUMNS))
    tmp = p.with_name(p.name + ".partial")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
        os.replace(tmp, p)
    except OSError as exc:
        raise CameraError(f"cannot write {p}: {exc.strerror or exc}") from None
    return p


def summary(rows: list[dict[str, Any]], names: Sequence[str], cycles: float | None, pixel_size_m: float,
            freq_hz: float | None = None) -> dict[str, Any]:
    """Totals (first to last good frame), per-cycle steps when the cycle count is known, precision.

    With the drive frequency ``freq_hz`` and frame times, the cycles are those between the first
    and the last good frame; else ``cycles`` (the run's count) is taken as spanned by them.
    """
    good = [r for r in rows if r["ok"]]
    if freq_hz and len(good) >= 2 and good[0].get("t_s") is not None and good[-1].get("t_s") is not None:
        cycles = (float(good[-1]["t_s"]) - float(good[0]["t_s"])) * float(freq_hz)
    failed = [{"frame": r["frame"], "name": names[r["frame"]] if r["frame"] < len(names) else "", "reason": r["reason"]}
              for r in rows if not r["ok"]]
    out: dict[str, Any] = {"frames": len(rows), "ok_frames": len(good), "pixel_size_m": pixel_size_m,
                           "failed": failed}
    if len(good) >= 2:
        last = good[-1]
        out["total"] = {"dx_m": last["x_m"], "dy_m": last["y_m"], "dtheta_deg": last["theta_deg"],
                        "dx_se_m": last["x_se_m"], "dy_se_m": last["y_se_m"], "dtheta_se_deg": last["theta_se_deg"]}
        if cycles:
            out["per_step"] = {"cycles": cycles, "dx_m": last["x_m"] / cycles, "dy_m": last["y_m"] / cycles,
                               "dtheta_deg": last["theta_deg"] / cycles, "dx_se_m": last["x_se_m"] / cycles,
                               "dy_se_m": last["y_se_m"] / cycles, "dtheta_se_deg": last["theta_se_deg"] / cycles}
        se = np.array([[r["x_se_m"], r["y_se_m"], r["theta_se_deg"]] for r in good[1:]])
        out["precision"] = {"median_x_se_m": float(np.median(se[:, 0])), "median_y_se_m": float(np.median(se[:, 1])),
                            "median_theta_se_deg": float(np.median(se[:, 2]))}
    return out


def laser_at_frames(rec, frame_meta: list[dict[str, Any]]) -> np.ndarray:
    """The laser's plate pose over each frame's exposure (its mean, as the camera integrates it),
    relative to frame 0: (frames, 3) [x_m, y_m, theta_rad]; NaN where the recording has no such ticks."""
    out = np.full((len(frame_meta), 3), np.nan)
    for i, m in enumerate(frame_meta):
        t0, n = int(m["tick"]), int(m.get("exposure_ticks", 1))
        if 0 <= t0 and t0 + n <= len(rec):
            out[i] = rec.pose[t0 : t0 + n].mean(axis=0)
    return out - out[0]


def compare_with_laser(rows: list[dict[str, Any]], laser: np.ndarray) -> dict[str, Any]:
    """Camera minus laser per frame (good frames with laser data): rms and worst, and in standard errors."""
    good = [(r, laser[r["frame"]]) for r in rows if r["ok"] and np.all(np.isfinite(laser[r["frame"]]))][1:]
    if not good:
        return {"frames": 0}
    d = np.array([[r["x_m"] - l[0], r["y_m"] - l[1], math.radians(r["theta_deg"]) - l[2]] for r, l in good])
    se = np.array([[r["x_se_m"], r["y_se_m"], math.radians(r["theta_se_deg"])] for r, _ in good])
    z = np.abs(d) / np.where(se > 0, se, np.inf)
    return {"frames": len(good), "rms_m": [float(np.sqrt(np.mean(d[:, 0] ** 2))), float(np.sqrt(np.mean(d[:, 1] ** 2)))],
            "rms_theta_rad": float(np.sqrt(np.mean(d[:, 2] ** 2))), "worst_in_se": float(z.max()),
            "within_3_se": float(np.mean(np.all(z <= 3, axis=1)))}


def plot_poses(rows: list[dict[str, Any]], out: str | os.PathLike, title: str | None = None,
               laser: np.ndarray | None = None) -> Path:
    """x and y (um) and theta (mdeg) per frame (over time when known), failed frames marked;
    with ``laser`` (:func:`laser_at_frames`), the laser's x, y, theta overlaid."""
    from idmbench.plotting import _pyplot, check_plot_path

    out = check_plot_path(out)
    plt = _pyplot()
    has_t = all(r["t_s"] is not None for r in rows)
    t = np.array([r["t_s"] if has_t else r["frame"] for r in rows], dtype=float)
    fig, (ax, ax_t) = plt.subplots(2, 1, figsize=(9, 6), sharex=True, constrained_layout=True)
    for key, label in (("x_m", "x"), ("y_m", "y")):
        v = np.array([r[key] for r in rows]) * 1e6
        se = np.array([r[key.replace("_m", "_se_m")] for r in rows]) * 1e6
        ax.errorbar(t, v, yerr=se, marker=".", lw=1, label=label)
    th = np.array([r["theta_deg"] for r in rows]) * 1e3
    ax_t.errorbar(t, th, yerr=np.array([r["theta_se_deg"] for r in rows]) * 1e3, marker=".", lw=1, color="C2",
                  label="camera")
    if laser is not None:
        ax.plot(t, laser[:, 0] * 1e6, "k+", ms=8, label="laser x")
        ax.plot(t, laser[:, 1] * 1e6, "kx", ms=6, label="laser y")
        ax_t.plot(t, np.degrees(laser[:, 2]) * 1e3, "k+", ms=8, label="laser")
        ax_t.legend(loc="best", fontsize="small")
    bad = [i for i, r in enumerate(rows) if not r["ok"]]
    for a in (ax, ax_t):
        for i in bad:
            a.axvline(t[i], color="red", alpha=0.3, lw=1)
        a.grid(True, alpha=0.3)
    ax.set_ylabel("displacement (um)")
    ax.legend(loc="best", fontsize="small")
    ax_t.set_ylabel("rotation (mdeg, ccw)")
    ax_t.set_xlabel("time (s)" if has_t else "frame")
    ax.set_title(title or "camera track (failed frames in red)")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=120)
    except OSError as exc:
        raise CameraError(f"cannot write plot {out}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return out
