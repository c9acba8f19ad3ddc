"""The planar stage's three-axis laser: geometry from plate pose to the three axis readings and back.

Three HP10885A axes in the 1-D word format (:mod:`idmbench.model.sensor`), on plane mirrors fixed
to the plate (docs/planar.md, "Laser geometry"):

* axis ``x``: one beam along +x in the line y = 0, on a mirror whose normal is the plate's x axis,
  ``mirror_offset_m`` from the plate centre;
* axes ``y1`` and ``y2``: two parallel beams along +y at x = +baseline/2 and x = -baseline/2, on a
  mirror whose normal is the plate's y axis, ``mirror_offset_m`` from the centre.

Each axis measures the displacement of its mirror along its beam since the pose (0, 0, 0). For a
plate at (x, y, theta) (theta counter-clockwise) with a = mirror_offset_m, b = baseline_m and
s = sec(theta) - 1::

    L_x  = x + y tan(theta) + a s
    L_y1 = y + (+b/2 - x) tan(theta) + a s
    L_y2 = y + (-b/2 - x) tan(theta) + a s

and back: tan(theta) = (L_y1 - L_y2) / b, A = L_x - a s, B = (L_y1 + L_y2)/2 - a s,
x = (A - B tan) / (1 + tan^2), y = (B + A tan) / (1 + tan^2). Both directions are exact (no
small-angle approximation), so the round trip is exact to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmbench.model.constants import DEFAULT_OPTICS_N, count_m
from idmbench.model.sensor import check_optics_n

AXES = ("x", "y1", "y2")


@dataclass(frozen=True)
class LaserGeometry:
    """Where the three beams and mirrors are (m).

    Attributes
    ----------
    baseline_m : distance between the two y beams, m (theta resolution = one count / baseline)
    mirror_offset_m : distance of each mirror plane from the plate centre, m
    """

    baseline_m: float = 0.08
    mirror_offset_m: float = 0.062

    def __post_init__(self) -> None:
        for name in ("baseline_m", "mirror_offset_m"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v):
                raise ValueError(f"planar_laser.{name} must be a finite number, got {v!r}")
        if self.baseline_m <= 0:
            raise ValueError(f"planar_laser.baseline_m must be > 0, got {self.baseline_m!r}")
        if self.mirror_offset_m < 0:
            raise ValueError(f"planar_laser.mirror_offset_m must be >= 0, got {self.mirror_offset_m!r}")


def pose_to_axes(pose: np.ndarray, geometry: LaserGeometry) -> np.ndarray:
    """Plate poses (n, 3) [x_m, y_m, theta_rad] -> axis displacements (n, 3) [L_x, L_y1, L_y2], m."""
    p = np.asarray(pose, dtype=np.float64).reshape(-1, 3)
    x, y, th = p[:, 0], p[:, 1], p[:, 2]
    t = np.tan(th)
    a_s = geometry.mirror_offset_m * (1.0 / np.cos(th) - 1.0)
    half = 0.5 * geometry.baseline_m
    return np.column_stack([x + y * t + a_s, y + (half - x) * t + a_s, y + (-half - x) * t + a_s])


def axes_to_pose(axes: np.ndarray, geometry: LaserGeometry) -> np.ndarray:
    """Axis displacements (n, 3) [L_x, L_y1, L_y2] (m) -> plate poses (n, 3) [x_m, y_m, theta_rad]."""
    a = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
    t = (a[:, 1] - a[:, 2]) / geometry.baseline_m
    a_s = geometry.mirror_offset_m * (np.sqrt(1.0 + t * t) - 1.0)
    big_a = a[:, 0] - a_s
    big_b = 0.5 * (a[:, 1] + a[:, 2]) - a_s
    den = 1.0 + t * t
    return np.column_stack([(big_a - big_b * t) / den, (big_b + big_a * t) / den, np.arctan(t)])


def counts_to_pose(counts: np.ndarray, geometry: LaserGeometry, optics_n: int = DEFAULT_OPTICS_N) -> np.ndarray:
    """Position-register counts of the three axes (n, 3) -> plate poses (n, 3)."""
    return axes_to_pose(np.asarray(counts, dtype=np.float64) * count_m(optics_n), geometry)


class PlanarLaser:
    """Three interferometer axes: true pose -> axis displacements -> noisy -> counts (n, 3).

    The noise of the three axes is drawn in tick order, (n, 3) at a time, from one seeded
    generator, so measuring in chunks gives exactly the counts of measuring all at once.

    Parameters
    ----------
    geometry : beam and mirror positions
    optics_n : 64, 128 or 256 (all three axes)
    noise_m : rms noise of each axis before quantisation, m
    seed : seed of the noise generator
    """

    def __init__(self, geometry: LaserGeometry, optics_n: int = DEFAULT_OPTICS_N, noise_m: float = 0.0, seed: int = 0):
        self.geometry = geometry
        self.optics_n = check_optics_n(optics_n)
        if not np.isfinite(noise_m) or noise_m < 0:
            raise ValueError(f"sensor.noise_m must be >= 0, got {noise_m!r}")
        self.noise_m = float(noise_m)
        self.seed = int(seed)
        self._count = count_m(self.optics_n)
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def counts(self, pose: np.ndarray) -> np.ndarray:
        """True plate poses (n, 3) -> position-register counts (n, 3) int64 of axes x, y1, y2."""
        axes = pose_to_axes(pose, self.geometry)
        if self.noise_m > 0:
            axes = axes + self.noise_m * self._rng.standard_normal(axes.shape)
        return np.rint(axes / self._count).astype(np.int64)
