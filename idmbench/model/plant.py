"""Stick-slip plant of the 1-D impact drive mechanism (thesis eq. 2.1), advanced tick by tick.

Model (SI units). Slider x1, v1; counter-mass x2, v2; amplifier output Va; commanded piezo
voltage Vc (zero-order held over a tick by the DA). Piezo extension l = d Va.

* amplifier: Va' = (Vc - Va) / tau, tau = 1 / (2 pi amp_cutoff_hz), so ldot = d (Vc - Va) / tau
* piezo force on the slider: Fp = k (x2 - x1 - l) + c (v2 - v1 - ldot); the counter-mass feels -Fp
  (l growing pushes the counter-mass + and the slider -)
* slider: M v1' = Fp + F_ext - b v1 - k_cable (x1 - x0_cable) + F_friction
* counter-mass: m v2' = -Fp; normal force N = (M + m) g
* friction: Coulomb with true sticking. Sliding +: -mu_k_pos N, sliding -: +mu_k_neg N.
  Stuck (v1 = 0, x1 held) while -mu_s_neg N <= Fnet <= mu_s_pos N with
  Fnet = Fp + F_ext - k_cable (x1 - x0_cable); outside that band it breaks away in the direction
  of Fnet. A slide whose v1 reaches 0 sticks if Fnet is inside the band, else reverses at once.

Setups: ``"idm"`` measures x1; ``"piezo"`` (identification rig) clamps the piezo base (x1 = 0
forever, i.e. stuck with infinite friction) and measures x2.

Numerics: within a tick Vc is constant and each mode is linear time-invariant, so the state is
propagated exactly with precomputed matrix exponentials of an augmented homogeneous system
``z = [x1, v1, x2 - x1, v2, Va, Vc, Fc]`` (Fc: the mode's constant force; the counter-mass is
kept relative to the slider so nothing depends on how far the slider has travelled). The event
function (v1 while sliding, Fnet while stuck) is checked at ``substeps`` sub-points per tick;
a sign change is narrowed by bisection over 32 fine points of its sub-interval and located in
the fine cell from the Taylor series of the exact solution (tail 1e-12 relative; safeguarded
Newton from the root of its quadratic part, ~6e-15 s); the
mode is switched there (v1 set exactly to 0) and the rest of the tick continues in the new
mode, which may switch again (at most 64 switches per tick; past that the tick is finished
without further switches and counted in ``event_counts["capped_ticks"]``). Excursions shorter
than a sub-interval (dt / substeps) that start and end inside it are not seen; convergence in
``substeps`` is shown by ``benchmarks/plant_convergence.py``. The tick loop is compiled with
numba (see :mod:`idmbench.model._kernel`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from idmbench.model import _kernel as _k
from idmbench.model.constants import FS_HZ
from idmbench.model._taylor_plan import taylor_plan
from idmbench.model.params import SETUPS, PlantParams

__all__ = ["SliderForces", "Plant", "simulate"]

_MODE_NAMES = {_k.STUCK: "stuck", _k.SLIDE_POS: "slide+", _k.SLIDE_NEG: "slide-"}

# Fine points per coarse sub-interval, for locating a switch: bisection over them (one dot
# product each) leaves a cell of h/32 (0.2 us at the defaults), short enough for ~5 Taylor terms.
_N_FINE = 32
# Keep |lambda|max * (h / _N_FINE) below this so the Taylor series used inside a fine cell
# stays well conditioned; substeps is raised to reach it only for very stiff parameter sets
# (|lambda|max above ~1.2e7 1/s at the defaults, e.g. an amplifier corner near 2 MHz).
_MAX_RHO_H = 2.0
# Truncation target for that Taylor series, relative to the state, per fine cell. The series
# is used only on the stretch around a switch (a fraction of a fine cell), never for whole
# ticks, so a 1e-12 tail moves positions by ~1e-13 m over 3 mm of travel
# (benchmarks/plant_speed.py, plant_convergence.py) at 5 terms where machine precision needs 8:
# the Taylor series is most of the cost of a switch.
_TAYLOR_TAIL = 1e-12


@dataclass(frozen=True)
class SliderForces:
    """Friction and external forces on the slider beyond the nominal Coulomb law (SI units).

    Attributes
    ----------
    mu_k_pos, mu_k_neg : kinetic friction coefficient while sliding + / -, -; None -> params.mu
    mu_s_pos, mu_s_neg : static (breakaway) coefficient towards + / -, -; None -> the kinetic
        value of that direction. Must be >= the kinetic value of the same direction.
    f_ext_n : constant force on the slider (e.g. guide tilt (M+m) g sin a), N
    viscous_n_s_per_m : viscous friction b while sliding, N s/m
    cable_n_per_m : cable drag spring k_cable, N/m (force -k_cable (x1 - cable_x0_m))
    cable_x0_m : position where the cable spring is relaxed, m
    """

    mu_k_pos: float | None = None
    mu_k_neg: float | None = None
    mu_s_pos: float | None = None
    mu_s_neg: float | None = None
    f_ext_n: float = 0.0
    viscous_n_s_per_m: float = 0.0
    cable_n_per_m: float = 0.0
    cable_x0_m: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.name.startswith("mu_"):
                continue
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"forces.{f.name} must be a finite number, got {v!r}")
        for name in ("mu_k_pos", "mu_k_neg", "mu_s_pos", "mu_s_neg", "viscous_n_s_per_m",
                     "cable_n_per_m"):
            v = getattr(self, name)
            if v is not None and v < 0:
                raise ValueError(f"forces.{name} must be >= 0, got {v!r}")

    def resolved(self, mu: float) -> tuple[float, float, float, float]:
        """(mu_k_pos, mu_k_neg, mu_s_pos, mu_s_neg) with the None defaults filled in from mu."""
        kp = mu if self.mu_k_pos is None else float(self.mu_k_pos)
        kn = mu if self.mu_k_neg is None else float(self.mu_k_neg)
        sp = kp if self.mu_s_pos is None else float(self.mu_s_pos)
        sn = kn if self.mu_s_neg is None else float(self.mu_s_neg)
        # mu_s < mu_k would make a fresh slide decelerate at once and chatter forever.
        if sp < kp:
            raise ValueError(f"forces.mu_s_pos ({sp}) must be >= mu_k_pos ({kp})")
        if sn < kn:
            raise ValueError(f"forces.mu_s_neg ({sn}) must be >= mu_k_neg ({kn})")
        return kp, kn, sp, sn


def _expm(a: np.ndarray) -> np.ndarray:
    from scipy.linalg import expm  # only needed at construction

    return expm(a)


_TABLES: dict[bytes, tuple] = {}
_TABLES_MAX = 64
"""Transition tables by their inputs (the two mode matrices, the force row, the sub-step count,
the tick): a fit changes mu, a friction law or a constant force far more often than k, c, d,
and those leave every matrix as it was. About 30 kB an entry."""


def _tables(a_stuck: np.ndarray, a_slide: np.ndarray, frow: np.ndarray, substeps: int,
            dt_s: float, clamped: bool) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(sub-steps per tick, Taylor terms, Phi at the sub-points, their event rows, Phi at the
    fine points, their event rows) of the two modes; memoised, the same arrays for the same
    inputs (read only by the kernel).

    ``clamped`` (the piezo rig): the kernel only ever applies the stuck mode's whole tick,
    Phi_stuck(tick) = Phi_stuck(h)^K; only that product is computed (the same bits as the
    full tables'), every other entry is left zero."""
    key = b"".join((a_stuck.tobytes(), a_slide.tobytes(), frow.tobytes(),
                    np.array([substeps, dt_s]).tobytes(), b"c" if clamped else b"f"))
    hit = _TABLES.get(key)
    if hit is not None:
        return hit
    rho = max(float(np.max(np.abs(np.linalg.eigvals(a)))) for a in (a_stuck, a_slide))
    n_fine = _N_FINE
    k_sub, h, nterms = taylor_plan(rho, dt_s, substeps, n_fine, _MAX_RHO_H, _TAYLOR_TAIL, _k.MAX_TERMS)

    def transitions(count: int, step: float) -> np.ndarray:
        out = np.empty((2, count + 1, _k.NZ, _k.NZ))
        if clamped:
            out[:] = 0.0
        for cls, a in enumerate((a_stuck,) if clamped else (a_stuck, a_slide)):
            out[cls, 0] = np.eye(_k.NZ)
            # Phi(j h) = Phi(h)^j: one expm per mode (a fit builds thousands of plants);
            # the products drift from expm(a j h) by a few ulps only
            # (summed as np.einsum("ij,jk->ik") sums: no BLAS threads for 7x7, no call per power)
            _k.powers(_expm(a * step), out[cls])
        # Constant rows exactly identity/zero: a held x1 and the mode constants never drift.
        out[0, :, _k.IX1] = 0.0
        out[0, :, _k.IX1, _k.IX1] = 1.0
        out[0, :, _k.IV1] = 0.0
        return out

    def event_rows(ph: np.ndarray) -> np.ndarray:
        rows = np.empty(ph.shape[:3])
        rows[0] = frow @ ph[0]             # Fnet at the points, stuck (row vector @ Phi)
        rows[1] = ph[1][:, _k.IV1, :]      # v1 at the points, sliding
        return rows

    phis = transitions(k_sub, h)
    fphis = np.zeros((2, n_fine + 1, _k.NZ, _k.NZ)) if clamped else transitions(n_fine, h / n_fine)

    rows, frows = event_rows(phis), event_rows(fphis)
    out = (k_sub, nterms, np.ascontiguousarray(phis), np.ascontiguousarray(rows),
           np.ascontiguousarray(fphis), np.ascontiguousarray(frows),
           # the rig's kernel only applies the stuck mode's whole tick: no lanes to fill
           np.zeros(_lane_shape(k_sub)) if clamped else _lane_table(phis, rows))
    if len(_TABLES) >= _TABLES_MAX:
        _TABLES.pop(next(iter(_TABLES)))  # the oldest
    _TABLES[key] = out
    return out


def _lane_shape(k_sub: int) -> tuple[int, int, int, int]:
    """(2, K, 7, W) of the lane table: W lanes, a multiple of 8, hold 5 state rows and K events."""
    return (2, k_sub, _k.NZ, -(-(k_sub + 5) // 8) * 8)


def _lane_table(phis: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The coarse tables in the kernel's lane layout (``cmat`` of
    :func:`idmbench.model._kernel.run_ticks`): the same numbers, transposed so that the kernel
    computes the state at a tick's end and the event function at every sub-point ahead as
    independent dot products side by side. cmat[cls, j, :, 0:5] = Phi_cls((K - j) h)[0:5].T,
    cmat[cls, j, :, 5:5+K-j] = the event rows of the sub-points j+1..K, the rest 0."""
    k_sub = phis.shape[1] - 1
    cmat = np.zeros(_lane_shape(k_sub))
    for j in range(k_sub):
        left = k_sub - j
        cmat[:, j, :, 0:5] = phis[:, left, 0:5, :].transpose(0, 2, 1)
        cmat[:, j, :, 5:5 + left] = rows[:, 1:left + 1, :].transpose(0, 2, 1)
    return cmat


class Plant:
    """Stateful stick-slip plant advanced tick by tick (50 us ticks at fs_hz=20000).

    Parameters
    ----------
    params : physical parameters (SI)
    setup : ``"idm"`` (measure slider x1) or ``"piezo"`` (base clamped, measure counter-mass x2)
    forces : extra slider forces; None -> nominal Coulomb friction with params.mu
    fs_hz : tick rate, Hz (the drive is held constant over each 1/fs_hz tick)
    substeps : event-monitoring sub-points per tick (>= 1). Propagation is exact whatever the
        value; it only bounds how short a stick/slip excursion can be and still be seen. Raised
        internally only if a fine cell would be too long for its Taylor series
        (|lambda|max dt / (32 substeps) > 2, e.g. an amplifier corner near 2 MHz); the value
        used is :attr:`substeps`.
    """

    def __init__(self, params: PlantParams, setup: str = "idm", *,
                 forces: SliderForces | None = None, fs_hz: float = float(FS_HZ),
                 substeps: int = 8) -> None:
        if not isinstance(params, PlantParams):
            raise ValueError(f"params must be a PlantParams, got {type(params).__name__}")
        if setup not in SETUPS:
            raise ValueError(f"setup must be one of {SETUPS}, got {setup!r}")
        if forces is None:
            forces = SliderForces()
        elif not isinstance(forces, SliderForces):
            raise ValueError(f"forces must be a SliderForces or None, got {type(forces).__name__}")
        if (not isinstance(fs_hz, (int, float)) or isinstance(fs_hz, bool)
                or not math.isfinite(fs_hz) or fs_hz <= 0):
            raise ValueError(f"fs_hz must be a finite number > 0, got {fs_hz!r}")
        if (not isinstance(substeps, (int, np.integer)) or isinstance(substeps, bool)
                or substeps < 1):
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")

        self.params = params
        self.setup = setup
        self.forces = forces
        self.fs_hz = float(fs_hz)
        self.dt_s = 1.0 / self.fs_hz
        self._build(int(substeps))
        self._z = np.zeros(_k.NZ)
        self._istate = np.zeros(2, dtype=np.int64)
        self._counters = np.zeros(_k.N_COUNTERS, dtype=np.int64)
        self.reset()

    # -- construction -------------------------------------------------------------------
    def _build(self, substeps: int) -> None:
        p, fo = self.params, self.forces
        kp, kn, sp, sn = fo.resolved(p.mu)
        n_force = p.normal_force_n
        tau = 1.0 / (2.0 * math.pi * p.amp_cutoff_hz)
        k, c, d, big_m, m = p.k, p.c, p.d, p.M, p.m
        b, kc = float(fo.viscous_n_s_per_m), float(fo.cable_n_per_m)
        f0 = float(fo.f_ext_n) + kc * float(fo.cable_x0_m)  # constant part of the external force

        # z = [x1, v1, r = x2 - x1, v2, Va, Vc, Fc]; Fp as a row over z, with
        # ldot = d (Vc - Va) / tau eliminated: Fp = k (r - d Va) + c (v2 - v1 - ldot).
        fp = np.array([0.0, -c, k, c, -k * d + c * d / tau, -c * d / tau, 0.0])
        frow = fp.copy()
        frow[_k.IX1] -= kc
        frow[_k.IFC] = 1.0  # Fc holds F0 while stuck
        a_amp = np.zeros(_k.NZ)
        a_amp[_k.IVA], a_amp[_k.IVC] = -1.0 / tau, 1.0 / tau

        a_slide = np.zeros((_k.NZ, _k.NZ))
        a_slide[_k.IX1, _k.IV1] = 1.0
        a_slide[_k.IV1] = fp / big_m
        a_slide[_k.IV1, _k.IX1] -= kc / big_m
        a_slide[_k.IV1, _k.IV1] -= b / big_m
        a_slide[_k.IV1, _k.IFC] = 1.0 / big_m
        a_slide[_k.IR, _k.IV2] = 1.0
        a_slide[_k.IR, _k.IV1] = -1.0
        a_slide[_k.IV2] = -fp / m
        a_slide[_k.IVA] = a_amp
        a_stuck = a_slide.copy()
        a_stuck[_k.IX1] = 0.0
        a_stuck[_k.IV1] = 0.0
        a_stuck[_k.IR, _k.IV1] = 0.0  # v1 is 0 while stuck

        k_sub, nterms, phis, rows, fphis, frows, cmat = _tables(a_stuck, a_slide, frow, substeps, self.dt_s,
                                                                    self.setup == "piezo")
        h = self.dt_s / k_sub

        fpar = np.zeros(_k.N_FPAR)
        fpar[_k.P_FS_POS], fpar[_k.P_FS_NEG] = sp * n_force, sn * n_force
        fpar[_k.P_FK_POS], fpar[_k.P_FK_NEG] = kp * n_force, kn * n_force
        fpar[_k.P_F0] = f0
        fpar[_k.P_H] = h
        fpar[_k.P_TOL] = 1e-9 * h  # root location, ~6e-15 s at the defaults
        fpar[_k.P_G] = 1.0 / tau

        self._substeps = k_sub
        self._nterms = nterms
        self._phis = phis
        self._rows = rows
        self._fphis = fphis
        self._frows = frows
        self._cmat = cmat
        self._av = np.ascontiguousarray(a_slide[_k.IV1])
        self._bv = np.ascontiguousarray(a_slide[_k.IV2])
        self._frow = frow
        self._fpar = fpar
        self._meas = _k.IX1 if self.setup == "idm" else _k.IR
        self._tmp = np.empty(_k.NZ)
        self._acc = np.empty(cmat.shape[3])
        self._terms = np.empty((nterms + 1, 5))
        self._coef = np.empty(nterms + 1)
        self._clamped = self.setup == "piezo"

    # -- public API ---------------------------------------------------------------------
    def reset(self) -> None:
        """Back to rest at t = 0: x1 = x2 = 0, velocities 0, Va = 0, stuck, counters cleared."""
        self._z[:] = 0.0
        self._z[_k.IFC] = self._fpar[_k.P_F0]
        self._istate[:] = 0
        self._counters[:] = 0

    def run(self, drive_v: np.ndarray) -> np.ndarray:
        """For each tick i: return the measured coordinate (m) at the START of tick i, then hold
        drive_v[i] (commanded piezo voltage, V) over the tick and advance by 1/fs_hz.
        State persists between calls: run(a) then run(b) == run(concat(a, b)) exactly (bitwise).
        """
        drive = np.ascontiguousarray(drive_v, dtype=np.float64)
        if drive.ndim != 1:
            raise ValueError(f"drive_v must be 1-D, got shape {drive.shape}")
        if not np.all(np.isfinite(drive)):
            raise ValueError("drive_v must be finite")
        out = np.empty(drive.shape[0])
        if drive.shape[0]:
            _k.run_ticks(drive, out, self._z, self._istate, self._counters, self._phis,
                         self._cmat, self._fphis, self._frows, self._av, self._bv, self._frow,
                         self._fpar, self._nterms, self._meas, self._clamped, self._tmp,
                         self._acc, self._terms, self._coef)
        return out

    @property
    def state(self) -> dict:
        """x1_m, v1_m_s, x2_m, v2_m_s, va_v, mode ('stuck'|'slide+'|'slide-'), tick."""
        z = self._z
        return {
            "x1_m": float(z[_k.IX1]),
            "v1_m_s": float(z[_k.IV1]),
            "x2_m": float(z[_k.IX1] + z[_k.IR]),
            "v2_m_s": float(z[_k.IV2]),
            "va_v": float(z[_k.IVA]),
            "mode": _MODE_NAMES[int(self._istate[0])],
            "tick": int(self._istate[1]),
        }

    @property
    def switch_count(self) -> int:
        """Number of stick/slip switches so far (stick + breakaway + direct reversal)."""
        c = self._counters
        return int(c[_k.C_STICK] + c[_k.C_BREAKAWAY] + c[_k.C_REVERSAL])

    @property
    def event_counts(self) -> dict:
        """Diagnostics: switches by kind, and ticks where the per-tick switch cap was hit."""
        c = self._counters
        return {
            "stick": int(c[_k.C_STICK]),
            "breakaway": int(c[_k.C_BREAKAWAY]),
            "reversal": int(c[_k.C_REVERSAL]),
            "capped_ticks": int(c[_k.C_CAPPED]),
        }

    @property
    def substeps(self) -> int:
        """Event-monitoring sub-points per tick actually used (>= the requested value)."""
        return self._substeps


def simulate(params: PlantParams, drive_v: np.ndarray, setup: str = "idm", *,
             forces: SliderForces | None = None, fs_hz: float = float(FS_HZ),
             substeps: int = 8) -> np.ndarray:
    """Fresh plant at rest, Plant.run(drive_v): measured coordinate (m) at each tick's start."""
    return Plant(params, setup, forces=forces, fs_hz=fs_hz, substeps=substeps).run(drive_v)
