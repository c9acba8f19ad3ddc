"""The identification experiments ``identify`` runs when it is given no recordings.

Piezo rig (base clamped, laser on the counter-mass): a step-and-hold (square wave), a triangle
and a sawtooth with fast edges, 0.3 s each: the steps and edges ring the rig (k, c), the holds
and the slow ramps give the gain d and the noise floor. IDM (slider measured): forward
(duty 0.95) and backward (duty 0.05) sawtooths at several amplitudes and frequencies, each
ending with a 10 ms hold at 0 V: the steps depend on mu through the stick/slip phases.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from idmbench.model.drive import WaveSpec


@dataclass(frozen=True)
class Experiment:
    name: str
    setup: str
    spec: WaveSpec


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


def run_plan(bench, save_dir: Path, plan: tuple[Experiment, ...] = PLAN,
             progress: Callable[[str, int, int], None] | None = None) -> list[Path]:
    """Run every experiment of ``plan`` on a connected bench; the recordings go to ``save_dir``.

    ``bench`` is an :class:`idmbench.experiment.bench.Bench` (real or emulated). Returns the
    recording paths in plan order. A fault stops the plan (the partial recording is kept).
    """
    from idmbench.experiment.bench import RunRequest

    save_dir = Path(save_dir)
    paths = []
    for i, ex in enumerate(plan):
        s = ex.spec
        req = RunRequest.from_options(wave=s.wave, amp_v=s.amp_v, freq_hz=s.freq_hz, duty=s.duty,
                                      cycles=s.cycles, hold_s=s.hold_s, table_file=None, setup=ex.setup,
                                      device_file=None, out=str(save_dir / f"{ex.name}.csv"), plot=None)
        if progress:
            progress(ex.name, i, len(plan))
        result = bench.run(req)
        paths.append(Path(result.out))
    if progress:
        progress("done", len(plan), len(plan))
    return paths


def record_on_model(profile, plan: tuple[Experiment, ...] = PLAN, source: str = "idmbench model") -> list:
    """The plan's recordings made by the host model of a bench (no link): for tests and benchmarks.

    ``profile`` is the :class:`~idmbench.model.profile.DeviceProfile` of the bench being
    emulated; the recordings are exactly what the emulator with that profile would record.
    """
    from idmbench.experiment.simulate import simulate_run
    from idmbench.model.constants import FS_HZ
    from idmbench.model.drive import codes_to_volts
    from idmbench.model.sensor import counts_to_m, encode_words
    from idmbench.recording import Recording

    from idmbench.ident._blas import single_threaded_blas

    recs = []
    n_opt = profile.sensor.optics_n
    for ex in plan:
        with single_threaded_blas():  # Plant construction: many tiny expm calls
            codes, counts = simulate_run(profile, ex.spec, ex.setup)
        meta = {"setup": ex.setup, "fs_hz": int(FS_HZ), "optics_n": n_opt, "source": source}
        recs.append(Recording(meta=meta, t_s=np.arange(len(codes)) / FS_HZ, drive_v=codes_to_volts(codes),
                              x_m=counts_to_m(counts, n_opt), extra={"da_code": codes, "word": encode_words(counts)},
                              name=ex.name))
    return recs
