"""The host's own model of the bench: the same run as on the device, without a link."""

from __future__ import annotations

from typing import Iterator

import numpy as np

from idmbench.experiment.pipeline import prefetched, single_threaded_blas
from idmbench.model.bench import BenchModel
from idmbench.model.constants import FS_HZ, V_MAX
from idmbench.model.drive import WaveSpec, codes_to_volts, da_codes
from idmbench.model.profile import DeviceProfile
from idmbench.model.sensor import counts_to_m, encode_words
from idmbench.recording import Recording


SIM_CHUNK_TICKS = 1 << 14
"""Ticks simulated at a time by :func:`simulate_run_chunks` (0.8 s of bench time: short enough
for the recording of one chunk to overlap the simulation of the next)."""


def bench_model(profile: DeviceProfile, setup: str, substeps: int = 8) -> BenchModel:
    """The bench model of a profile, built with one BLAS thread (its small matrix exponentials
    cost 100x more with OpenBLAS's threads on a busy machine)."""
    with single_threaded_blas():
        return BenchModel(profile, setup, substeps)


def simulate_run_chunks(profile: DeviceProfile, spec: WaveSpec, setup: str, substeps: int = 8,
                        chunk: int = SIM_CHUNK_TICKS) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """:func:`simulate_run` a chunk at a time: (DA codes, their volts, counts) of consecutive
    ticks, the same values bit for bit (the model is chunk invariant), memory bounded by the
    chunk. The codes (and volts) of the next chunks are made on a worker thread while the plant runs."""
    moves, sense = run_in_stages(profile, spec, setup, substeps, chunk)
    for codes, volts, x in moves:
        yield codes, volts, sense(x)


def run_in_stages(profile: DeviceProfile, spec: WaveSpec, setup: str, substeps: int = 8, chunk: int = SIM_CHUNK_TICKS):
    """:func:`simulate_run_chunks` as two stages: (chunks of (DA codes, volts, the plant's measured
    coordinate in m), ``sense``) where ``sense(x)`` gives a chunk's counts (the laser). Sensing
    each chunk once, in order, gives the counts of :func:`simulate_run_chunks`, on whichever
    thread: the plant, the only sequential part, need not wait for the laser's noise stream."""
    bench = bench_model(profile, setup, substeps)
    total = spec.total_ticks(FS_HZ)
    drives = (_with_volts(da_codes(spec, start, min(chunk, total - start), FS_HZ)) for start in range(0, total, chunk))
    return _moves(bench, drives), bench.sense


def _moves(bench, drives) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    for codes, volts in prefetched(drives):  # made ahead on a worker thread
        yield codes, volts, bench.move(volts)


def _with_volts(codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return codes, codes_to_volts(codes)


def simulate_run(profile: DeviceProfile, spec: WaveSpec, setup: str, substeps: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """DA codes and position-register counts of a whole run, exactly as the emulator makes them."""
    codes = da_codes(spec, 0, None, FS_HZ)
    return codes, bench_model(profile, setup, substeps).step(codes)


def drive_to_codes(drive_v: np.ndarray, da_code: np.ndarray | None = None) -> np.ndarray | None:
    """The DA codes behind a recorded drive, when it is an 8-bit DA drive; else None.

    A ``da_code`` column is taken as is; otherwise drive_v values within 0.1 mV of a code's
    voltage (our CSV keeps 4 decimals) are snapped to that code.
    """
    if da_code is not None:
        return np.asarray(np.rint(da_code), dtype=np.uint8)
    codes = np.rint(np.asarray(drive_v) / V_MAX * 255.0)
    if np.all((codes >= 0) & (codes <= 255)) and np.all(np.abs(codes_to_volts(codes) - drive_v) <= 1e-4 + 1e-12):
        return codes.astype(np.uint8)
    return None


def simulate_drive(profile: DeviceProfile, rec: Recording, setup: str | None = None, substeps: int = 8) -> Recording:
    """Replay a recording's drive through the model; returns the model's recording of it."""
    setup = setup or rec.setup
    bench = bench_model(profile, setup, substeps)
    codes = drive_to_codes(rec.drive_v, rec.extra.get("da_code"))
    volts = codes_to_volts(codes) if codes is not None else np.asarray(rec.drive_v, dtype=np.float64)
    counts = bench.step_volts(volts)
    extra = {"word": encode_words(counts)}
    if codes is not None:
        extra = {"da_code": codes, **extra}
    meta = {"source": "idmbench sim --drive", "replayed": rec.name, "setup": setup, "fs_hz": int(FS_HZ),
            "optics_n": profile.sensor.optics_n}
    return Recording(meta=meta, t_s=np.arange(len(volts)) / FS_HZ, drive_v=volts,
                     x_m=counts_to_m(counts, profile.sensor.optics_n), extra=extra, name=f"{rec.name}-sim")


def planar_bench_model(profile: DeviceProfile, substeps: int | None = None):
    """The planar bench model of a profile, built with one BLAS thread (as :func:`bench_model`)."""
    from idmbench.model.planar_bench import PlanarBenchModel

    with single_threaded_blas():
        return PlanarBenchModel(profile, substeps)


def simulate_planar_run_chunks(profile: DeviceProfile, spec, substeps: int | None = None,
                               chunk: int = SIM_CHUNK_TICKS) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """:func:`simulate_planar_run` a chunk at a time: DA codes (n, 3), their volts (n, 3) and
    laser counts (n, 3) of consecutive ticks, bit for bit those of the whole run (the planar
    model is chunk invariant, as the emulator's streaming relies on), memory bounded by the chunk."""
    moves, sense = planar_run_in_stages(profile, spec, substeps, chunk)
    for codes, volts, poses in moves:
        yield codes, volts, sense(poses)


def planar_run_in_stages(profile: DeviceProfile, spec, substeps: int | None = None, chunk: int = SIM_CHUNK_TICKS):
    """:func:`run_in_stages` of the planar stage: chunks of (DA codes, volts, true poses (n, 3)) and
    ``sense(poses)``, the chunk's laser counts (n, 3) (each chunk once, in order)."""
    from idmbench.model.planar_drive import planar_da_codes

    bench = planar_bench_model(profile, substeps)
    total = spec.total_ticks(FS_HZ)
    drives = (_with_volts(planar_da_codes(spec, start, min(chunk, total - start), FS_HZ)) for start in range(0, total, chunk))
    return _moves(bench, drives), bench.sense


def simulate_planar_run(profile: DeviceProfile, spec, substeps: int | None = None):
    """DA codes (n, 3), laser counts (n, 3) and measured poses (n, 3) of a whole planar run, exactly
    as the emulator makes them."""
    from idmbench.model.planar_drive import planar_da_codes
    from idmbench.model.planar_sensor import counts_to_pose

    codes = planar_da_codes(spec, 0, None, FS_HZ)
    counts = planar_bench_model(profile, substeps).step(codes)
    return codes, counts, counts_to_pose(counts, profile.planar_laser, profile.sensor.optics_n)


def simulate_planar_drive(profile: DeviceProfile, rec, substeps: int | None = None):
    """Replay a planar recording's three drive columns through the model; returns the model's recording."""
    from idmbench.model.planar_sensor import counts_to_pose
    from idmbench.recording import PlanarRecording, raw_columns

    cols = [drive_to_codes(rec.drive_v[:, i], rec.extra.get(f"da{i + 1}_code")) for i in range(3)]
    if all(c is not None for c in cols):
        codes = np.column_stack(cols)
        volts = codes_to_volts(codes)
    else:
        codes, volts = None, np.asarray(rec.drive_v, dtype=np.float64)
    counts = planar_bench_model(profile, substeps).step_volts(volts)
    extra = raw_columns(encode_words(counts), codes if codes is not None else np.zeros(counts.shape, np.uint8))
    if codes is None:  # a drive that is not 8-bit DA codes has no DA columns
        extra = {k: v for k, v in extra.items() if not k.startswith("da")}
    g = profile.planar_laser
    meta = {"stage": "planar", "source": "idmbench sim --drive", "replayed": rec.name, "fs_hz": int(FS_HZ),
            "optics_n": profile.sensor.optics_n, "laser_baseline_m": g.baseline_m, "laser_mirror_offset_m": g.mirror_offset_m}
    for key in ("cycles", "hold_s", "align_edges", "move") + tuple(f"ch{i}_{k}" for i in (1, 2, 3)
                                                                 for k in ("wave", "amp_v", "freq_hz", "duty", "phase", "table_ticks")):
        if key in rec.meta:
            meta[key] = rec.meta[key]
    return PlanarRecording(meta=meta, t_s=np.arange(len(volts)) / FS_HZ, drive_v=volts,
                           pose=counts_to_pose(counts, g, profile.sensor.optics_n), extra=extra, name=f"{rec.name}-sim")
