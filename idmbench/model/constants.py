"""Fixed constants of the bench hardware (thesis Ch. 4.1)."""

FS_HZ = 20_000
"""TMS320LF2407A timer interrupt rate, Hz (one tick = 50 us)."""

DT_S = 1.0 / FS_HZ
"""Tick length, s."""

DA_FULL_SCALE_V = 2.0
"""8-bit DA output at code 255, V (before the amplifier)."""

AMP_GAIN = 50.0
"""Piezo amplifier voltage gain (0..2 V in -> 0..100 V out)."""

V_MAX = DA_FULL_SCALE_V * AMP_GAIN
"""Piezo voltage at DA code 255, V."""

LAMBDA_M = 632.99135e-9
"""HP5517C laser wavelength, m."""

COMPENSATION = 0.9997288
"""Air compensation number (1 / index of refraction)."""

OPTICS_N = (64, 128, 256)
"""Allowed interferometer resolution factors: linear, plane-mirror, high-resolution optics."""

DEFAULT_OPTICS_N = 128


def count_m(optics_n: int) -> float:
    """Length of one position-register count, m."""
    return LAMBDA_M / optics_n * COMPENSATION
