"""The host's own model of the bench: the same run as on the device, without a link."""

from __future__ import annotations

import numpy as np

from idmbench.model.bench import BenchModel
from idmbench.model.constants import FS_HZ, V_MAX
from idmbench.model.drive import WaveSpec, codes_to_volts, da_codes
from idmbench.model.profile import DeviceProfile
from idmbench.model.sensor import counts_to_m, encode_words
from idmbench.recording import Recording


def simulate_run(profile: DeviceProfile, spec: WaveSpec, setup: str, substeps: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """DA codes and position-register counts of a whole run, exactly as the emulator makes them."""
    codes = da_codes(spec, 0, None, FS_HZ)
    bench = BenchModel(profile, setup, substeps)
    return codes, bench.step(codes)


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
    bench = BenchModel(profile, setup, substeps)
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
