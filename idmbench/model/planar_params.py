"""Nominal parameters of the planar (2-D, three-actuator) stage (thesis eq. 3.3-3.6, Table 3.1).

Geometry (thesis Fig. 3.1, the conventions of ../shared/design-notes.md section 2b): plate
coordinates x, y (m) and theta (rad, counter-clockwise positive). Actuator i sits at angle phi_i
and radius R_i (``r``); its counter-mass moves along the clockwise tangent
t_i = (sin(phi_i + theta), -cos(phi_i + theta)). A forward sawtooth on actuator i pushes the
plate along +t_i and turns it clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

FRICTION_LAWS = ("decoupled", "limit_surface")
"""``decoupled``: thesis eq. 3.5, translation and rotation stick and slip independently.
``limit_surface``: force and moment share one friction budget (ellipsoidal limit surface,
Howe & Cutkosky 1996); see :mod:`idmbench.model.planar_plant`."""

PER_ACTUATOR = ("m", "k", "c", "r", "phi_deg", "d")
"""Fields that hold one value per actuator (3-tuples)."""


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class PlanarParams:
    """Physical parameters of the planar stage (SI units).

    Attributes
    ----------
    M : plate mass, kg
    I : plate moment of inertia about its centre, kg m^2
    R : plate (contact disc) radius for the friction moment, m
    mu : Coulomb friction coefficient plate/guide, -
    g : gravity, m/s^2 (normal force (M + sum m_i) g)
    amp_cutoff_hz : each channel's amplifier first-order low-pass corner, Hz
    m : counter-masses m_i, kg (3-tuple)
    k : piezo stiffnesses k_i, N/m
    c : piezo damping c_i, N s/m
    r : actuator radii R_i (where each actuator acts), m
    phi_deg : actuator angles phi_i, degrees
    d : piezo free extension per volt d_i, m/V (10 um at 100 V)
    friction : ``"decoupled"`` (eq. 3.5) or ``"limit_surface"``
    moment_factor : friction moment = moment_factor x R x mu N; 2/3 for uniform pressure on a
        disc, up to 1 when the pressure sits at the rim, -
    """

    M: float = 0.25
    I: float = 0.0008  # noqa: E741 - the thesis' name
    R: float = 0.062
    mu: float = 0.3
    g: float = 9.81
    amp_cutoff_hz: float = 10_000.0
    m: tuple[float, float, float] = (0.05, 0.05, 0.05)
    k: tuple[float, float, float] = (1e7, 1e7, 1e7)
    c: tuple[float, float, float] = (200.0, 200.0, 200.0)
    r: tuple[float, float, float] = (0.05, 0.05, 0.05)
    phi_deg: tuple[float, float, float] = (90.0, 210.0, 330.0)
    d: tuple[float, float, float] = (1e-7, 1e-7, 1e-7)
    friction: str = "decoupled"
    moment_factor: float = 2.0 / 3.0

    def __post_init__(self) -> None:
        for name in ("M", "I", "R", "mu", "g", "amp_cutoff_hz", "moment_factor"):
            v = getattr(self, name)
            if not _is_number(v):
                raise ValueError(f"planar.{name} must be a finite number, got {v!r}")
        for name in PER_ACTUATOR:
            v = getattr(self, name)
            if (not isinstance(v, tuple) or len(v) != 3 or not all(_is_number(x) for x in v)):
                raise ValueError(f"planar.{name} must be 3 finite numbers (one per actuator), got {v!r}")
        for name in ("M", "I", "R", "g", "amp_cutoff_hz"):
            if getattr(self, name) <= 0:
                raise ValueError(f"planar.{name} must be > 0, got {getattr(self, name)!r}")
        if self.mu < 0:
            raise ValueError(f"planar.mu must be >= 0, got {self.mu!r}")
        for name in ("m", "k", "r", "d"):
            if min(getattr(self, name)) <= 0:
                raise ValueError(f"planar.{name} must be > 0 for every actuator, got {getattr(self, name)!r}")
        if min(self.c) < 0:
            raise ValueError(f"planar.c must be >= 0 for every actuator, got {self.c!r}")
        if self.friction not in FRICTION_LAWS:
            raise ValueError(f"planar.friction must be one of {', '.join(FRICTION_LAWS)}, got {self.friction!r}")
        if not (0.0 < self.moment_factor <= 1.0):
            raise ValueError(f"planar.moment_factor must be in (0, 1], got {self.moment_factor!r}")

    # -- derived quantities ----------------------------------------------------------------
    @property
    def normal_force_n(self) -> float:
        """Normal force of plate plus counter-masses on the guide, N."""
        return (self.M + sum(self.m)) * self.g

    @property
    def friction_force_n(self) -> float:
        """Largest friction force, mu N, N."""
        return self.mu * self.normal_force_n

    @property
    def friction_moment_nm(self) -> float:
        """Largest friction moment, moment_factor R mu N, N m."""
        return self.moment_factor * self.R * self.friction_force_n

    def tangents(self, theta_rad: float = 0.0) -> tuple[tuple[float, float], ...]:
        """Clockwise tangents t_i = (sin(phi_i + theta), -cos(phi_i + theta)) of the actuators."""
        out = []
        for p in self.phi_deg:
            a = math.radians(p) + theta_rad
            out.append((math.sin(a), -math.cos(a)))
        return tuple(out)

    def with_(self, **changes: Any) -> "PlanarParams":
        """Copy with some parameters changed (per-actuator fields: scalar or 3 values)."""
        return replace(self, **{k: _per_actuator(k, v) if k in PER_ACTUATOR else v
                                for k, v in changes.items()})

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_dict(cls, raw: dict) -> "PlanarParams":
        """Build from a plain dict (the ``[planar]`` table of a profile).

        Per-actuator fields (m, k, c, r, phi_deg, d) take a scalar (the same for all three) or
        a list of 3. Unknown keys and wrong types raise ValueError naming the key.
        """
        if not isinstance(raw, dict):
            raise ValueError("[planar] must be a table of parameters")
        known = cls.field_names()
        kw: dict[str, Any] = {}
        for key, v in raw.items():
            if key not in known:
                raise ValueError(f"[planar] {key}: unknown parameter (known: {', '.join(known)})")
            if key == "friction":
                if not isinstance(v, str):
                    raise ValueError(f"[planar] friction: must be a string, got {v!r}")
                kw[key] = v
            elif key in PER_ACTUATOR:
                kw[key] = _per_actuator(key, v)
            else:
                if not _is_number(v):
                    raise ValueError(f"[planar] {key}: must be a number, got {v!r}")
                kw[key] = float(v)
        try:
            return cls(**kw)
        except ValueError as exc:
            raise ValueError(f"[planar] {exc}") from None


def _per_actuator(key: str, v: Any) -> tuple[float, float, float]:
    if _is_number(v):
        return (float(v),) * 3
    if isinstance(v, (list, tuple)) and len(v) == 3 and all(_is_number(x) for x in v):
        return tuple(float(x) for x in v)  # type: ignore[return-value]
    raise ValueError(f"[planar] {key}: must be a number or a list of 3 numbers, got {v!r}")
