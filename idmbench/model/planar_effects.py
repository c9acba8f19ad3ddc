"""Effects of the planar stage that the nominal model (thesis eq. 3.5) leaves out; off by default.

In the style of :mod:`idmbench.model.effects` (and built on its :class:`Effect` base: name,
bounds, typical scale, ``validate``, ``with_params``): one small frozen dataclass per effect.
A planar effect maps the planar parameters and the constant external load on the plate to the
modified ones with :meth:`PlanarEffect.apply_planar` (the hook that
:meth:`idmbench.model.effects.EffectSet.planar_plant` calls), so a planar profile's
``[effects.NAME]`` tables can be wired with :func:`planar_effects_from_dict` and
:func:`apply_planar_effects`. The 1-D effects are untouched.

* ``limit_surface``  coupled friction: force and moment share one friction budget
  (ellipsoidal limit surface, Howe & Cutkosky 1996), see :mod:`idmbench.model.planar_plant`
* ``contact_pressure``  pressure distribution of the contact: the friction moment factor
  between 2/3 (uniform pressure on the disc) and 1 (all pressure at the rim; the thesis notes
  the contact "is not close, especially in the center of the plate")
* ``planar_tilt``  guide tilted by ``angle_deg`` with the uphill direction at ``azimuth_deg``
  (CCW from +x): constant force -(M + sum m_i) g sin(angle) along the azimuth
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from idmbench.model.effects import Effect, effects_from_dict
from idmbench.model.planar_params import PlanarParams


@dataclass(frozen=True)
class PlanarEffect(Effect):
    """Base of the planar effects (no 1-D plant or drive hooks)."""

    def apply_planar(self, params: PlanarParams, force: tuple[float, float],
                     moment: float) -> tuple[PlanarParams, tuple[float, float], float]:
        """(params, external force (x, y) N in world axes, external moment N m CCW) -> the same
        with this effect applied."""
        return params, force, moment


@dataclass(frozen=True)
class LimitSurface(PlanarEffect):
    """Coupled friction of the planar contact (ellipsoidal limit surface); no parameters."""

    name: ClassVar[str] = "limit_surface"
    what: ClassVar[str] = "coupled friction: force and moment share one friction budget"
    BOUNDS: ClassVar = {}
    SCALE: ClassVar = {}

    def apply_planar(self, params, force, moment):
        return params.with_(friction="limit_surface"), force, moment


@dataclass(frozen=True)
class ContactPressure(PlanarEffect):
    """Contact pressure toward the rim: friction moment = moment_factor x R x mu N."""

    name: ClassVar[str] = "contact_pressure"
    what: ClassVar[str] = "contact pressure distribution: friction moment factor above 2/3"
    BOUNDS: ClassVar = {"moment_factor": (2.0 / 3.0, 1.0)}
    SCALE: ClassVar = {"moment_factor": 0.1}
    moment_factor: float = 2.0 / 3.0

    def apply_planar(self, params, force, moment):
        return params.with_(moment_factor=self.moment_factor), force, moment


@dataclass(frozen=True)
class PlanarTilt(PlanarEffect):
    """Guide tilted by angle_deg, uphill toward azimuth_deg: a constant force on the plate."""

    name: ClassVar[str] = "planar_tilt"
    what: ClassVar[str] = "guide tilt in 2-D: a constant force on the plate"
    BOUNDS: ClassVar = {"angle_deg": (-10.0, 10.0), "azimuth_deg": (-360.0, 360.0)}
    SCALE: ClassVar = {"angle_deg": 0.5, "azimuth_deg": 30.0}
    angle_deg: float = 0.0
    azimuth_deg: float = 0.0

    def force_n(self, params: PlanarParams) -> tuple[float, float]:
        """The tilt's force on the plate, (x, y) N in world axes (downhill)."""
        f = -(params.M + sum(params.m)) * params.g * math.sin(math.radians(self.angle_deg))
        az = math.radians(self.azimuth_deg)
        return f * math.cos(az), f * math.sin(az)

    def apply_planar(self, params, force, moment):
        fx, fy = self.force_n(params)
        return params, (force[0] + fx, force[1] + fy), moment


PLANAR_LIBRARY: dict[str, type[PlanarEffect]] = {
    cls.name: cls for cls in (LimitSurface, ContactPressure, PlanarTilt)}
"""Every planar effect by its name."""


def planar_effects_from_dict(raw: dict) -> tuple[PlanarEffect, ...]:
    """``{"planar_tilt": {"angle_deg": 0.5}, ...}`` -> effects; ValueError names the key."""
    return effects_from_dict(raw, PLANAR_LIBRARY).effects


def apply_planar_effects(effects, params: PlanarParams) -> tuple[PlanarParams, tuple[float, float], float]:
    """(params, ext_force_n, ext_moment_nm) with the effects applied, for PlanarPlant(...)."""
    force, moment = (0.0, 0.0), 0.0
    for e in sorted(effects, key=lambda e: e.ORDER):
        params, force, moment = e.apply_planar(params, force, moment)
    return params, (float(force[0]), float(force[1])), float(moment)
