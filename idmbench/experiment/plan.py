"""Experiment plans: named runs executed in order on a bench, one recording each.

Used by ``identify`` (its identification experiments) and ``characterize`` (the standard set
that makes every effect of the library identifiable). ``record_on_model`` makes the same
recordings with the host model, exactly as the emulator with that profile would.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from idmbench.model.drive import WaveSpec


@dataclass(frozen=True)
class Experiment:
    """One run of a plan: a name (the recording's file stem), the setup, the drive, and why."""

    name: str
    setup: str
    spec: WaveSpec
    reveals: str = ""


def run_plan(bench, save_dir: Path, plan: tuple[Experiment, ...],
             progress: Callable[[str, int, int], None] | None = None) -> list[Path]:
    """Run every experiment of ``plan`` on a connected bench; recordings go to ``save_dir``.

    ``bench`` is an :class:`idmbench.experiment.bench.Bench`. Returns the recording paths in plan
    order. A fault stops the plan (its partial recording is kept, the ones before are complete).
    """
    from idmbench.experiment.bench import RunRequest

    save_dir = Path(save_dir)
    save_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, ex in enumerate(plan):
        s = ex.spec
        req = RunRequest.from_options(wave=s.wave, amp_v=s.amp_v, freq_hz=s.freq_hz, duty=s.duty,
                                      cycles=s.cycles, hold_s=s.hold_s, table_file=None, table=s.table, setup=ex.setup,
                                      device_file=None, out=str(save_dir / f"{ex.name}.csv"), plot=None)
        if progress:
            progress(ex.name, i, len(plan))
        result = bench.run(req)
        paths.append(Path(result.out))
    if progress:
        progress("done", len(plan), len(plan))
    return paths


def write_plan_index(save_dir: Path, plan: tuple[Experiment, ...], what: str) -> Path:
    """``plan.json`` beside the recordings: which experiment is which and what it reveals."""
    index = {"plan": what, "experiments": [
        {"name": e.name, "setup": e.setup, "wave": e.spec.wave, "amp_v": e.spec.amp_v, "freq_hz": e.spec.freq_hz,
         "duty": e.spec.duty, "cycles": e.spec.cycles, "hold_s": e.spec.hold_s, "reveals": e.reveals} for e in plan]}
    p = Path(save_dir) / "plan.json"
    p.write_text(json.dumps(index, indent=2))
    return p


def record_on_model(profile, plan: tuple[Experiment, ...], source: str = "idmbench model") -> list:
    """The plan's recordings made by the host model of a bench (no link): for tests and benchmarks."""
    from idmbench.experiment.simulate import simulate_run
    from idmbench.model.constants import FS_HZ
    from idmbench.model.drive import codes_to_volts
    from idmbench.model.sensor import counts_to_m, encode_words
    from idmbench.recording import Recording

    recs = []
    n_opt = profile.sensor.optics_n
    for ex in plan:
        codes, counts = simulate_run(profile, ex.spec, ex.setup)
        s = ex.spec
        meta = {"setup": ex.setup, "fs_hz": int(FS_HZ), "optics_n": n_opt, "source": source, "wave": s.wave,
                "amp_v": s.amp_v, "freq_hz": s.freq_hz, "duty": s.duty, "cycles": s.cycles, "hold_s": s.hold_s}
        recs.append(Recording(meta=meta, t_s=np.arange(len(codes)) / FS_HZ, drive_v=codes_to_volts(codes),
                              x_m=counts_to_m(counts, n_opt), extra={"da_code": codes, "word": encode_words(counts)},
                              name=ex.name))
    return recs
