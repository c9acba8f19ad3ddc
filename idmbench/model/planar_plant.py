"""Stick-slip plant of the planar (2-D, three-actuator) stage, advanced tick by tick.

Model (thesis eq. 3.3-3.6 with the Coriolis terms dropped, as the thesis does; SI units).
Plate pose x, y, theta (CCW positive); actuator i at angle phi_i, radius R_i, clockwise tangent
t_i = (sin(phi_i + theta), -cos(phi_i + theta)), radial unit n_i. Counter-mass i moves along t_i
relative to its attachment: its velocity is (xdot, ydot) + (d_i' - R_i theta') t_i. Piezo i is
the spring k_i and damper c_i between plate and counter-mass with rest extension u_i = d_i Va_i,
Va_i the amplifier output (first-order low-pass of the commanded voltage Vc_i, corner
amp_cutoff_hz). Its force P_i = k_i (d_i - u_i) + c_i (d_i' - u_i').

Eliminating the counter-masses from eq. 3.6 (the counter-mass rows read
m_i (a . t_i + d_i'' - R_i theta'') = -P_i):

* translation: (M 1 + sum m_i n_i n_i^T) a = sum P_i t_i + F_friction + F_ext
* rotation:    I theta'' = -sum R_i P_i + M_friction + M_ext
* counter-masses: d_i'' = -P_i / m_i - a . t_i + R_i theta''

so translation and rotation have no inertial coupling: the stick tests are well posed. The force
friction must hold to keep the translation stuck is G = sum P_i t_i + F_ext, the moment
Q = -sum R_i P_i + M_ext.

Friction (normal force N = (M + sum m_i) g, Fs = mu N, Ms = moment_factor R mu N):

* ``decoupled`` (thesis eq. 3.5): translation stuck while |G| <= Fs, sliding with
  F = -Fs v / |v|; rotation stuck while |Q| <= Ms, sliding with M = -Ms sign(omega);
  the two stick and slip independently. True sticking (held coordinates stay exactly still).
* ``limit_surface`` (Howe & Cutkosky 1996, ellipsoidal approximation): with R_eff =
  moment_factor R, the generalised velocity nu = (vx, vy, R_eff omega) and the generalised
  friction f = (F, M / R_eff), the limit surface (F / Fs)^2 + (M / Ms)^2 = 1 is the sphere
  |f| = Fs. Stuck while (G / Fs)^2 + (Q / Ms)^2 <= 1; sliding, the twist is normal to the
  surface at the friction wrench (maximum dissipation), so f = -Fs nu / |nu|, i.e.
  F = -Fs v / D, M = -Fs R_eff^2 omega / D, D = sqrt(|v|^2 + R_eff^2 omega^2). Pure
  translation and pure rotation get the decoupled values; combined force and moment break
  away earlier and a turning plate slides with less force.

A slide starting from rest under the generalised force w moves along u with
u = (lam Mg + Fs)^-1 w, |u| = 1 (its acceleration must be along its velocity); Mg is the
generalised mass matrix (isotropic for equal counter-masses, then u = w / |w|).

Numerics. Within a tick the commanded voltages are constant. The plate geometry (t_i, n_i) is
taken at the tick's starting angle and the equations are solved in the body axes of that angle;
at the tick end the body-frame displacement is turned into world x, y and theta is advanced,
the world velocity kept continuous (the tangents therefore follow theta tick by tick; the error
is of the order of the rotation within one tick, ~1e-6 rad, times the motion of that tick).
In the body axes every mode is linear time-invariant once the sliding friction direction is
held constant, so a step is one product with a precomputed matrix exponential: stuck phases and
rotation slides are exact. A sliding translation is advanced sub-step by sub-step
(``substeps`` per tick) with its friction direction held:

* normally at the midpoint direction (predictor, then a corrector that only touches the friction
  columns of the transition matrix): second order; a straight slide whose speed friction
  changes little (< 10 % over the span) is advanced over several sub-steps in one product;
* when slow (Fs h / (m |v|) > 1: close to a stop, or starting) by backward Euler in the
  direction: the end velocity is linear in the held direction u, so u = v_end / |v_end| is a
  small 2x2 (3x3) solve. A held start direction would amplify the velocity across the motion
  there (friction acts on it like a damper of rate Fs / (m |v|)); backward Euler damps it.
  No positive solution means friction stops the slide inside the step, and an end direction
  against the start means a reversal inside the step: both are events.

A sub-step whose direction turns by more than 0.1 (or in which an event shows while the slide
is not straight) goes on the slide's own nonlinear Taylor series (``_planar_kernel._taylor_nl``):
the friction direction u = nu / |nu| is not held but expanded with the state, order by order
(|nu| and u by Cauchy products, fed into the same factored recursion as the exact modes; from
rest, just after a breakaway or reversal, the series of nu / s, which is analytic there). The
step is the one its last two velocity coefficients allow at 1e-12 of the speed (Jorba & Zou
2005), up to the tick end, and its events are located on it as in the exact modes. Where that
step is shorter than 4 fine cells (close to a stop, or a slow start) the rest of the sub-step
goes at the 16 fine points as before: spans of fine cells while the slide turns by less than
0.03 over the span (tried first at the span the last measured turn says fits: the turn grows
about linearly with the span), else cell by cell.

Events (breakaway, stop, reversal) are checked at the sub-step points. In the exact modes (the
translation stuck, or sliding straight: its velocity series stays along the held direction to
1e-6 over the sub-step, see _planar_kernel._straight) the flagged sub-step's own Taylor series
(rho h <= 3, 15 terms at the default 8 sub-steps) locates every switch in it, the state
computed only at the events and at the sub-step's end; a slide whose direction turns (the
limit surface's joint slide too) on its own nonlinear series likewise (above). At the fine
points the sub-step is bisected and the events located inside the fine cell on the Taylor
series of the exact solution (as the 1-D plant). A stop in 2-D is where the velocity component along the held
direction reaches zero; if the velocity there is not (nearly) zero (friction would not take it
away within one fine cell) the direction turned inside the step, and the slide goes on along
the new direction (counted as ``turn``). Convergence in ``substeps`` is shown by
``benchmarks/planar_convergence.py``; ``work_counts`` tells where the time goes.
"""

from __future__ import annotations

import math

import numpy as np

from idmbench.model import _planar_kernel as _k
from idmbench.model.constants import FS_HZ
from idmbench.model._taylor_plan import taylor_plan
from idmbench.model.planar_params import PlanarParams

__all__ = ["PlanarPlant", "simulate_planar", "DEFAULT_SUBSTEPS"]

DEFAULT_SUBSTEPS = 8
_N_FINE = 16
_MAX_RHO_H = 2.0
_TAYLOR_TAIL = 1e-18
_MAX_RHO_H_COARSE = 3.0
"""Events in the exact modes are located on a whole sub-step's Taylor series: rho h <= 3 keeps it
within MAX_TERMS terms (the default 8 sub-steps have rho h = 0.39, 15 terms)."""
_TURN_STEP = 0.1
"""A sliding direction turning by more than this (|u_end - u_start|) over one sub-step is
resolved at the fine points (it only happens close to a stop)."""
_TURN_SPAN = 1e-3
"""Straight slides are advanced over several sub-steps at once while their direction turns by
less than this (the midpoint direction is held: error ~ turn^2)."""
_TURN_FINE_SPAN = 0.03
"""Inside a coarse interval resolved at the fine points, a slide is advanced over several fine
cells at once while its direction turns by less than this (a single fine cell takes any turn).
Per unit time the midpoint rule's error (~ turn^2 / 24 of the friction impulse) stays below
that of a coarse sub-step accepted at _TURN_STEP; 1e-3 (the coarse span's value) moved the
per-cycle motion by < 0.003 % against this and took 1.5-2x the time in the turning cases."""

_NL_EPS = 1e-12
"""A turning slide's own series (_planar_kernel._taylor_nl) is used over the step where its last
two velocity terms stay below this fraction of the speed (Jorba & Zou 2005's step rule)."""
_NL_MIN_CELLS = 4.0
"""... and only where that step is at least this many fine cells (or the rest of the
sub-step): shorter, close to a stop, the fine cells' slow-slide handling (backward Euler, the
stop and reversal events) takes it."""


def _coarse_terms(rho_h: float) -> int:
    """Taylor terms of a whole sub-step (rho h: spectral radius x sub-step): until the next term
    is below _TAYLOR_TAIL, as taylor_plan does for a fine cell."""
    nterms, term = 0, 1.0
    while nterms < 4 or term > _TAYLOR_TAIL:
        nterms += 1
        term *= rho_h / (nterms + 1)
    return min(nterms, _k.MAX_TERMS)


def _expm(a: np.ndarray) -> np.ndarray:
    from scipy.linalg import expm  # only needed at construction

    return expm(a)


def _taylor_coefficients(p: PlanarParams, t0: np.ndarray, meff_inv: np.ndarray,
                         tau: float) -> np.ndarray:
    """The kernel's ``tc`` (see _planar_kernel.TC_*): the mode matrices' rows factored through
    the piezo forces (the same model as the rows built in PlanarPlant._build)."""
    tc = np.zeros(_k.N_TC)
    for i in range(3):
        tc[_k.TC_K + i] = p.k[i]
        tc[_k.TC_C + i] = p.c[i]
        tc[_k.TC_A + i] = -p.k[i] * p.d[i] + p.c[i] * p.d[i] / tau
        tc[_k.TC_V + i] = -p.c[i] * p.d[i] / tau
        tc[_k.TC_AX + i] = meff_inv[0] @ t0[i]
        tc[_k.TC_AY + i] = meff_inv[1] @ t0[i]
        tc[_k.TC_AL + i] = -p.r[i] / p.I
        tc[_k.TC_IM + i] = -1.0 / p.m[i]
        tc[_k.TC_TX + i] = -t0[i, 0]
        tc[_k.TC_TY + i] = -t0[i, 1]
        tc[_k.TC_R + i] = p.r[i]
    tc[_k.TC_MI:_k.TC_MI + 4] = meff_inv.ravel()
    tc[_k.TC_ALM] = 1.0 / p.I
    tc[_k.TC_TAU] = 1.0 / tau
    for c in range(4):
        ts, rs = c >= 2, c % 2 == 1
        for i in range(3):
            for j in range(3):
                b = tc[_k.TC_IM + i] if i == j else 0.0
                if rs:
                    b += tc[_k.TC_R + i] * tc[_k.TC_AL + j]
                if ts:
                    b += tc[_k.TC_TX + i] * tc[_k.TC_AX + j] + tc[_k.TC_TY + i] * tc[_k.TC_AY + j]
                tc[_k.TC_B + 9 * c + 3 * i + j] = b
    return tc


def _check_actuator_columns(phis: np.ndarray, fphis: np.ndarray, rows: np.ndarray,
                            frows: np.ndarray, base: np.ndarray, evo: np.ndarray,
                            nevo: np.ndarray, law: int) -> None:
    """The kernel sums the base rows over the actuator columns [ACT0, ACT1) only, and the
    evolving transition rows and used event rows of class c over _k.COLS[c] only (and the
    displacement rows on their own column, an exact 1): they must be zero elsewhere."""
    outside = np.ones(_k.NZ, dtype=bool)
    outside[_k.ACT0:_k.ACT1] = False
    bad = bool(np.any(base[:, outside]))
    for c, (lo, hi) in enumerate(_k.COLS):
        if law == _k.LAW_LIMIT and c in (1, 2):
            continue  # the limit surface's modes: all stuck or all sliding
        outside = np.ones(_k.NZ, dtype=bool)
        outside[lo:hi] = False
        ev = evo[c, :nevo[c]]
        tm, rm = c // 2, c % 2
        used = [_k.EVX, _k.EVY] if tm else [_k.EGX, _k.EGY]
        if rm == 0 or law == _k.LAW_LIMIT:
            used.append(_k.EQ)
        if rm:
            used.append(_k.EW)
        # the displacement rows carry themselves on with an exact 1 (the kernel adds z[r])
        disp = [r for r in ev if r <= _k.ITH]
        ph, fph = phis[c].copy(), fphis[c].copy()
        for t in (ph, fph):
            bad = bad or bool(np.any(t[:, disp, disp] != 1.0))
            t[:, disp, disp] = 0.0
        bad = bad or bool(np.any(ph[:, ev][..., outside]) or np.any(fph[:, ev][..., outside])
                          or np.any(rows[c][:, used][..., outside])
                          or np.any(frows[c][:, used][..., outside]))
    if bad:
        raise AssertionError("planar kernel: column pattern violated")


class PlanarPlant:
    """Stateful planar stick-slip plant advanced tick by tick (50 us ticks at fs_hz=20000).

    Parameters
    ----------
    params : physical parameters (SI)
    fs_hz : tick rate, Hz (the drive is held constant over each tick)
    substeps : sub-steps per tick (>= 1; None -> DEFAULT_SUBSTEPS = 8): the event-monitoring
        points and the longest step over which a sliding friction direction is held
    ext_force_n : constant external force on the plate in world axes (x, y), N
    ext_moment_nm : constant external moment on the plate, N m (CCW positive)
    """

    def __init__(self, params: PlanarParams, *, fs_hz: float = float(FS_HZ),
                 substeps: int | None = None, ext_force_n: tuple[float, float] = (0.0, 0.0),
                 ext_moment_nm: float = 0.0) -> None:
        if not isinstance(params, PlanarParams):
            raise ValueError(f"params must be a PlanarParams, got {type(params).__name__}")
        if (not isinstance(fs_hz, (int, float)) or isinstance(fs_hz, bool)
                or not math.isfinite(fs_hz) or fs_hz <= 0):
            raise ValueError(f"fs_hz must be a finite number > 0, got {fs_hz!r}")
        if substeps is None:
            substeps = DEFAULT_SUBSTEPS
        if (not isinstance(substeps, (int, np.integer)) or isinstance(substeps, bool)
                or substeps < 1):
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        try:
            fx, fy = (float(v) for v in ext_force_n)
        except (TypeError, ValueError):
            raise ValueError(f"ext_force_n must be two numbers (N), got {ext_force_n!r}") from None
        if not (math.isfinite(fx) and math.isfinite(fy)):
            raise ValueError(f"ext_force_n must be finite, got {ext_force_n!r}")
        if (not isinstance(ext_moment_nm, (int, float)) or isinstance(ext_moment_nm, bool)
                or not math.isfinite(ext_moment_nm)):
            raise ValueError(f"ext_moment_nm must be a finite number, got {ext_moment_nm!r}")
        self.params = params
        self.fs_hz = float(fs_hz)
        self.dt_s = 1.0 / self.fs_hz
        self.ext_force_n = (fx, fy)
        self.ext_moment_nm = float(ext_moment_nm)
        self._build(int(substeps))
        self._z = np.zeros(_k.NZ)
        self._istate = np.zeros(_k.N_ISTATE, dtype=np.int64)
        self._fstate = np.zeros(_k.N_FSTATE)
        self._counters = np.zeros(_k.N_COUNTERS, dtype=np.int64)
        self.reset()

    # -- construction -------------------------------------------------------------------
    def _build(self, substeps: int) -> None:
        p = self.params
        nz = _k.NZ
        tau = 1.0 / (2.0 * math.pi * p.amp_cutoff_hz)
        phi = [math.radians(a) for a in p.phi_deg]
        t0 = np.array([[math.sin(a), -math.cos(a)] for a in phi])
        n0 = np.array([[math.cos(a), math.sin(a)] for a in phi])
        meff = p.M * np.eye(2) + sum(p.m[i] * np.outer(n0[i], n0[i]) for i in range(3))
        meff_inv = np.linalg.inv(meff)
        fs = p.friction_force_n
        ms = p.friction_moment_nm
        reff = p.moment_factor * p.R

        # P_i as a row over z
        prow = np.zeros((3, nz))
        for i in range(3):
            prow[i, _k.ID0 + i] = p.k[i]
            prow[i, _k.IVA0 + i] = -p.k[i] * p.d[i] + p.c[i] * p.d[i] / tau
            prow[i, _k.IDD0 + i] = p.c[i]
            prow[i, _k.IVC0 + i] = -p.c[i] * p.d[i] / tau
        base = np.zeros((3, nz))
        base[_k.EGX] = sum(prow[i] * t0[i, 0] for i in range(3))
        base[_k.EGY] = sum(prow[i] * t0[i, 1] for i in range(3))
        base[_k.EQ] = -sum(prow[i] * p.r[i] for i in range(3))

        amat = np.zeros((4, nz, nz))
        evo = np.zeros((4, nz), dtype=np.int64)
        nevo = np.zeros(4, dtype=np.int64)
        for c in range(4):
            ts, rs = c // 2, c % 2
            a = amat[c]
            acc = np.zeros((2, nz))
            if ts:
                force = np.stack([base[_k.EGX], base[_k.EGY]])
                force[0, _k.IFX] += 1.0
                force[1, _k.IFY] += 1.0
                acc = meff_inv @ force
                a[_k.IXI, _k.IVX] = 1.0
                a[_k.IETA, _k.IVY] = 1.0
                a[_k.IVX] = acc[0]
                a[_k.IVY] = acc[1]
            alpha = np.zeros(nz)
            if rs:
                alpha = base[_k.EQ].copy()
                alpha[_k.IMO] += 1.0
                alpha /= p.I
                a[_k.ITH, _k.IW] = 1.0
                a[_k.IW] = alpha
            for i in range(3):
                a[_k.ID0 + i, _k.IDD0 + i] = 1.0
                a[_k.IDD0 + i] = (-prow[i] / p.m[i] - t0[i, 0] * acc[0] - t0[i, 1] * acc[1]
                                  + p.r[i] * alpha)
                a[_k.IVA0 + i, _k.IVA0 + i] = -1.0 / tau
                a[_k.IVA0 + i, _k.IVC0 + i] = 1.0 / tau
            rows = ([_k.IXI, _k.IETA, _k.IVX, _k.IVY] if ts else []) + ([_k.ITH, _k.IW] if rs else [])
            rows += list(range(_k.ID0, _k.IVA0 + 3))
            rows.sort()
            nevo[c] = len(rows)
            evo[c, :len(rows)] = rows
            if tuple(rows) != _k.EVO_ROWS[c]:  # the kernel's products write these rows
                raise AssertionError(f"class {c} evolving rows {rows} differ from the kernel's "
                                     f"{_k.EVO_ROWS[c]}")

        rho = max(float(np.max(np.abs(np.linalg.eigvals(amat[c])))) for c in range(4))
        # a coarse sub-step's own series must converge in MAX_TERMS too (rho h <= 3)
        substeps = max(substeps, math.ceil(rho * self.dt_s / _MAX_RHO_H_COARSE))
        k_sub, h, nterms = taylor_plan(rho, self.dt_s, substeps, _N_FINE, _MAX_RHO_H, _TAYLOR_TAIL, _k.MAX_TERMS)
        nterms_c = _coarse_terms(rho * h)

        def transitions(count: int, step: float) -> np.ndarray:
            out = np.empty((4, count + 1, nz, nz))
            for c in range(4):
                out[c, 0] = np.eye(nz)
                e = _expm(amat[c] * step)
                for j in range(1, count + 1):
                    out[c, j] = np.einsum("ij,jk->ik", out[c, j - 1], e)
                # held rows exactly identity (a held coordinate never drifts)
                held = [r for r in range(nz) if r not in set(evo[c, :nevo[c]].tolist())]
                for r in held:
                    out[c, :, r, :] = 0.0
                    out[c, :, r, r] = 1.0
            return out

        def event_rows(ph: np.ndarray) -> np.ndarray:
            rows = np.empty((4, ph.shape[1], _k.N_EV, nz))
            for e in range(3):
                rows[:, :, e] = np.einsum("k,cqkl->cql", base[e], ph)
            rows[:, :, _k.EVX] = ph[:, :, _k.IVX]
            rows[:, :, _k.EVY] = ph[:, :, _k.IVY]
            rows[:, :, _k.EW] = ph[:, :, _k.IW]
            return rows

        phis = transitions(k_sub, h)
        fphis = transitions(_N_FINE, h / _N_FINE)

        # generalised mass: eigenbasis of meff; rotational entry I / R_eff^2
        e2, q2 = np.linalg.eigh(meff)
        fpar = np.zeros(_k.N_FPAR)
        fpar[_k.P_FS], fpar[_k.P_MS], fpar[_k.P_REFF] = fs, ms, reff
        fpar[_k.P_H] = h
        fpar[_k.P_TOL] = 1e-9 * h
        fpar[_k.P_FEXTX], fpar[_k.P_FEXTY] = self.ext_force_n
        fpar[_k.P_MEXT] = self.ext_moment_nm
        # A 'stop' (held-direction velocity component at 0) is a stop if friction would take
        # the remaining (perpendicular) speed away within one fine cell; else the direction
        # turned inside the step. Dropping it costs an impulse below Fs x fine cell.
        fpar[_k.P_VSTOP] = fs * (h / _N_FINE) / max(float(e2.max()), p.I / reff ** 2 if
                                                    p.friction == "limit_surface" else 0.0)
        fpar[_k.P_LAW] = _k.LAW_LIMIT if p.friction == "limit_surface" else _k.LAW_DECOUPLED
        fpar[_k.P_ISO] = 1.0 if abs(e2[1] - e2[0]) <= 1e-12 * e2[1] else 0.0
        fpar[_k.P_Q00], fpar[_k.P_Q01], fpar[_k.P_Q10], fpar[_k.P_Q11] = q2.ravel()
        fpar[_k.P_E0], fpar[_k.P_E1] = e2
        fpar[_k.P_E2] = p.I / reff ** 2
        fpar[_k.P_TURN] = _TURN_STEP
        fpar[_k.P_TURN_SPAN] = _TURN_SPAN
        fpar[_k.P_TURN_FINE] = _TURN_FINE_SPAN
        fpar[_k.P_NL_EPS] = _NL_EPS
        fpar[_k.P_NL_MIN] = _NL_MIN_CELLS
        fpar[_k.P_MMIN] = min(float(e2.min()), p.I / reff ** 2 if p.friction == "limit_surface"
                              else math.inf)

        self._substeps = k_sub
        self._nterms = nterms
        self._nterms_c = nterms_c
        self._phis = np.ascontiguousarray(phis)
        self._rows = np.ascontiguousarray(event_rows(phis))
        self._fphis = np.ascontiguousarray(fphis)
        self._frows = np.ascontiguousarray(event_rows(fphis))
        self._base = np.ascontiguousarray(base)
        _check_actuator_columns(phis, fphis, self._rows, self._frows, base, evo, nevo,
                                int(fpar[_k.P_LAW]))
        self._evo, self._nevo = evo, nevo
        self._modes = amat  # the mode matrices (the kernel's Taylor recursion is factored)
        self._tc = _taylor_coefficients(p, t0, meff_inv, tau)
        self._fpar = fpar
        self._zp = np.empty(nz)
        self._terms = np.empty((max(nterms, nterms_c) + 1, nz))
        self._coefs = np.zeros((_k.N_EV, max(nterms, nterms_c) + 1 + _k.COEF_PAD))
        self._kinds = np.zeros(2, dtype=np.int64)
        self._nl = np.zeros((7, _k.MAX_TERMS + 1))

    # -- public API ---------------------------------------------------------------------
    def reset(self) -> None:
        """Back to rest at t = 0: x = y = theta = 0, piezos at 0 V, counter-masses at rest,
        stuck, counters cleared."""
        self._z[:] = 0.0
        self._istate[:] = 0
        self._fstate[:] = 0.0
        self._counters[:] = 0
        fx, fy = self.ext_force_n
        self._fstate[_k.F_EXB], self._fstate[_k.F_EYB] = fx, fy
        self._z[_k.IFX], self._z[_k.IFY] = fx, fy
        self._z[_k.IMO] = self.ext_moment_nm

    def run(self, drive_v: np.ndarray) -> np.ndarray:
        """For each tick i: return the plate pose [x_m, y_m, theta_rad] at the START of tick i,
        then hold drive_v[i] (commanded piezo volts of the three channels) over the tick.
        State persists between calls: run(a) then run(b) == run(concat(a, b)) bit for bit.
        """
        drive = np.ascontiguousarray(drive_v, dtype=np.float64)
        if drive.ndim != 2 or drive.shape[1] != 3:
            raise ValueError(f"drive_v must have shape (n, 3), got {drive.shape}")
        if not np.all(np.isfinite(drive)):
            raise ValueError("drive_v must be finite")
        out = np.empty((drive.shape[0], 3))
        if drive.shape[0]:
            _k.run_ticks(drive, out, self._z, self._istate, self._fstate, self._counters,
                         self._phis, self._rows, self._fphis, self._frows, self._tc,
                         self._base, self._evo, self._nevo, self._fpar,
                         self._nterms, self._nterms_c, self._zp, self._terms, self._coefs,
                         self._kinds, self._nl)
        return out

    @property
    def state(self) -> dict:
        """pose (x_m, y_m, theta_rad), velocities (vx, vy in world axes m/s, omega rad/s),
        counter-masses d_m (3) and d_m_s (3), amplifier outputs va_v (3), modes, tick."""
        z, f = self._z, self._fstate
        th = f[_k.F_TH]
        ct, st = math.cos(th), math.sin(th)
        vx, vy = z[_k.IVX], z[_k.IVY]
        tm, rm = int(self._istate[_k.S_TMODE]), int(self._istate[_k.S_RMODE])
        limit = self.params.friction == "limit_surface"
        return {
            "x_m": float(f[_k.F_X]), "y_m": float(f[_k.F_Y]), "theta_rad": float(th),
            "vx_m_s": float(ct * vx - st * vy), "vy_m_s": float(st * vx + ct * vy),
            "omega_rad_s": float(z[_k.IW]),
            "d_m": tuple(float(v) for v in z[_k.ID0:_k.ID0 + 3]),
            "d_m_s": tuple(float(v) for v in z[_k.IDD0:_k.IDD0 + 3]),
            "va_v": tuple(float(v) for v in z[_k.IVA0:_k.IVA0 + 3]),
            "translation": "sliding" if tm else "stuck",
            "rotation": ("sliding" if tm else "stuck") if limit else
                        {0: "stuck", 1: "sliding ccw", -1: "sliding cw"}[rm],
            "tick": int(self._istate[_k.S_TICK]),
        }

    @property
    def event_counts(self) -> dict:
        """Switches by kind (the limit-surface law counts its joint switches as translation),
        direction turns inside a step, and ticks where the per-tick switch cap was hit."""
        c = self._counters
        return {
            "translation_stick": int(c[_k.C_TSTICK]), "translation_breakaway": int(c[_k.C_TBREAK]),
            "translation_reversal": int(c[_k.C_TREV]), "rotation_stick": int(c[_k.C_RSTICK]),
            "rotation_breakaway": int(c[_k.C_RBREAK]), "rotation_reversal": int(c[_k.C_RREV]),
            "turns": int(c[_k.C_TURN]), "capped_ticks": int(c[_k.C_CAPPED]),
        }

    @property
    def work_counts(self) -> dict:
        """Where the time goes: coarse intervals resolved at the fine points, in-cell (Taylor)
        solutions, sub-steps solved on their own series, turning-slide steps on their own
        nonlinear series (nl_steps), sliding advances at the coarse level, and slide steps
        tried (one product each, at either level; rejected ones included)."""
        c = self._counters
        return {"fine_intervals": int(c[_k.C_FINE]), "cells": int(c[_k.C_CELL]),
                "coarse_cells": int(c[_k.C_COARSE]), "nl_steps": int(c[_k.C_NL]),
                "slide_advances": int(c[_k.C_SLIDE]), "slide_steps": int(c[_k.C_STEP])}

    @property
    def switch_count(self) -> int:
        c = self._counters
        return int(sum(c[i] for i in (_k.C_TSTICK, _k.C_TBREAK, _k.C_TREV, _k.C_RSTICK,
                                      _k.C_RBREAK, _k.C_RREV)))

    @property
    def substeps(self) -> int:
        """Sub-steps per tick actually used (>= the requested value)."""
        return self._substeps


def simulate_planar(params: PlanarParams, drive_v: np.ndarray, **kw) -> np.ndarray:
    """Fresh plant at rest, PlanarPlant.run(drive_v): pose at each tick's start, (n, 3)."""
    return PlanarPlant(params, **kw).run(drive_v)
