"""Quantities with units on the command line and in session files: ``12.5um``, ``5nm``, ``50ms``.

A bare number is refused (is ``5`` nm or um?): every length and time says its unit.
"""

from __future__ import annotations

import math
import re

from idmbench.errors import ConfigError

# decimal exponents, so "12.5um" is the float nearest to 12.5e-6 (no product rounding)
LENGTH_UNITS = {"m": 0, "cm": -2, "mm": -3, "um": -6, "µm": -6, "nm": -9, "pm": -12}
TIME_UNITS = {"s": 0, "ms": -3, "us": -6, "µs": -6}
ANGLE_UNITS = {"rad": 0, "mrad": -3, "urad": -6, "µrad": -6, "nrad": -9, "deg": None}
"""``deg`` is degrees (x pi / 180); the others decimal multiples of the radian."""
_NUMBER = re.compile(r"^\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*([a-zA-Zµ]*)\s*$")


def _parse(text: str, units: dict[str, int], what: str) -> float:
    m = _NUMBER.match(str(text))
    if not m:
        raise ConfigError(f"{what} {text!r}: expected a number with a unit ({', '.join(units)}), e.g. "
                          f"{_EXAMPLE.get(id(units), '50ms')}")
    value, unit = float(m.group(1)), m.group(2)
    if not unit:
        raise ConfigError(f"{what} {text!r}: give a unit ({', '.join(units)}), e.g. {m.group(1)}"
                          f"{_EXAMPLE_UNIT.get(id(units), 'ms')}")
    if unit not in units:
        raise ConfigError(f"{what} {text!r}: unknown unit {unit!r} (use {', '.join(units)})")
    if units[unit] is None:  # degrees
        return math.radians(value)
    out = float(f"{m.group(1)}e{units[unit]}") if "e" not in m.group(1).lower() else value * 10.0 ** units[unit]
    if not math.isfinite(out):
        raise ConfigError(f"{what} {text!r}: not a finite number")
    return out


_EXAMPLE = {id(LENGTH_UNITS): "12.5um", id(ANGLE_UNITS): "20urad"}
_EXAMPLE_UNIT = {id(LENGTH_UNITS): "um", id(ANGLE_UNITS): "urad"}


def parse_angle(text: str, what: str = "angle") -> float:
    """``'20urad'`` -> 2e-05, ``'0.05deg'`` -> 8.7266e-04 (rad). ConfigError names ``what`` otherwise."""
    return _parse(text, ANGLE_UNITS, what)


def parse_length(text: str, what: str = "length") -> float:
    """``'12.5um'`` -> 1.25e-05 (m). ConfigError names ``what`` for anything else."""
    return _parse(text, LENGTH_UNITS, what)


def parse_duration(text: str, what: str = "time") -> float:
    """``'50ms'`` -> 0.05 (s). ConfigError names ``what`` for anything else."""
    return _parse(text, TIME_UNITS, what)


def fmt_m(x: float | None) -> str:
    """A length in the unit a person reads best (nm / um / mm)."""
    if x is None or not math.isfinite(x):
        return "-"
    a = abs(x)
    if a < 1e-6:
        return f"{x * 1e9:.2f} nm"
    if a < 1e-3:
        return f"{x * 1e6:.4f} um"
    return f"{x * 1e3:.4f} mm"
