"""The standard characterisation: experiments chosen so that every effect of the library is
identifiable from their recordings (docs/diagnosis.md has the table of what reveals what)."""

from __future__ import annotations

from idmbench.experiment.plan import Experiment
from idmbench.model.drive import WaveSpec


def _minor_loops() -> bytes:
    """0 -> 100 -> 40 -> 80 -> 20 -> 60 -> 0 V in ramps of 20 ms per 100 V: nested minor loops."""
    points = [0, 100, 40, 80, 20, 60, 0]
    codes = []
    for a, b in zip(points, points[1:]):
        n = max(2, int(abs(b - a) / 100 * 400))
        codes += [round((a + (b - a) * i / n) / 100 * 255) for i in range(n)]
    codes += [0] * 400
    return bytes(codes)


PLAN: tuple[Experiment, ...] = (
    Experiment("piezo-step-hold", "piezo", WaveSpec("square", 100.0, 3.0, 0.5, 1, hold_s=0.0),
               "creep (drift during the holds), amplifier bandwidth and slew limit (shape of the 100 V edges), d, k, c"),
    Experiment("piezo-small-steps", "piezo", WaveSpec("square", 20.0, 20.0, 0.5, 3, hold_s=0.0),
               "slew limit vs bandwidth: small edges are not slew-limited; k, c from the ringing"),
    Experiment("piezo-triangle", "piezo", WaveSpec("triangle", 100.0, 20.0, 0.5, 3, hold_s=0.0),
               "hysteresis (rising and falling branches differ), nonlinearity (curvature of both)"),
    Experiment("piezo-minor-loops", "piezo", WaveSpec("table", cycles=1, table=_minor_loops()),
               "hysteresis memory (nested minor loops), nonlinearity"),
    Experiment("idm-fwd-100V-300Hz", "idm", WaveSpec("sawtooth", 100.0, 300.0, 0.95, 40, hold_s=0.005),
               "mu; with the backward run: tilt / direction-dependent friction"),
    Experiment("idm-bwd-100V-300Hz", "idm", WaveSpec("sawtooth", 100.0, 300.0, 0.05, 40, hold_s=0.005),
               "mu; with the forward run: tilt / direction-dependent friction"),
    Experiment("idm-fwd-45V-300Hz", "idm", WaveSpec("sawtooth", 45.0, 300.0, 0.95, 30, hold_s=0.005),
               "amplitude sweep: static vs kinetic friction, slew limit (amplitude-dependent edges)"),
    Experiment("idm-fwd-60V-200Hz-d80", "idm", WaveSpec("sawtooth", 60.0, 200.0, 0.8, 30, hold_s=0.005),
               "a steeper ramp that sticks only just: static vs kinetic friction"),
    Experiment("idm-fwd-30V-200Hz-d70", "idm", WaveSpec("sawtooth", 30.0, 200.0, 0.7, 20, hold_s=0.005),
               "small drive near the breakaway: static vs kinetic friction"),
    Experiment("idm-fwd-100V-1000Hz", "idm", WaveSpec("sawtooth", 100.0, 1000.0, 0.95, 60, hold_s=0.005),
               "frequency sweep: amplifier bandwidth, viscous friction (fast slips)"),
    Experiment("idm-long-fwd", "idm", WaveSpec("sawtooth", 100.0, 600.0, 0.95, 200, hold_s=0.005),
               "long travel forward: cable force (step drifts with position)"),
    Experiment("idm-long-bwd", "idm", WaveSpec("sawtooth", 100.0, 600.0, 0.05, 200, hold_s=0.005),
               "long travel backward: cable force, tilt"),
)
