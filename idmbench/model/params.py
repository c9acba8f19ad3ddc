"""Nominal parameters of the 1-D IDM bench (thesis eq. 2.1, Table 3.1, Table 4.1)."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

SETUPS = ("idm", "piezo")
"""``idm``: slider on the guide, the laser measures the slider (x1).
``piezo``: identification rig (thesis Fig. 2.3), piezo base clamped, the laser measures the
counter-mass on the piezo (x2)."""


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the drive chain and the stick-slip plant (SI units).

    Attributes
    ----------
    M : slider mass, kg
    m : counter-mass, kg
    k : piezo stiffness, N/m
    c : piezo damping, N s/m
    mu : Coulomb friction coefficient of the slider on the guide, -
    g : gravity, m/s^2 (normal force is (M + m) g)
    d : piezo free extension per volt, m/V (Burleigh PZL-015: 10 um at 100 V)
    amp_cutoff_hz : amplifier first-order low-pass corner, Hz
    """

    M: float = 0.25
    m: float = 0.05
    k: float = 1e7
    c: float = 200.0
    mu: float = 0.3
    g: float = 9.81
    d: float = 1e-7
    amp_cutoff_hz: float = 10_000.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool):
                raise ValueError(f"plant.{f.name} must be a number, got {v!r}")
        for name in ("M", "m", "k", "d", "amp_cutoff_hz", "g"):
            if getattr(self, name) <= 0:
                raise ValueError(f"plant.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("c", "mu"):
            if getattr(self, name) < 0:
                raise ValueError(f"plant.{name} must be >= 0, got {getattr(self, name)!r}")

    @property
    def normal_force_n(self) -> float:
        """Normal force of slider plus counter-mass on the guide, N."""
        return (self.M + self.m) * self.g

    def with_(self, **changes: float) -> "PlantParams":
        """Copy with some parameters changed."""
        return replace(self, **changes)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))
