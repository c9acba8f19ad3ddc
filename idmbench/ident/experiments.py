"""The identification experiments ``identify`` runs when it is given no recordings.

Piezo rig (base clamped, laser on the counter-mass): a step-and-hold (square wave), a triangle
and a sawtooth with fast edges, 0.3 s each: the steps and edges ring the rig (k, c), the holds
and the slow ramps give the gain d and the noise floor. IDM (slider measured): forward
(duty 0.95) and backward (duty 0.05) sawtooths at several amplitudes and frequencies, each
ending with a 10 ms hold at 0 V: the steps depend on mu through the stick/slip phases.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

from idmbench.experiment import plan as _plan
from idmbench.experiment.plan import Experiment
from idmbench.model.drive import WaveSpec

PLAN: tuple[Experiment, ...] = (
    Experiment("piezo-step", "piezo", WaveSpec("square", amp_v=60.0, freq_hz=20.0, duty=0.5, cycles=6, hold_s=0.0)),
    Experiment("piezo-triangle", "piezo", WaveSpec("triangle", amp_v=100.0, freq_hz=50.0, duty=0.5, cycles=15, hold_s=0.0)),
    Experiment("piezo-sawtooth", "piezo", WaveSpec("sawtooth", amp_v=100.0, freq_hz=300.0, duty=0.95, cycles=90, hold_s=0.0)),
    Experiment("idm-fwd-100V-300Hz", "idm", WaveSpec("sawtooth", amp_v=100.0, freq_hz=300.0, duty=0.95, cycles=40, hold_s=0.01)),
    Experiment("idm-bwd-100V-300Hz", "idm", WaveSpec("sawtooth", amp_v=100.0, freq_hz=300.0, duty=0.05, cycles=40, hold_s=0.01)),
    Experiment("idm-fwd-70V-300Hz", "idm", WaveSpec("sawtooth", amp_v=70.0, freq_hz=300.0, duty=0.95, cycles=40, hold_s=0.01)),
    Experiment("idm-bwd-70V-300Hz", "idm", WaveSpec("sawtooth", amp_v=70.0, freq_hz=300.0, duty=0.05, cycles=40, hold_s=0.01)),
    Experiment("idm-fwd-100V-1000Hz", "idm", WaveSpec("sawtooth", amp_v=100.0, freq_hz=1000.0, duty=0.95, cycles=40, hold_s=0.01)),
    Experiment("idm-bwd-100V-1000Hz", "idm", WaveSpec("sawtooth", amp_v=100.0, freq_hz=1000.0, duty=0.05, cycles=40, hold_s=0.01)),
    Experiment("idm-fwd-85V-150Hz", "idm", WaveSpec("sawtooth", amp_v=85.0, freq_hz=150.0, duty=0.95, cycles=40, hold_s=0.01)),
)
"""3 piezo-rig recordings of 0.3 s and 7 IDM recordings (about 1.85 s of bench time in all)."""


def default_save_dir() -> Path:
    """``runs/<time>-identify`` (a new folder per call)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")[:-3]
    return Path("runs") / f"{stamp}-identify"


def run_plan(bench, save_dir: Path, plan: tuple[Experiment, ...] = PLAN, progress=None) -> list[Path]:
    """Run the identification plan on a connected bench (see :func:`idmbench.experiment.plan.run_plan`)."""
    return _plan.run_plan(bench, save_dir, plan, progress)


def record_on_model(profile, plan: tuple[Experiment, ...] = PLAN, source: str = "idmbench model") -> list:
    """The identification plan recorded by the host model of ``profile`` (tests, benchmarks)."""
    return _plan.record_on_model(profile, plan, source)
