"""The planar stage's characterisation plan: which runs make each planar effect identifiable.

Short runs (tens of cycles each: the planar plant is slow to simulate in the fits), each with a
5 ms hold at the end (the noise floor). Actuators are numbered 1..3 at 90 / 210 / 330 deg; a
forward sawtooth (duty 0.95) on actuator i pushes the plate along its clockwise tangent t_i and
turns it clockwise (docs/planar.md).
"""

from __future__ import annotations

from dataclasses import dataclass

from idmbench.model.planar_drive import (
    ChannelSpec,
    PlanarDriveSpec,
    pair_move,
    rotation,
)

HOLD_S = 0.01
"""The hold at 0 V after each run, s: its settled part gives the noise floor."""


@dataclass(frozen=True)
class PlanarExperiment:
    """One run of the planar plan: its name (the recording's file stem), the drive, and why."""

    name: str
    spec: PlanarDriveSpec
    reveals: str = ""


def _alone(i: int, forward: bool, amp_v: float, freq_hz: float, cycles: int) -> PlanarDriveSpec:
    chans = [ChannelSpec("off", 0.0, freq_hz)] * 3
    chans[i - 1] = ChannelSpec("sawtooth", amp_v, freq_hz, 0.95 if forward else 0.05)
    return PlanarDriveSpec(tuple(chans), cycles, HOLD_S)  # type: ignore[arg-type]


def planar_plan(cycles: int = 12, fast_cycles: int = 16) -> tuple[PlanarExperiment, ...]:
    """The plan: each actuator alone forward and backward (100 V, 300 Hz), four pair moves, the two
    rotations, and each actuator forward again at 60 V, 600 Hz (the second amplitude / frequency)."""
    out = []
    for i in (1, 2, 3):
        for fwd in (True, False):
            out.append(PlanarExperiment(
                f"a{i}-{'fwd' if fwd else 'bwd'}-100V-300Hz", _alone(i, fwd, 100.0, 300.0, cycles),
                f"actuator {i} alone: its stroke d_{i} and stiffness k_{i} (mismatch), with the "
                f"{'backward' if fwd else 'forward'} run forward/backward friction and tilt"))
    for deg in (90, 270, 30, 210):
        out.append(PlanarExperiment(
            f"pair-{deg}deg-100V-300Hz", pair_move(deg, cycles=cycles, hold_s=HOLD_S),
            "two actuators: heading and step against the sum of the single ones; opposite pairs: tilt, "
            "direction-dependent friction, cable"))
    for sense in ("cw", "ccw"):
        out.append(PlanarExperiment(
            f"rot-{sense}-100V-300Hz", rotation(sense, 0.0, cycles=cycles, hold_s=HOLD_S),
            "pure rotation: the friction moment (pressure distribution), the coupled limit surface "
            "(a turning plate slides more easily), centre drift from mismatch"))
    for i in (1, 2, 3):
        out.append(PlanarExperiment(
            f"a{i}-fwd-60V-600Hz", _alone(i, True, 60.0, 600.0, fast_cycles),
            f"actuator {i} at the second amplitude and frequency: k_{i}, c_{i} and mu apart from d_{i}"))
    return tuple(out)


PLANAR_PLAN: tuple[PlanarExperiment, ...] = planar_plan()
"""The standard planar characterisation (15 runs, about 15,500 ticks in all)."""


def plan_index(plan: tuple[PlanarExperiment, ...]) -> dict:
    """``plan.json`` content: which run is which and what it reveals."""
    return {"plan": "idmbench characterize --stage planar", "stage": "planar", "experiments": [
        {"name": e.name, "cycles": e.spec.cycles, "hold_s": e.spec.hold_s, "reveals": e.reveals,
         "channels": [{"wave": c.wave, "amp_v": c.amp_v, "freq_hz": c.freq_hz, "duty": c.duty, "phase": c.phase}
                      for c in e.spec.channels]} for e in plan]}
