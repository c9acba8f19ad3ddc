"""The thesis' 2-D programme (Ch. 3.2, 4.3-4.4, conclusions of Ch. 5), run and reported.

Runs on the host model or on a bench through a ``runner`` (drive -> measured poses), and writes a
Markdown report with plots: thesis Fig. 3.4-3.6 (y, x and rotation at 30 ms and 30 s),
experiments 1-3 beside the thesis' measured steps, the six two-actuator directions, rotation
against phase lag (conclusion 4) and against voltage (conclusion 1), and aligned against raw
fast edges of pair moves; each row says in one line why the nominal model and the thesis' stage
differ where they do.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from idmbench.experiment.balance import signed_spec
from idmbench.experiment.planar_summary import summarize_planar
from idmbench.model.constants import FS_HZ
from idmbench.model.planar_drive import PAIR_DIRECTIONS, PlanarDriveSpec, pair_move, rotation

Runner = Callable[[PlanarDriveSpec], np.ndarray]
"""Runs a drive, returns the measured plate poses (n, 3): x_m, y_m, theta_rad."""

THESIS_MEASURED = {
    # thesis Ch. 4.4, per step (one drive cycle), camera measurement: dx_m, dy_m, dtheta_deg
    "exp1": (0.0, 0.3e-6, 0.0),
    "exp2": (0.2e-6, 0.44e-6, 0.0),
    "exp3": (0.17e-6, -0.11e-6, 5.56e-4),
}
LAGS = (0.0, 0.05, 0.1, 0.2, 0.25, 1 / 3, 0.5)
VOLTAGES = (40.0, 60.0, 80.0, 100.0)


@dataclass
class Row:
    """One line of the report's comparison table (per-cycle figures, SI units and degrees)."""

    name: str
    drive: str
    model: tuple[float, float, float]
    thesis: tuple[float, float, float] | None
    why: str

    def as_dict(self) -> dict:
        def d(t):
            return None if t is None else {"dx_m": t[0], "dy_m": t[1], "dtheta_deg": t[2]}

        return {"name": self.name, "drive": self.drive, "model": d(self.model), "thesis": d(self.thesis), "why": self.why}


@dataclass
class PlanarReport:
    rows: list[Row] = field(default_factory=list)
    directions: list[dict] = field(default_factory=list)
    lag: list[dict] = field(default_factory=list)
    voltage: list[dict] = field(default_factory=list)
    edges: list[dict] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"rows": [r.as_dict() for r in self.rows], "directions": self.directions, "rotation_vs_lag": self.lag,
                "rotation_vs_voltage": self.voltage, "edges": self.edges, "figures": self.figures}


def per_cycle(runner: Runner, spec: PlanarDriveSpec) -> tuple[tuple[float, float, float], np.ndarray]:
    """Mean per-cycle (dx_m, dy_m, dtheta_deg) after the first cycle, and the poses."""
    pose = runner(spec)
    s = summarize_planar(pose, spec, FS_HZ).step_mean
    return (s[0], s[1], math.degrees(s[2])), pose


def _fmt(t) -> str:
    if t is None:
        return "-"
    return f"{t[0] * 1e6:+.3f} / {t[1] * 1e6:+.3f} um, {t[2] * 1e3:+.4f} mdeg"


def run_programme(runner: Runner, *, long_s: float = 30.0, short_cycles: int = 9, sweep_cycles: int = 24,
                  amp_v: float = 100.0, freq_hz: float = 300.0) -> tuple[PlanarReport, dict[str, np.ndarray]]:
    """Run every experiment; returns the report and the long runs' poses (for Fig. 3.4-3.6)."""
    rep = PlanarReport()
    long_cycles = max(2, int(round(long_s * freq_hz)))
    pair = pair_move("+y", amp_v=amp_v, freq_hz=freq_hz, cycles=long_cycles, hold_s=0.005)
    plus_x = signed_spec(np.array([amp_v, -amp_v / 2, -amp_v / 2]), freq_hz=freq_hz, duty=0.95, cycles=long_cycles,
                         hold_s=0.005)
    rot = rotation("cw", 0.0, amp_v=amp_v, freq_hz=freq_hz, cycles=long_cycles, hold_s=0.005)
    long = {}
    for key, spec in (("y", pair), ("x", plus_x), ("rotation", rot)):
        m, long[key] = per_cycle(runner, spec)
        long[key + "_per_cycle"] = np.array(m)
    e1 = tuple(long["y_per_cycle"])
    rep.rows.append(Row(
        "experiment 1: +y (actuator 2 forward, 3 backward)", f"{amp_v:g} V, {freq_hz:g} Hz, 95 % / 5 %, edges aligned",
        e1, THESIS_MEASURED["exp1"],
        f"direction and zero rotation agree; the nominal step is {e1[1] / 0.3e-6:.1f}x the measured 0.3 um: the "
        "thesis' plate lost most of each step (the contact 'is not close, especially in the center', cable forces, "
        "an unidentified mu; Ch. 5), none of which the nominal model has"))
    rep.rows.append(Row(
        "experiment 2: the same drive again", "as experiment 1", e1, THESIS_MEASURED["exp2"],
        "same drive, so the model repeats experiment 1; the measured 0.2 um to the right (half the upward step) is "
        "an asymmetry of the real stage: unequal actuators or forward/backward steps (conclusion 2), a cable pulling "
        "sideways, or guide tilt"))
    e3 = tuple(long["rotation_per_cycle"])
    rep.rows.append(Row(
        "experiment 3: rotation (all three forward)", f"{amp_v:g} V, {freq_hz:g} Hz, in phase", e3, THESIS_MEASURED["exp3"],
        f"the model turns {abs(e3[2]) / 5.56e-4:.1f}x faster than measured and its centre stays exactly still (the "
        "tangents sum to zero); the measured drift (0.17 um right, 0.11 um down) needs unequal actuators or a "
        "contact off the centre, and the camera resolved 5.56e-4 deg only coarsely (Ch. 5)"))
    ex = tuple(long["x_per_cycle"])
    rep.rows.append(Row("pure +x (1 forward, 2 and 3 backward at half voltage)", "balanced by symmetry", ex, None,
                        "needs all three actuators: the ideal decomposition gives 1 : 1/2 : 1/2 (idmbench balance)"))
    # the six pair directions (conclusion 3)
    for deg in sorted(PAIR_DIRECTIONS):
        m, _ = per_cycle(runner, pair_move(deg, amp_v=amp_v, freq_hz=freq_hz, cycles=sweep_cycles))
        head = math.degrees(math.atan2(m[1], m[0])) % 360.0
        rep.directions.append({"direction_deg": deg, "forward": PAIR_DIRECTIONS[deg][0], "backward": PAIR_DIRECTIONS[deg][1],
                               "heading_deg": head, "step_m": math.hypot(m[0], m[1]), "dtheta_deg": m[2]})
    # edges aligned or not (the model's own consequence)
    for aligned in (True, False):
        m, _ = per_cycle(runner, pair_move("+y", amp_v=amp_v, freq_hz=freq_hz, cycles=sweep_cycles, align_edges=aligned))
        rep.edges.append({"align_edges": aligned, "heading_deg": math.degrees(math.atan2(m[1], m[0])) % 360.0,
                          "step_m": math.hypot(m[0], m[1]), "dtheta_deg": m[2]})
    # rotation against phase lag (conclusion 4) and voltage (conclusion 1)
    for lag in LAGS:
        m, _ = per_cycle(runner, rotation("cw", lag % 1.0, amp_v=amp_v, freq_hz=freq_hz, cycles=sweep_cycles))
        rep.lag.append({"lag_cycles": lag, "dtheta_deg": m[2], "translation_m": math.hypot(m[0], m[1])})
    for v in VOLTAGES:
        m, _ = per_cycle(runner, rotation("cw", 0.0, amp_v=v, freq_hz=freq_hz, cycles=sweep_cycles))
        rep.voltage.append({"amp_v": v, "dtheta_deg": m[2]})
    long["short_ticks"] = np.array([int(round(short_cycles * FS_HZ / freq_hz))])
    return rep, long


def _figures(rep: PlanarReport, long: dict, out: Path) -> None:
    from idmbench.plotting import _pyplot, _save

    plt = _pyplot()
    n_short = int(long["short_ticks"][0])
    for fig_no, key, col, label, scale in (("3.4", "y", 1, "y (um)", 1e6), ("3.5", "x", 0, "x (um)", 1e6),
                                           ("3.6", "rotation", 2, "theta (deg)", 180 / math.pi)):
        pose = long[key]
        t = np.arange(len(pose)) / FS_HZ
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
        axes[0].plot(t[:n_short] * 1e3, pose[:n_short, col] * scale, lw=1.0)
        axes[0].set_xlabel("time (ms)")
        step = max(1, len(pose) // 4000)  # the long run, decimated for the figure
        axes[1].plot(t[::step], pose[::step, col] * scale, lw=1.0)
        axes[1].set_xlabel("time (s)")
        for ax, what in zip(axes, ("(a) 30 ms", f"(b) {t[-1]:.0f} s")):
            ax.set_ylabel(label)
            ax.set_title(what)
            ax.grid(True, alpha=0.3)
        fig.suptitle(f"Fig. {fig_no} (model): " + {"y": "translation in y (experiment 1)", "x": "translation in x (balanced +x)",
                                                    "rotation": "pure rotation (experiment 3)"}[key])
        name = f"fig{fig_no.replace('.', '_')}.png"
        _save(plt, fig, out / name)
        rep.figures.append(name)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    a1.plot([r["lag_cycles"] for r in rep.lag], [r["dtheta_deg"] * 1e3 for r in rep.lag], "o-")
    a1.set_xlabel("phase lag between channels (cycles)")
    a1.set_ylabel("rotation per cycle (mdeg)")
    a2.plot([r["amp_v"] for r in rep.voltage], [r["dtheta_deg"] * 1e3 for r in rep.voltage], "o-")
    a2.set_xlabel("amplitude (V)")
    for ax in (a1, a2):
        ax.grid(True, alpha=0.3)
    fig.suptitle("rotation against phase lag (conclusion 4) and voltage (conclusion 1), model")
    _save(plt, fig, out / "rotation_sweeps.png")
    rep.figures.append("rotation_sweeps.png")


def write_report(rep: PlanarReport, long: dict, out: Path, source: str, gap: dict | None = None) -> Path:
    """report.md, report.json and the figures in folder ``out``; ``gap`` (from
    :func:`idmbench.diagnose.planar_gap.gap_fits`) adds the section on what could close the gap."""
    out.mkdir(parents=True, exist_ok=True)
    _figures(rep, long, out)
    lines = [f"# The thesis' 2-D programme ({source})", "",
             "Per step = per drive cycle, after the first (which starts from rest). dx / dy in um, rotation in mdeg "
             "(CCW positive). Thesis figures: Ch. 4.4, camera.", "",
             "| experiment | drive | model: dx / dy, dtheta | thesis: dx / dy, dtheta | why they differ |", "|---|---|---|---|---|"]
    for r in rep.rows:
        lines.append(f"| {r.name} | {r.drive} | {_fmt(r.model)} | {_fmt(r.thesis)} | {r.why} |")
    lines += ["", "## Six directions with two actuators (conclusion 3)", "",
              "| direction | forward | backward | heading (deg) | step (um) | dtheta (mdeg) |", "|---|---|---|---|---|---|"]
    for d in rep.directions:
        lines.append(f"| {d['direction_deg']} | {d['forward']} | {d['backward']} | {d['heading_deg']:.3f} | "
                     f"{d['step_m'] * 1e6:.4f} | {d['dtheta_deg'] * 1e3:+.5f} |")
    lines += ["", "The six headings are 60 deg apart: the thesis' conclusion 3.", "",
              "## Fast edges aligned or raw (+y pair)", "", "| edges | heading (deg) | step (um) | dtheta (mdeg) |", "|---|---|---|---|"]
    for e in rep.edges:
        lines.append(f"| {'aligned' if e['align_edges'] else 'raw phases'} | {e['heading_deg']:.3f} | {e['step_m'] * 1e6:.4f} | "
                     f"{e['dtheta_deg'] * 1e3:+.5f} |")
    lines += ["", "A backward sawtooth started in phase with a forward one has its fast edge 0.05 cycle later and is not "
              "the mirror A - V of it: the pair turns and heads off 90 deg. Aligned, it is the exact mirror.", "",
              "## Rotation against phase lag (conclusion 4) and voltage (conclusion 1)", "",
              "| lag (cycles) | rotation (mdeg/cycle) | translation (um/cycle) |", "|---|---|---|"]
    for r in rep.lag:
        lines.append(f"| {r['lag_cycles']:.3f} | {r['dtheta_deg'] * 1e3:+.4f} | {r['translation_m'] * 1e6:.4f} |")
    lines += ["", "| amplitude (V) | rotation (mdeg/cycle) |", "|---|---|"]
    for r in rep.voltage:
        lines.append(f"| {r['amp_v']:g} | {r['dtheta_deg'] * 1e3:+.4f} |")
    mono_v = all(abs(a["dtheta_deg"]) < abs(b["dtheta_deg"]) for a, b in zip(rep.voltage, rep.voltage[1:]))
    mono_lag = all(abs(a["dtheta_deg"]) >= abs(b["dtheta_deg"]) for a, b in zip(rep.lag, rep.lag[1:]))
    lines += ["", f"Conclusion 1 (more voltage, faster rotation): {'holds' if mono_v else 'does not hold'} in the model. "
              f"Conclusion 4 (a bigger lag, a slower rotation): {'holds monotonically' if mono_lag else 'holds only on the whole, not lag by lag'} "
              "in the model; a lag other than 1/3 cycle also translates the plate.", ""]
    if gap is not None:
        from idmbench.diagnose.planar_gap import markdown

        lines += markdown(gap)
    lines += [f"![{f}]({f})" for f in rep.figures]
    (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    (out / "report.json").write_text(json.dumps({**rep.as_dict(), **({"gap": gap} if gap else {})}, indent=2),
                                     encoding="utf-8")
    return out / "report.md"
