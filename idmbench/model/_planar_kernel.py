"""Numba tick loop of the planar stick-slip plant (see :mod:`idmbench.model.planar_plant`).

State ``z`` (body frame of the plate at the start of the tick, SI units):

====  =====================================================================
0-1   xi, eta: plate displacement in this tick, body axes, m
2     dtheta: rotation in this tick, rad
3-4   vx, vy: plate velocity, body axes, m/s
5     omega: angular velocity, rad/s
6-8   d_i: counter-mass displacement along t_i, m
9-11  d_i': its rate, m/s
12-14 Va_i: amplifier outputs, V
15-17 Vc_i: commanded voltages (held over the tick), V
18-20 Fx, Fy (N), Mo (N m): constant force/moment of the current mode (friction + external)
====  =====================================================================

Every mode is homogeneous linear in ``z`` (the friction direction of a sliding translation is
held in the constant slots over each step), so the state is propagated with precomputed matrix
exponentials. Mode classes ``c = 2 ts + rs``: ts = translation sliding, rs = rotation sliding
(limit-surface law: c = 0 all stuck, 3 all sliding). Held coordinates are constant rows
(bitwise still).

Events (each a function that becomes > 0):

* K_TBREAK  translation stuck: |G| - Fs, G = sum P_i t_i + F_ext (the force friction must hold)
* K_RBREAK  rotation stuck: |Q| - Ms, Q = -sum R_i P_i + M_ext
* K_TSTOP   translation sliding: -(v . u), u the held friction direction
* K_RSTOP   rotation sliding: -sign * omega
* K_LBREAK  limit surface, stuck: |G|^2 / Fs^2 + Q^2 / Ms^2 - 1
* K_LSTOP   limit surface, sliding: -(nu . u), nu = (vx, vy, R_eff omega)

checked at coarse sub-points, bisected over fine points, located in the fine cell on the
Taylor series of the exact solution (as the 1-D kernel :mod:`idmbench.model._kernel`). A
sliding translation whose direction turns is not held but advanced on its own nonlinear
Taylor series (:func:`_taylor_nl`: the friction direction expanded with the state), its events
located on that series the same way (:func:`_turning_step`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

NZ = 21
IXI, IETA, ITH, IVX, IVY, IW = 0, 1, 2, 3, 4, 5
ID0, IDD0, IVA0, IVC0 = 6, 9, 12, 15
IFX, IFY, IMO = 18, 19, 20

# Functional rows: G x, G y, Q (without the external part), vx, vy, omega.
EGX, EGY, EQ, EVX, EVY, EW = 0, 1, 2, 3, 4, 5
N_EV = 6

K_TBREAK, K_RBREAK, K_TSTOP, K_RSTOP, K_LBREAK, K_LSTOP = 0, 1, 2, 3, 4, 5

# istate slots: translation mode (0 stuck, 1 sliding), rotation mode (0, +1, -1), tick.
S_TMODE, S_RMODE, S_TICK = 0, 1, 2
N_ISTATE = 3

# fstate slots: world pose, friction direction (unit, generalised), external force in body
# axes.
F_X, F_Y, F_TH, F_U0, F_U1, F_U2, F_EXB, F_EYB = 0, 1, 2, 3, 4, 5, 6, 7
# the last predictor-corrector step's turn^2 (|u_end - u_start|^2), and the span the next
# fine-level slide step tries (cells)
F_TURN2, F_SPAN = 8, 9
N_FSTATE = 10

# counters
C_TSTICK, C_TBREAK, C_TREV, C_RSTICK, C_RBREAK, C_RREV, C_TURN, C_CAPPED = 0, 1, 2, 3, 4, 5, 6, 7
# work counters (where the time goes): fine intervals, in-cell solutions, sliding steps
C_FINE, C_CELL, C_SLIDE = 8, 9, 10
# slide steps tried (predictor-corrector or backward Euler; each one product), rejected ones too
C_STEP = 11
# coarse sub-steps whose events were located on their own Taylor series (no fine cells)
C_COARSE = 12
# turning-slide steps taken on their own nonlinear series (_taylor_nl)
C_NL = 13
N_COUNTERS = 14

# fpar slots
(P_FS, P_MS, P_REFF, P_H, P_TOL, P_FEXTX, P_FEXTY, P_MEXT, P_VSTOP, P_LAW, P_ISO,
 P_Q00, P_Q01, P_Q10, P_Q11, P_E0, P_E1, P_E2, P_TURN, P_TURN_SPAN, P_MMIN,
 P_TURN_FINE, P_NL_EPS, P_NL_MIN) = range(24)
N_FPAR = 24

LAW_DECOUPLED, LAW_LIMIT = 0, 1
MAX_SWITCHES_PER_TICK = 64
SPAN_RHO = 0.1
"""A straight slide is advanced over several sub-steps at once only while friction changes its
speed by less than this fraction over the span (Fs span h / (m |v|))."""
MAX_TERMS = 40
COEF_PAD = 4
STRAIGHT_TOL = 1e-6
"""A sliding translation whose velocity series leaves the held direction by less than this
(relative) over a sub-step is solved exactly on that series (see _straight)."""
NL_SAFETY = 0.9
"""The turning slide's step (_taylor_nl) is this fraction of the one its last two velocity
terms allow at fpar[P_NL_EPS] (Jorba & Zou 2005); it is used where that step is at least
fpar[P_NL_MIN] fine cells (or the rest of the sub-step), see planar_plant."""
"""Zeros written past the last Taylor coefficient of each event series (_horner reads blocks
of four)."""

# ``tc`` slots (the Taylor recursion's coefficients, SI): piezo force P_i = TC_K k_i d_i +
# TC_C c_i d_i' + TC_A Va_i + TC_V Vc_i (3 each); translation a_x = sum TC_AX[i] P_i + TC_MI[0] Fx
# + TC_MI[1] Fy, a_y = sum TC_AY[i] P_i + TC_MI[2] Fx + TC_MI[3] Fy; rotation alpha =
# sum TC_AL[i] P_i + TC_ALM Mo; d_i'' = TC_IM[i] P_i + TC_TX[i] a_x + TC_TY[i] a_y + TC_R[i] alpha;
# Va_i' = TC_TAU (Vc_i - Va_i).
(TC_K, TC_C, TC_A, TC_V, TC_AX, TC_AY, TC_MI, TC_AL, TC_ALM, TC_IM, TC_TX, TC_TY, TC_R,
 TC_TAU) = (0, 3, 6, 9, 12, 15, 18, 22, 25, 26, 29, 32, 35, 38)
TC_B = 39
"""tc[TC_B + 9 c + 3 i + j]: B_c, the counter-masses' accelerations per piezo force in class c,
d_i'' = sum_j B_c[i, j] P_j (+ the constant forces): TC_IM[i] on the diagonal, plus
TC_R[i] TC_AL[j] with the rotation sliding, plus TC_TX[i] TC_AX[j] + TC_TY[i] TC_AY[j] with the
translation sliding (planar_plant._taylor_coefficients)."""
N_TC = TC_B + 36

ACT0, ACT1 = ID0, IVC0 + 3
"""The actuator states (d, d', Va, Vc): the base rows (the piezo forces) are nonzero only on
these columns, and so are a stuck plate's (class 0) transition rows and event rows (three
independent actuators). Dot products over them skip exact zeros only, in the same order, so they
are bitwise the full ones; constant bounds keep them unrolled (a variable span per class was
1.3x slower). planar_plant checks the pattern."""

_jit = njit(cache=True, _nrt=False)
_jit_inline = njit(cache=True, _nrt=False, inline="always")

_INV = np.array([0.0] + [1.0 / n for n in range(1, MAX_TERMS + 1)])


# ------------------------------------------------------------------------------ basic algebra
@_jit_inline
def _row_dot(a, c, i, r, z, s):
    """s + a[c, i, r, :] . z over the columns a row of class c can depend on (COLS below)."""
    if c == 0:
        for k in range(ACT0, ACT1):
            s += a[c, i, r, k] * z[k]
    elif c == 1:
        for k in range(IW, NZ):
            s += a[c, i, r, k] * z[k]
    else:
        for k in range(IVX, NZ):
            s += a[c, i, r, k] * z[k]
    return s


COLS = ((ACT0, ACT1), (IW, NZ), (IVX, NZ), (IVX, NZ))
"""Per class, the columns its evolving transition rows and used event rows can be nonzero on:
the body-frame displacements (xi, eta, theta) never feed back (their own rows carry them on
with an exact 1: the sum starts from it), a stuck translation's velocity and friction force
slots neither, a stuck plate's plate coordinates not at all. Sums over them skip exact zeros
only, in the same order: bitwise the full ones. Constant bounds per branch
keep each loop unrolled (a variable span per class was 1.3x slower). planar_plant checks the
pattern."""


@_jit_inline
def _dot(rows, c, q, e, z):
    return _row_dot(rows, c, q, e, z, 0.0)


@_jit_inline
def _bdot(base, e, z):
    s = 0.0
    for k in range(ACT0, ACT1):
        s += base[e, k] * z[k]
    return s


EVO_ROWS = ((6, 7, 8, 9, 10, 11, 12, 13, 14), (2, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14),
            (0, 1, 3, 4, 6, 7, 8, 9, 10, 11, 12, 13, 14), tuple(range(15)))
"""The evolving rows of each class (planar_plant builds evo so and checks it against this):
the products write exactly these."""


@_jit_inline
def _acc15(phis, c, j, z, lo, hi):
    """Phi_c(j) z on rows 0-14 over the columns lo:hi, each row's sum as _row_dot orders it
    (from z[r] for the displacement rows, then the columns in order: bitwise the same), the
    fifteen sums held in locals with the columns the outer loop (fifteen independent chains
    instead of one row's chain after the other's through memory)."""
    a0, a1, a2 = z[0], z[1], z[2]
    a3 = a4 = a5 = a6 = a7 = a8 = a9 = a10 = a11 = a12 = a13 = a14 = 0.0
    for k in range(lo, hi):
        x = z[k]
        a0 += phis[c, j, 0, k] * x
        a1 += phis[c, j, 1, k] * x
        a2 += phis[c, j, 2, k] * x
        a3 += phis[c, j, 3, k] * x
        a4 += phis[c, j, 4, k] * x
        a5 += phis[c, j, 5, k] * x
        a6 += phis[c, j, 6, k] * x
        a7 += phis[c, j, 7, k] * x
        a8 += phis[c, j, 8, k] * x
        a9 += phis[c, j, 9, k] * x
        a10 += phis[c, j, 10, k] * x
        a11 += phis[c, j, 11, k] * x
        a12 += phis[c, j, 12, k] * x
        a13 += phis[c, j, 13, k] * x
        a14 += phis[c, j, 14, k] * x
    return a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14


@_jit_inline
def _prop_rows(phis, c, j, z, out):
    """out <- Phi_c(j) z on the evolving rows of class c (EVO_ROWS; the columns as COLS)."""
    if c == 0:
        a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14 = _acc15(
            phis, c, j, z, ACT0, ACT1)
        out[6], out[7], out[8], out[9], out[10] = a6, a7, a8, a9, a10
        out[11], out[12], out[13], out[14] = a11, a12, a13, a14
    elif c == 1:
        a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14 = _acc15(
            phis, c, j, z, IW, NZ)
        out[2], out[5], out[6], out[7], out[8] = a2, a5, a6, a7, a8
        out[9], out[10], out[11], out[12], out[13] = a9, a10, a11, a12, a13
        out[14] = a14
    elif c == 2:
        a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14 = _acc15(
            phis, c, j, z, IVX, NZ)
        out[0], out[1], out[3], out[4], out[6] = a0, a1, a3, a4, a6
        out[7], out[8], out[9], out[10], out[11] = a7, a8, a9, a10, a11
        out[12], out[13], out[14] = a12, a13, a14
    else:
        a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14 = _acc15(
            phis, c, j, z, IVX, NZ)
        out[0], out[1], out[2], out[3], out[4] = a0, a1, a2, a3, a4
        out[5], out[6], out[7], out[8], out[9] = a5, a6, a7, a8, a9
        out[10], out[11], out[12], out[13], out[14] = a10, a11, a12, a13, a14


@_jit_inline
def _prop(phis, c, j, z):
    """z <- Phi_c(j) z on the evolving rows only (held rows stay bitwise)."""
    _prop_rows(phis, c, j, z, z)


@_jit
def _prop_to(phis, c, j, z, out):
    """out <- Phi_c(j) z (all rows: held rows copied)."""
    for k in range(NZ):
        out[k] = z[k]
    _prop_rows(phis, c, j, z, out)


@_jit_inline
def _mode_class(istate):
    return 2 * istate[S_TMODE] + (1 if istate[S_RMODE] != 0 else 0)


# ------------------------------------------------------------------------------ events
@_jit_inline
def _any_event(gx, gy, q, vx, vy, w, istate, fstate, fpar):
    """Is any event function of the current mode > 0 at these functional values?"""
    fs, ms = fpar[P_FS], fpar[P_MS]
    tm, rm = istate[S_TMODE], istate[S_RMODE]
    if fpar[P_LAW] == LAW_LIMIT:
        if tm == 0:
            a = gx + fstate[F_EXB]
            b = gy + fstate[F_EYB]
            cq = q + fpar[P_MEXT]
            return (a * a + b * b) / (fs * fs) + cq * cq / (ms * ms) > 1.0
        return vx * fstate[F_U0] + vy * fstate[F_U1] + fpar[P_REFF] * w * fstate[F_U2] < 0.0
    if tm == 0:
        a = gx + fstate[F_EXB]
        b = gy + fstate[F_EYB]
        if a * a + b * b > fs * fs:
            return True
    else:
        if vx * fstate[F_U0] + vy * fstate[F_U1] < 0.0:
            return True
    if rm == 0:
        cq = q + fpar[P_MEXT]
        return cq > ms or cq < -ms
    return rm * w < 0.0


@_jit_inline
def _event_rows(rows, c, q, z, istate, fstate, fpar):
    tm, rm = istate[S_TMODE], istate[S_RMODE]
    gx = gy = qq = vx = vy = w = 0.0
    if tm == 0:
        gx = _dot(rows, c, q, EGX, z)
        gy = _dot(rows, c, q, EGY, z)
    else:
        vx = _dot(rows, c, q, EVX, z)
        vy = _dot(rows, c, q, EVY, z)
    if rm == 0 or fpar[P_LAW] == LAW_LIMIT:
        qq = _dot(rows, c, q, EQ, z)
    if rm != 0:
        w = _dot(rows, c, q, EW, z)
    return _any_event(gx, gy, qq, vx, vy, w, istate, fstate, fpar)


@_jit
def _event_state(base, z, istate, fstate, fpar):
    return _any_event(_bdot(base, EGX, z), _bdot(base, EGY, z), _bdot(base, EQ, z),
                      z[IVX], z[IVY], z[IW], istate, fstate, fpar)


# ------------------------------------------------------------------------------ mode changes
@_jit
def _set_slots(z, istate, fstate, fpar):
    fs = fpar[P_FS]
    ex, ey, mx = fstate[F_EXB], fstate[F_EYB], fpar[P_MEXT]
    if istate[S_TMODE] == 1:
        z[IFX] = ex - fs * fstate[F_U0]
        z[IFY] = ey - fs * fstate[F_U1]
    else:
        z[IFX] = ex
        z[IFY] = ey
    if fpar[P_LAW] == LAW_LIMIT:
        z[IMO] = mx - fs * fpar[P_REFF] * fstate[F_U2] if istate[S_TMODE] == 1 else mx
    else:
        z[IMO] = mx - istate[S_RMODE] * fpar[P_MS]


@_jit
def _break_dir(w0, w1, w2, dim, fstate, fpar):
    """Friction direction u of a slide starting from rest under the generalised force w:
    the acceleration Mg^-1 (w - Fs u) must be along u, i.e. u = (lam Mg + Fs)^-1 w, |u| = 1."""
    fs = fpar[P_FS]
    if dim == 2 and fpar[P_ISO] == 1.0:
        n = math.sqrt(w0 * w0 + w1 * w1)
        fstate[F_U0] = w0 / n
        fstate[F_U1] = w1 / n
        fstate[F_U2] = 0.0
        return
    # eigenbasis of the translational mass matrix; the rotational entry is already diagonal
    a0 = fpar[P_Q00] * w0 + fpar[P_Q10] * w1
    a1 = fpar[P_Q01] * w0 + fpar[P_Q11] * w1
    a2 = w2 if dim == 3 else 0.0
    e0, e1, e2 = fpar[P_E0], fpar[P_E1], fpar[P_E2]
    lam = 0.0
    for _ in range(100):
        d0, d1, d2 = lam * e0 + fs, lam * e1 + fs, lam * e2 + fs
        f = (a0 / d0) ** 2 + (a1 / d1) ** 2 + (a2 / d2) ** 2 - 1.0
        df = -2.0 * (a0 * a0 * e0 / d0 ** 3 + a1 * a1 * e1 / d1 ** 3 + a2 * a2 * e2 / d2 ** 3)
        if df == 0.0:
            break
        step = f / df
        lam -= step
        if abs(step) <= 1e-15 * max(lam, 1e-300) or f <= 0.0:
            break
    d0, d1, d2 = lam * e0 + fs, lam * e1 + fs, lam * e2 + fs
    b0, b1, b2 = a0 / d0, a1 / d1, a2 / d2
    u0 = fpar[P_Q00] * b0 + fpar[P_Q01] * b1
    u1 = fpar[P_Q10] * b0 + fpar[P_Q11] * b1
    n = math.sqrt(u0 * u0 + u1 * u1 + b2 * b2)
    fstate[F_U0] = u0 / n
    fstate[F_U1] = u1 / n
    fstate[F_U2] = b2 / n


@_jit
def _switch(kind, z, base, istate, fstate, fpar, counters):
    """Apply the switch of event `kind` at the current state. Returns switches counted."""
    fs, ms, reff = fpar[P_FS], fpar[P_MS], fpar[P_REFF]
    gx = _bdot(base, EGX, z) + fstate[F_EXB]
    gy = _bdot(base, EGY, z) + fstate[F_EYB]
    q = _bdot(base, EQ, z) + fpar[P_MEXT]
    if kind == K_TBREAK:
        _break_dir(gx, gy, 0.0, 2, fstate, fpar)
        istate[S_TMODE] = 1
        counters[C_TBREAK] += 1
    elif kind == K_RBREAK:
        istate[S_RMODE] = 1 if q > 0.0 else -1
        counters[C_RBREAK] += 1
    elif kind == K_LBREAK:
        _break_dir(gx, gy, q / reff, 3, fstate, fpar)
        istate[S_TMODE] = 1
        istate[S_RMODE] = 1
        counters[C_TBREAK] += 1
    elif kind == K_RSTOP:
        z[IW] = 0.0
        old = istate[S_RMODE]
        if q > ms:
            istate[S_RMODE] = 1
        elif q < -ms:
            istate[S_RMODE] = -1
        else:
            istate[S_RMODE] = 0
        if istate[S_RMODE] == 0:
            counters[C_RSTICK] += 1
        elif istate[S_RMODE] != old:
            counters[C_RREV] += 1
    else:  # K_TSTOP or K_LSTOP: the held direction's velocity component reached 0
        lim = kind == K_LSTOP
        n0, n1 = z[IVX], z[IVY]
        n2 = reff * z[IW] if lim else 0.0
        speed = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if speed > fpar[P_VSTOP]:
            # The direction turned within the step (not a stop): slide on along the velocity.
            fstate[F_U0] = n0 / speed
            fstate[F_U1] = n1 / speed
            fstate[F_U2] = n2 / speed
            counters[C_TURN] += 1
        else:
            z[IVX] = 0.0
            z[IVY] = 0.0
            if lim:
                z[IW] = 0.0
                stuck = (gx * gx + gy * gy) / (fs * fs) + q * q / (ms * ms) <= 1.0
            else:
                stuck = gx * gx + gy * gy <= fs * fs
            if stuck:
                istate[S_TMODE] = 0
                if lim:
                    istate[S_RMODE] = 0
                counters[C_TSTICK] += 1
            else:
                if lim:
                    _break_dir(gx, gy, q / reff, 3, fstate, fpar)
                else:
                    _break_dir(gx, gy, 0.0, 2, fstate, fpar)
                counters[C_TREV] += 1
    _set_slots(z, istate, fstate, fpar)
    return 1


# ------------------------------------------------------------------------------ in-cell solution
@_jit
def _taylor(tc, c, z, terms, nterms, coefs):
    """terms[n] = n-th Taylor coefficient of z(s) about s = 0 in class c (held rows: constant).

    Factored through the piezo forces (``tc``, see TC_*): per order the three forces P_i, then
    the plate's accelerations (translation a = sum AX_i P_i + Meff^-1 F, rotation alpha =
    sum AL_i P_i + Mo / I), and the counter-masses d_i'' = -P_i / m_i - t_i . a + R_i alpha,
    formed straight from the forces through the class's 3x3 matrix B_c (TC_B: the plate's
    accelerations are off the chain from one order to the next; the constant forces enter at
    the first order only): about half the multiplications of the mode matrix's nonzeros (the
    same sums, rounded in another order; a stuck plate's B_0 is diagonal, its rows as before). On the way, coefs[EGX, EGY, EQ, n]: the Taylor coefficients of the forces
    G x, G y (sum P_i t_i) and the moment Q (-sum R_i P_i) friction must hold.

    The coefficients and the previous order are held in locals (loaded once: read through the
    arrays, every store to ``terms`` would force them to be reloaded, as the arrays may alias),
    ``terms`` is only written; the sums are ordered for a short dependency chain per order
    (the previous order's rates d_i' added last, the forces' sums as trees)."""
    ts = c >= 2
    rs = c % 2 == 1
    k0, k1, k2 = tc[TC_K], tc[TC_K + 1], tc[TC_K + 2]
    c0, c1, c2 = tc[TC_C], tc[TC_C + 1], tc[TC_C + 2]
    ka0, ka1, ka2 = tc[TC_A], tc[TC_A + 1], tc[TC_A + 2]
    kv0, kv1, kv2 = tc[TC_V], tc[TC_V + 1], tc[TC_V + 2]
    ax0, ax1, ax2 = tc[TC_AX], tc[TC_AX + 1], tc[TC_AX + 2]
    ay0, ay1, ay2 = tc[TC_AY], tc[TC_AY + 1], tc[TC_AY + 2]
    mi0, mi1, mi2, mi3 = tc[TC_MI], tc[TC_MI + 1], tc[TC_MI + 2], tc[TC_MI + 3]
    al0, al1, al2, alm = tc[TC_AL], tc[TC_AL + 1], tc[TC_AL + 2], tc[TC_ALM]
    tx0, tx1, tx2 = tc[TC_TX], tc[TC_TX + 1], tc[TC_TX + 2]
    ty0, ty1, ty2 = tc[TC_TY], tc[TC_TY + 1], tc[TC_TY + 2]
    r0, r1, r2 = tc[TC_R], tc[TC_R + 1], tc[TC_R + 2]
    tau = tc[TC_TAU]
    o = TC_B + 9 * c
    b00, b01, b02 = tc[o], tc[o + 1], tc[o + 2]
    b10, b11, b12 = tc[o + 3], tc[o + 4], tc[o + 5]
    b20, b21, b22 = tc[o + 6], tc[o + 7], tc[o + 8]
    for k in range(NZ):
        terms[0, k] = z[k]
    d0, d1, d2 = z[ID0], z[ID0 + 1], z[ID0 + 2]
    v0, v1, v2 = z[IDD0], z[IDD0 + 1], z[IDD0 + 2]
    a0, a1, a2 = z[IVA0], z[IVA0 + 1], z[IVA0 + 2]
    u0, u1, u2 = z[IVC0], z[IVC0 + 1], z[IVC0 + 2]
    fx, fy, mo = z[IFX], z[IFY], z[IMO]
    vx, vy, w = z[IVX], z[IVY], z[IW]
    # the constant forces' part of the accelerations (first order only)
    gx = mi0 * fx + mi1 * fy if ts else 0.0
    gy = mi2 * fx + mi3 * fy if ts else 0.0
    gm = alm * mo if rs else 0.0
    g0 = r0 * gm + (tx0 * gx + ty0 * gy)
    g1 = r1 * gm + (tx1 * gx + ty1 * gy)
    g2 = r2 * gm + (tx2 * gx + ty2 * gy)
    for n in range(1, nterms + 1):
        inv = _INV[n]
        p0 = (k0 * d0 + ka0 * a0 + kv0 * u0) + c0 * v0
        p1 = (k1 * d1 + ka1 * a1 + kv1 * u1) + c1 * v1
        p2 = (k2 * d2 + ka2 * a2 + kv2 * u2) + c2 * v2
        # TC_TX, TC_TY hold -t_i
        coefs[EGX, n - 1] = -(tx0 * p0 + tx1 * p1 + tx2 * p2)
        coefs[EGY, n - 1] = -(ty0 * p0 + ty1 * p1 + ty2 * p2)
        coefs[EQ, n - 1] = -(r0 * p0 + r1 * p1 + r2 * p2)
        cur = terms[n]
        if ts:
            ax = (ax0 * p0 + ax1 * p1) + (ax2 * p2 + gx)
            ay = (ay0 * p0 + ay1 * p1) + (ay2 * p2 + gy)
            cur[IXI] = vx * inv
            cur[IETA] = vy * inv
            vx = ax * inv
            vy = ay * inv
            cur[IVX] = vx
            cur[IVY] = vy
        else:
            cur[IXI] = cur[IETA] = cur[IVX] = cur[IVY] = 0.0
        if rs:
            al = (al0 * p0 + al1 * p1) + (al2 * p2 + gm)
            cur[ITH] = w * inv
            w = al * inv
            cur[IW] = w
        else:
            cur[ITH] = cur[IW] = 0.0
        # held rows (commanded voltages, the mode's constant force and moment): no change;
        # each entry is written once (no zeroing pass over the 21 rows first)
        cur[IVC0] = cur[IVC0 + 1] = cur[IVC0 + 2] = 0.0
        cur[IFX] = cur[IFY] = cur[IMO] = 0.0
        d0, d1, d2 = v0 * inv, v1 * inv, v2 * inv
        if ts or rs:
            v0 = ((b00 * p0 + b01 * p1) + (b02 * p2 + g0)) * inv
            v1 = ((b10 * p0 + b11 * p1) + (b12 * p2 + g1)) * inv
            v2 = ((b20 * p0 + b21 * p1) + (b22 * p2 + g2)) * inv
        else:  # a stuck plate: B_0 is diagonal (-1 / m_i), the three actuators apart
            v0, v1, v2 = b00 * p0 * inv, b11 * p1 * inv, b22 * p2 * inv
        q = tau * inv
        a0, a1, a2 = (u0 - a0) * q, (u1 - a1) * q, (u2 - a2) * q
        u0 = u1 = u2 = 0.0
        gx = gy = gm = g0 = g1 = g2 = 0.0
        cur[ID0], cur[ID0 + 1], cur[ID0 + 2] = d0, d1, d2
        cur[IDD0], cur[IDD0 + 1], cur[IDD0 + 2] = v0, v1, v2
        cur[IVA0], cur[IVA0 + 1], cur[IVA0 + 2] = a0, a1, a2
    p0 = (k0 * d0 + ka0 * a0 + kv0 * u0) + c0 * v0
    p1 = (k1 * d1 + ka1 * a1 + kv1 * u1) + c1 * v1
    p2 = (k2 * d2 + ka2 * a2 + kv2 * u2) + c2 * v2
    coefs[EGX, nterms] = -(tx0 * p0 + tx1 * p1 + tx2 * p2)
    coefs[EGY, nterms] = -(ty0 * p0 + ty1 * p1 + ty2 * p2)
    coefs[EQ, nterms] = -(r0 * p0 + r1 * p1 + r2 * p2)
    for n in range(nterms + 1, nterms + COEF_PAD + 1):  # _horner reads in blocks of 4
        coefs[EGX, n] = coefs[EGY, n] = coefs[EQ, n] = 0.0


@_jit
def _state_at(terms, nterms, s, z):
    """z <- the series at s (Horner per row) on rows 0-14, every row that evolves in some class
    (the held ones of the series' class come out as they were, exactly: their terms past the
    0th are 0.0; commanded voltages and force slots are never touched). The fifteen
    accumulators are locals, the orders the outer loop: fifteen independent chains in
    registers, 46-55 ns for 15 terms against 109-227 ns for the rows read and written through
    z by their index lists (planar_kernel_units.py); the same operations per row."""
    a0, a1, a2, a3, a4 = (terms[nterms, 0], terms[nterms, 1], terms[nterms, 2], terms[nterms, 3],
                          terms[nterms, 4])
    a5, a6, a7, a8, a9 = (terms[nterms, 5], terms[nterms, 6], terms[nterms, 7], terms[nterms, 8],
                          terms[nterms, 9])
    a10, a11, a12, a13, a14 = (terms[nterms, 10], terms[nterms, 11], terms[nterms, 12],
                               terms[nterms, 13], terms[nterms, 14])
    for n in range(nterms - 1, -1, -1):
        a0 = a0 * s + terms[n, 0]
        a1 = a1 * s + terms[n, 1]
        a2 = a2 * s + terms[n, 2]
        a3 = a3 * s + terms[n, 3]
        a4 = a4 * s + terms[n, 4]
        a5 = a5 * s + terms[n, 5]
        a6 = a6 * s + terms[n, 6]
        a7 = a7 * s + terms[n, 7]
        a8 = a8 * s + terms[n, 8]
        a9 = a9 * s + terms[n, 9]
        a10 = a10 * s + terms[n, 10]
        a11 = a11 * s + terms[n, 11]
        a12 = a12 * s + terms[n, 12]
        a13 = a13 * s + terms[n, 13]
        a14 = a14 * s + terms[n, 14]
    z[0], z[1], z[2], z[3], z[4], z[5], z[6], z[7] = a0, a1, a2, a3, a4, a5, a6, a7
    z[8], z[9], z[10], z[11], z[12], z[13], z[14] = a8, a9, a10, a11, a12, a13, a14


@_jit
def _velocity_coefs(terms, nterms, coefs):
    """coefs[EVX, EVY, EW, n]: Taylor coefficients of the velocities (the force rows come
    from _taylor)."""
    for n in range(nterms + 1):
        coefs[EVX, n] = terms[n, IVX]
        coefs[EVY, n] = terms[n, IVY]
        coefs[EW, n] = terms[n, IW]
    for n in range(nterms + 1, nterms + COEF_PAD + 1):
        coefs[EVX, n] = coefs[EVY, n] = coefs[EW, n] = 0.0


@_jit_inline
def _horner(coefs, e, nterms, s):
    """Series e and its derivative at s (at s = 0: the first two coefficients, as the loop
    would give them). Split in four by the power mod 4, p(s) = sum_j s^j P_j(s^4) (and the
    derivative alike): eight chains a quarter as long as one Horner chain (the evaluation is
    the event root's inner loop). Reads coefs up to nterms + 4 (zeros past nterms:
    COEF_PAD)."""
    if s == 0.0:
        return coefs[e, 0], coefs[e, 1]
    s2 = s * s
    y = s2 * s2
    a0 = a1 = a2 = a3 = 0.0
    b0 = b1 = b2 = b3 = 0.0
    for k in range(nterms >> 2, -1, -1):
        n = 4 * k
        c0, c1, c2, c3, c4 = (coefs[e, n], coefs[e, n + 1], coefs[e, n + 2], coefs[e, n + 3],
                              coefs[e, n + 4])
        a0 = a0 * y + c0
        a1 = a1 * y + c1
        a2 = a2 * y + c2
        a3 = a3 * y + c3
        b0 = b0 * y + (n + 1) * c1
        b1 = b1 * y + (n + 2) * c2
        b2 = b2 * y + (n + 3) * c3
        b3 = b3 * y + (n + 4) * c4
    return (a0 + s * a1) + s2 * (a2 + s * a3), (b0 + s * b1) + s2 * (b2 + s * b3)


@_jit_inline
def _horner2(coefs, e, f, nterms, s):
    """_horner of the series e and f."""
    p, dp = _horner(coefs, e, nterms, s)
    q, dq = _horner(coefs, f, nterms, s)
    return p, dp, q, dq


@_jit
def _kind_val(kind, coefs, nterms, s, sg, istate, fstate, fpar):
    """Event function of `kind` and its derivative at s (sg: sign for K_RBREAK)."""
    fs, ms = fpar[P_FS], fpar[P_MS]
    if kind == K_TBREAK or kind == K_LBREAK:
        a, da, b, db = _horner2(coefs, EGX, EGY, nterms, s)
        a += fstate[F_EXB]
        b += fstate[F_EYB]
        if kind == K_TBREAK:
            return a * a + b * b - fs * fs, 2.0 * (a * da + b * db)
        q, dq = _horner(coefs, EQ, nterms, s)
        q += fpar[P_MEXT]
        return ((a * a + b * b) / (fs * fs) + q * q / (ms * ms) - 1.0,
                2.0 * (a * da + b * db) / (fs * fs) + 2.0 * q * dq / (ms * ms))
    if kind == K_RBREAK:
        q, dq = _horner(coefs, EQ, nterms, s)
        q += fpar[P_MEXT]
        return sg * q - ms, sg * dq
    if kind == K_RSTOP:
        w, dw = _horner(coefs, EW, nterms, s)
        r = istate[S_RMODE]
        return -r * w, -r * dw
    vx, dvx, vy, dvy = _horner2(coefs, EVX, EVY, nterms, s)
    val = -(vx * fstate[F_U0] + vy * fstate[F_U1])
    dval = -(dvx * fstate[F_U0] + dvy * fstate[F_U1])
    if kind == K_LSTOP:
        w, dw = _horner(coefs, EW, nterms, s)
        val -= fpar[P_REFF] * w * fstate[F_U2]
        dval -= fpar[P_REFF] * dw * fstate[F_U2]
    return val, dval


@_jit
def _find_root(kind, coefs, nterms, length, sg, tol, p_lo, p_hi, istate, fstate, fpar):
    """s in (0, length] where the event function (p_lo <= 0 at 0, p_hi > 0 at length) becomes
    > 0: Newton on the series, kept in the bracket, from the secant's point (a fine cell is
    short: the function is close to linear over it, so this saves one or two evaluations
    against the midpoint)."""
    lo, hi = 0.0, length
    x = 0.5 * length
    if p_hi > p_lo:
        x = length * (-p_lo / (p_hi - p_lo))
        if not (0.0 < x < length):
            x = 0.5 * length
    for _ in range(200):
        p, dp = _kind_val(kind, coefs, nterms, x, sg, istate, fstate, fpar)
        if p > 0.0:
            hi = x
        else:
            lo = x
        if hi - lo <= tol:
            break
        xn = x - p / dp if dp != 0.0 else 0.5 * (lo + hi)
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        elif abs(xn - x) < 0.5 * tol:
            xn = x - 0.5 * tol if x == hi else x + 0.5 * tol
            if not (lo < xn < hi):
                xn = 0.5 * (lo + hi)
        x = xn
    return hi


@_jit
def _first_root(kind, coefs, nterms, length, sg, tol, p_lo, p_hi, istate, fstate, fpar):
    """_find_root, then, while the series is already > 0 halfway to that root, the root of
    the first half again (over a coarse sub-step the function can graze: this finds the first
    crossing where a single midpoint shows it, as the fine points' bisection did)."""
    s = _find_root(kind, coefs, nterms, length, sg, tol, p_lo, p_hi, istate, fstate, fpar)
    while s > 4.0 * tol:
        pm, _ = _kind_val(kind, coefs, nterms, 0.5 * s, sg, istate, fstate, fpar)
        if not (pm > 0.0):
            break
        s = _find_root(kind, coefs, nterms, 0.5 * s, sg, tol, p_lo, pm, istate, fstate, fpar)
    return s


@_jit
def _active_kinds(istate, fpar, kinds):
    if fpar[P_LAW] == LAW_LIMIT:
        kinds[0] = K_LBREAK if istate[S_TMODE] == 0 else K_LSTOP
        return 1
    kinds[0] = K_TBREAK if istate[S_TMODE] == 0 else K_TSTOP
    kinds[1] = K_RBREAK if istate[S_RMODE] == 0 else K_RSTOP
    return 2


@_jit_inline
def _earliest_event(coefs, nterms, rem, tol, istate, fstate, fpar, kinds, first):
    """The earliest switch of the active kinds within `rem` (s) on the series in coefs: (s, kind),
    kind -1 if none. first: the root on a coarse sub-step's series (the first one, _first_root),
    else within a fine cell (_find_root)."""
    nk = _active_kinds(istate, fpar, kinds)
    best_s = 2.0 * rem
    best_k = -1
    for a in range(nk):
        kind = kinds[a]
        sg = 1.0
        if kind == K_RBREAK:
            qe, _ = _horner(coefs, EQ, nterms, rem)
            qe += fpar[P_MEXT]
            sg = 1.0 if qe > 0.0 else -1.0
            pe = sg * qe - fpar[P_MS]  # = _kind_val(K_RBREAK, ..., rem, sg)
        else:
            pe, _ = _kind_val(kind, coefs, nterms, rem, sg, istate, fstate, fpar)
        if not (pe > 0.0):
            continue
        p0, _ = _kind_val(kind, coefs, nterms, 0.0, sg, istate, fstate, fpar)
        if p0 > 0.0:
            s = 0.0
        elif first:
            s = _first_root(kind, coefs, nterms, rem, sg, tol, p0, pe, istate, fstate, fpar)
        else:
            s = _find_root(kind, coefs, nterms, rem, sg, tol, p0, pe, istate, fstate, fpar)
        if s < best_s:
            best_s, best_k = s, kind
    return best_s, best_k


@_jit_inline
def _to_next_event(z, rem, c, terms, nterms, coefs, tol, istate, fstate, fpar, kinds, base, evo, nevo,
                   counters, nsw, first):
    """Advance z on the series in terms (mode class c) to its earliest switch within `rem` (s) and
    apply it, or to `rem` if there is none (done). Returns (rem left, nsw, done)."""
    if rem <= tol or nsw >= MAX_SWITCHES_PER_TICK:
        _state_at(terms, nterms, rem, z)
        return rem, nsw, True
    if istate[S_TMODE] == 1 or istate[S_RMODE] != 0:
        _velocity_coefs(terms, nterms, coefs)  # only the stop events read the velocities
    best_s, best_k = _earliest_event(coefs, nterms, rem, tol, istate, fstate, fpar, kinds, first)
    if best_k < 0:
        _state_at(terms, nterms, rem, z)
        return rem, nsw, True
    if best_s > 0.0:
        _state_at(terms, nterms, best_s, z)
    return rem - best_s, nsw + _switch(best_k, z, base, istate, fstate, fpar, counters), False


@_jit
def _resolve_cell(z, length, tc, base, istate, fstate, fpar, nterms, terms, coefs, kinds,
                  evo, nevo, counters, nsw):
    """Advance z by `length` (at most a fine cell), locating and applying every switch in it."""
    tol = fpar[P_TOL]
    rem = length
    counters[C_CELL] += 1
    while True:
        c = _mode_class(istate)
        _taylor(tc, c, z, terms, nterms, coefs)
        rem, nsw, done = _to_next_event(z, rem, c, terms, nterms, coefs, tol, istate, fstate, fpar, kinds,
                                        base, evo, nevo, counters, nsw, False)
        if done:
            return nsw


@_jit
def _slide_dir_from_velocity(z, fstate, fpar):
    lim = fpar[P_LAW] == LAW_LIMIT
    n0, n1 = z[IVX], z[IVY]
    n2 = fpar[P_REFF] * z[IW] if lim else 0.0
    sp = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    if sp > 0.0:
        fstate[F_U0] = n0 / sp
        fstate[F_U1] = n1 / sp
        fstate[F_U2] = n2 / sp
    return sp


@_jit
def _implicit_dir(ph, c, jj, zp, fstate, fpar):
    """Friction direction of a backward-Euler step: u along the velocity at the step end.

    zp holds the step end without friction. With the end velocity linear in u,
    nu(h) = nu_nf + Bm u (Bm: response to the friction direction, from the slot columns of the
    transition matrix), u = nu(h) / |nu(h)| means (s - Bm) u = nu_nf, |u| = 1, s = |nu(h)| > 0.
    Writes u to fstate; returns s (<= 0: the slide stops within the step)."""
    lim = fpar[P_LAW] == LAW_LIMIT
    fs, reff = fpar[P_FS], fpar[P_REFF]
    # nu rows: vx, vy (and R_eff omega); columns: friction direction components
    b00 = -fs * ph[c, jj, IVX, IFX]
    b01 = -fs * ph[c, jj, IVX, IFY]
    b10 = -fs * ph[c, jj, IVY, IFX]
    b11 = -fs * ph[c, jj, IVY, IFY]
    n0, n1 = zp[IVX], zp[IVY]
    b02 = b12 = b20 = b21 = 0.0
    b22 = -1.0
    n2 = 0.0
    if lim:
        b02 = -fs * reff * ph[c, jj, IVX, IMO]
        b12 = -fs * reff * ph[c, jj, IVY, IMO]
        b20 = -fs * reff * ph[c, jj, IW, IFX]
        b21 = -fs * reff * ph[c, jj, IW, IFY]
        b22 = -fs * reff * reff * ph[c, jj, IW, IMO]
        n2 = reff * zp[IW]
    s = 0.0
    u0 = u1 = u2 = 0.0
    for it in range(60):
        # solve (s I - Bm) u = nu_nf (3x3 by Cramer; the 2-D case has a decoupled third row)
        a00, a01, a02 = s - b00, -b01, -b02
        a10, a11, a12 = -b10, s - b11, -b12
        a20, a21, a22 = -b20, -b21, s - b22
        c00 = a11 * a22 - a12 * a21
        c01 = a12 * a20 - a10 * a22
        c02 = a10 * a21 - a11 * a20
        det = a00 * c00 + a01 * c01 + a02 * c02
        inv = 1.0 / det
        # inverse = adjugate / det
        i00, i01, i02 = c00 * inv, (a02 * a21 - a01 * a22) * inv, (a01 * a12 - a02 * a11) * inv
        i10, i11, i12 = c01 * inv, (a00 * a22 - a02 * a20) * inv, (a02 * a10 - a00 * a12) * inv
        i20, i21, i22 = c02 * inv, (a01 * a20 - a00 * a21) * inv, (a00 * a11 - a01 * a10) * inv
        u0 = i00 * n0 + i01 * n1 + i02 * n2
        u1 = i10 * n0 + i11 * n1 + i12 * n2
        u2 = i20 * n0 + i21 * n1 + i22 * n2
        f = u0 * u0 + u1 * u1 + u2 * u2 - 1.0
        if it == 0 and f <= 0.0:
            break  # even s = 0 leaves |u| <= 1: friction stops the slide within the step
        # f'(s) = -2 u . (s - Bm)^-1 u (Newton from s = 0: f is convex and decreasing)
        w0 = i00 * u0 + i01 * u1 + i02 * u2
        w1 = i10 * u0 + i11 * u1 + i12 * u2
        w2 = i20 * u0 + i21 * u1 + i22 * u2
        df = -2.0 * (u0 * w0 + u1 * w1 + u2 * w2)
        if not (df < 0.0):
            break
        step = f / df
        s -= step
        if abs(step) <= 1e-15 * s:
            break
    n = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    if not (n > 0.0):
        return 0.0
    fstate[F_U0], fstate[F_U1], fstate[F_U2] = u0 / n, u1 / n, u2 / n
    return s


@_jit
def _reslot(ph, c, jj, z, zp, istate, fstate, fpar, evo, nevo):
    """New friction slots in z (from fstate's direction); zp = Phi z updated for the change by
    the slot columns only (the state is linear in the slots: no new full product)."""
    ox, oy, om = z[IFX], z[IFY], z[IMO]
    _set_slots(z, istate, fstate, fpar)
    dx, dy, dm = z[IFX] - ox, z[IFY] - oy, z[IMO] - om
    for a in range(nevo[c]):
        r = evo[c, a]
        zp[r] += ph[c, jj, r, IFX] * dx + ph[c, jj, r, IFY] * dy + ph[c, jj, r, IMO] * dm
    zp[IFX], zp[IFY], zp[IMO] = z[IFX], z[IFY], z[IMO]


@_jit
def _pc_step(ph, jj, hstep, z, zp, base, istate, fstate, fpar, evo, nevo, turn_max, nsw,
             implicit_ok, counters):
    """One step of a sliding translation over the interval of ``ph[:, jj]`` (length hstep).

    Non-stiff (Fs hstep / (m |v|) < 1): the friction direction held at the midpoint
    direction (predictor-corrector, second order). Stiff (slow, close to a stop or a start):
    backward Euler in the direction (:func:`_implicit_dir`), which damps the component across
    the motion as friction does instead of letting a held direction amplify it.

    Returns 0: z advanced; 1: an event at the step end (z unchanged, the direction used held);
    2: the direction turns by more than ``turn_max`` (|u1 - u0|) over the step, or the step is
    stiff and ``implicit_ok`` is False (z unchanged).
    """
    lim = fpar[P_LAW] == LAW_LIMIT
    sp0 = _slide_dir_from_velocity(z, fstate, fpar)
    c = _mode_class(istate)
    check = nsw < MAX_SWITCHES_PER_TICK
    fstate[F_TURN2] = 0.0
    if not implicit_ok and sp0 * fpar[P_MMIN] * SPAN_RHO < fpar[P_FS] * hstep:
        return 2  # a multi-step span only where friction changes the speed little
    counters[C_STEP] += 1
    if sp0 * fpar[P_MMIN] < fpar[P_FS] * hstep:
        u0, u1, u2 = fstate[F_U0], fstate[F_U1], fstate[F_U2]
        fstate[F_U0] = fstate[F_U1] = fstate[F_U2] = 0.0
        _set_slots(z, istate, fstate, fpar)  # no friction: the end state nu_nf
        _prop_to(ph, c, jj, z, zp)
        sres = _implicit_dir(ph, c, jj, zp, fstate, fpar)
        # a slide that reverses inside the step (the end direction against the start) is an
        # event to locate, not a backward-Euler step
        back = sp0 > 0.0 and (fstate[F_U0] * u0 + fstate[F_U1] * u1 + fstate[F_U2] * u2) < 0.5
        if implicit_ok == 2 and sres > 0.0 and not back:
            # a straight span: its backward-Euler direction must stay the held one
            e0, e1, e2 = fstate[F_U0] - u0, fstate[F_U1] - u1, fstate[F_U2] - u2
            if e0 * e0 + e1 * e1 + e2 * e2 > turn_max * turn_max:
                fstate[F_U0], fstate[F_U1], fstate[F_U2] = u0, u1, u2
                _set_slots(z, istate, fstate, fpar)
                return 2
        if not (sres > 0.0) or back:
            fstate[F_U0], fstate[F_U1], fstate[F_U2] = u0, u1, u2
            if fstate[F_U0] == 0.0 and fstate[F_U1] == 0.0 and fstate[F_U2] == 0.0:
                _slide_dir_from_velocity(zp, fstate, fpar)
            _set_slots(z, istate, fstate, fpar)
            return 1
        _reslot(ph, c, jj, z, zp, istate, fstate, fpar, evo, nevo)
        if check and _event_state(base, zp, istate, fstate, fpar):
            return 1
        for k in range(NZ):
            z[k] = zp[k]
        return 0
    _set_slots(z, istate, fstate, fpar)
    _prop_to(ph, c, jj, z, zp)
    if check and _event_state(base, zp, istate, fstate, fpar):
        return 1
    n0, n1 = zp[IVX], zp[IVY]
    n2 = fpar[P_REFF] * zp[IW] if lim else 0.0
    sp = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    if sp > 0.0:
        u0, u1, u2 = fstate[F_U0], fstate[F_U1], fstate[F_U2]
        e0, e1, e2 = n0 / sp - u0, n1 / sp - u1, n2 / sp - u2
        turn2 = e0 * e0 + e1 * e1 + e2 * e2
        fstate[F_TURN2] = turn2
        if turn2 > turn_max * turn_max:
            return 2
        if turn2 > 0.0:
            m0, m1, m2 = u0 + n0 / sp, u1 + n1 / sp, u2 + n2 / sp
            mn = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
            fstate[F_U0], fstate[F_U1], fstate[F_U2] = m0 / mn, m1 / mn, m2 / mn
            _reslot(ph, c, jj, z, zp, istate, fstate, fpar, evo, nevo)
            if check and _event_state(base, zp, istate, fstate, fpar):
                return 1
    for k in range(NZ):
        z[k] = zp[k]
    return 0


@_jit
def _slide_advance(ph, rows, nmax, hstep, z, zp, base, istate, fstate, fpar, evo, nevo, turn1,
                   turn_span, nsw, stiff_span, straight, counters):
    """Advance a sliding translation by as many steps of ``ph`` (at most nmax) as possible in
    one product: up to the step before the first point where an event shows (scanned on the
    precomputed rows, the direction held), provided the direction turns by at most turn_span
    over it; if it turns more, once more over the shorter span that the measured turn says fits
    (the turn grows about linearly with the span); else a single step if it turns by at most
    turn1. Returns the steps advanced (0: an event, or a fast turn, within the next step) and
    leaves in fstate[F_SPAN] the span to try next (twice a span that fitted, or the shorter one).
    """
    sp0 = _slide_dir_from_velocity(z, fstate, fpar)
    _set_slots(z, istate, fstate, fpar)
    c = _mode_class(istate)
    # steps that stay non-stiff over a span (no span at all if even one step is stiff)
    lim_steps = SPAN_RHO * sp0 * fpar[P_MMIN] / (fpar[P_FS] * hstep)
    nscan = nmax if lim_steps >= nmax else int(lim_steps)
    implicit_span = 0
    turn_sp = turn_span
    if straight and nscan < nmax and nmax > 1:
        # a straight slide is exact with its direction held: a span of any length up to the
        # step before an event, if its direction stays within STRAIGHT_TOL over it
        nscan, implicit_span, turn_sp = nmax, 2, STRAIGHT_TOL
    if nscan <= 1 and stiff_span and nmax > 1:
        nscan, implicit_span = nmax, 1  # a slow slide: backward Euler over the span
    if nscan <= 1:
        if _pc_step(ph, 1, hstep, z, zp, base, istate, fstate, fpar, evo, nevo, turn1, nsw, 1,
                    counters) == 0:
            return 1
        return 0
    found = 0
    if nsw < MAX_SWITCHES_PER_TICK:
        for q in range(1, nscan + 1):
            if _event_rows(rows, c, q, z, istate, fstate, fpar):
                found = q
                break
    nmax = nscan
    span = found - 1 if found > 0 else nmax
    if span > 1:
        r = _pc_step(ph, span, span * hstep, z, zp, base, istate, fstate, fpar, evo, nevo,
                     turn_sp, nsw, implicit_span, counters)
        if r == 0:
            fstate[F_SPAN] = 2.0 * span
            return span
        if r == 2 and implicit_span == 0 and fstate[F_TURN2] > 0.0:
            l2 = int(0.8 * span * turn_span / math.sqrt(fstate[F_TURN2]))
            fstate[F_SPAN] = max(l2, 1)
            if 2 <= l2 < span:
                if _pc_step(ph, l2, l2 * hstep, z, zp, base, istate, fstate, fpar, evo, nevo,
                            turn_span, nsw, 0, counters) == 0:
                    return l2
    if span >= 1:
        if _pc_step(ph, 1, hstep, z, zp, base, istate, fstate, fpar, evo, nevo, turn1, nsw, 1,
                    counters) == 0:
            return 1
    return 0


@_jit
def _fine_interval(z, fphis, frows, tc, base, istate, fstate, fpar, nterms, terms, coefs,
                   kinds, evo, nevo, zp, counters, nsw, m0):
    """Advance z over one coarse interval at the fine resolution (an event was detected in it,
    or a sliding direction turns fast in it). Sliding translation goes over spans of fine cells
    (predictor-corrector; the first span tried is fstate[F_SPAN] cells); stuck translation scans
    the fine points (exact LTI). Starts at fine point m0 (z is there)."""
    n_fine = fphis.shape[1] - 1
    hf = fpar[P_H] / n_fine
    m = m0
    counters[C_FINE] += 1
    while m < n_fine:
        if istate[S_TMODE] == 1:
            n = _slide_advance(fphis, frows, min(n_fine - m, int(fstate[F_SPAN])), hf, z, zp,
                               base, istate, fstate, fpar, evo, nevo, 1e300, fpar[P_TURN_FINE],
                               nsw, True, False, counters)
            if n == 0:
                nsw = _resolve_cell(z, hf, tc, base, istate, fstate, fpar, nterms, terms,
                                    coefs, kinds, evo, nevo, counters, nsw)
                n = 1
            m += n
            continue
        c = _mode_class(istate)
        left = n_fine - m
        if nsw >= MAX_SWITCHES_PER_TICK or not _event_rows(frows, c, left, z, istate, fstate, fpar):
            _prop(fphis, c, left, z)
            return nsw
        lo, hi = 0, left
        while hi - lo > 1:
            mid = (lo + hi) >> 1
            if _event_rows(frows, c, mid, z, istate, fstate, fpar):
                hi = mid
            else:
                lo = mid
        if lo > 0:
            _prop(fphis, c, lo, z)
            m += lo
        nsw = _resolve_cell(z, hf, tc, base, istate, fstate, fpar, nterms, terms, coefs,
                            kinds, evo, nevo, counters, nsw)
        m += 1
    return nsw


@_jit
def _straight(terms, nterms, length, fstate):
    """Is the translation's velocity series along the held direction u over [0, length]?
    The sum of |v_n . u_perp| length^n (a bound on the velocity across u) within STRAIGHT_TOL
    of that of |v_n . u|: holding u is then the exact friction law (a turn below it changes the
    friction impulse by less than that fraction)."""
    u0, u1 = fstate[F_U0], fstate[F_U1]
    par = perp = 0.0
    hp = 1.0
    for n in range(nterms + 1):
        vx, vy = terms[n, IVX], terms[n, IVY]
        par += abs(vx * u0 + vy * u1) * hp
        perp += abs(vy * u0 - vx * u1) * hp
        hp *= length
    return perp <= STRAIGHT_TOL * par


@_jit
def _straight_start(z, base, tc, fstate, length):
    """_straight's test on the first two terms only (velocity and acceleration, from the
    state): a slide whose acceleration already leaves u is not straight (saves the series)."""
    u0, u1 = fstate[F_U0], fstate[F_U1]
    fx = _bdot(base, EGX, z) + z[IFX]
    fy = _bdot(base, EGY, z) + z[IFY]
    ax = tc[TC_MI] * fx + tc[TC_MI + 1] * fy
    ay = tc[TC_MI + 2] * fx + tc[TC_MI + 3] * fy
    par = abs(z[IVX] * u0 + z[IVY] * u1) + abs(ax * u0 + ay * u1) * length
    perp = abs(z[IVY] * u0 - z[IVX] * u1) + abs(ay * u0 - ax * u1) * length
    return perp <= STRAIGHT_TOL * par


# ------------------------------------------------------------------------------ turning slides
@_jit
def _taylor_nl(tc, c, z, terms, nterms, coefs, nl, fstate, fpar):
    """_taylor of a sliding translation whose direction turns: the friction force is the
    series of -Fs nu / |nu| itself (automatic differentiation of the friction law), not held.

    nu = (vx, vy) (decoupled law) or (vx, vy, R_eff omega) (limit surface). Per order m, with
    the series w[0..m] of a vector along nu known: sigma = |w| from sigma^2 = w . w by Cauchy
    products (sigma[m] = (q[m] - sum_{k=1}^{m-1} sigma[k] sigma[m-k]) / (2 sigma[0])), the unit
    direction u = w / sigma from sigma u = w (u[m] = (w[m] - sum_{k=1}^{m} sigma[k] u[m-k]) /
    sigma[0]); the force -Fs u[m] (moment -Fs R_eff u2[m] on the limit surface) enters the
    order-(m+1) accelerations through the same factored recursion as the held constant forces
    do at the first order. Moving, w = nu. From rest (nu(0) = 0, just after a breakaway or a
    reversal), w = nu / s, nu[m+1] = w[m]: u(0) is the breakaway direction in fstate and each
    order's w[m] is the solution of a 2x2 (3x3) linear system, (1 + Fs / ((m+1) sigma0) Mi P)
    w[m] = (the rest of nu[m+1]), P the projection across u(0), Mi the generalised inverse mass:
    the series is analytic there, where that of |nu| is not.
    nl[0..3, m] holds sigma, u0, u1, u2, nl[4..6, m] w.

    Returns the step the series supports (Jorba & Zou 2005): w's coefficients of the last two
    orders j against eps sigma0 (eps = fpar[P_NL_EPS]), h = NL_SAFETY min_j (eps sigma0 /
    |w_j|)^(1/j); 0.0 where no series is found (at rest under a force that does not move it)."""
    rs = c % 2 == 1
    lim = fpar[P_LAW] == LAW_LIMIT
    fs, reff = fpar[P_FS], fpar[P_REFF]
    ex, ey, mx = fstate[F_EXB], fstate[F_EYB], fpar[P_MEXT]
    k0, k1, k2 = tc[TC_K], tc[TC_K + 1], tc[TC_K + 2]
    c0, c1, c2 = tc[TC_C], tc[TC_C + 1], tc[TC_C + 2]
    ka0, ka1, ka2 = tc[TC_A], tc[TC_A + 1], tc[TC_A + 2]
    kv0, kv1, kv2 = tc[TC_V], tc[TC_V + 1], tc[TC_V + 2]
    ax0, ax1, ax2 = tc[TC_AX], tc[TC_AX + 1], tc[TC_AX + 2]
    ay0, ay1, ay2 = tc[TC_AY], tc[TC_AY + 1], tc[TC_AY + 2]
    mi0, mi1, mi2, mi3 = tc[TC_MI], tc[TC_MI + 1], tc[TC_MI + 2], tc[TC_MI + 3]
    al0, al1, al2, alm = tc[TC_AL], tc[TC_AL + 1], tc[TC_AL + 2], tc[TC_ALM]
    tx0, tx1, tx2 = tc[TC_TX], tc[TC_TX + 1], tc[TC_TX + 2]
    ty0, ty1, ty2 = tc[TC_TY], tc[TC_TY + 1], tc[TC_TY + 2]
    r0, r1, r2 = tc[TC_R], tc[TC_R + 1], tc[TC_R + 2]
    tau = tc[TC_TAU]
    mw = reff * reff * alm if lim else 0.0  # R_eff omega's rate per unit of u2 force (/ -Fs)
    o = TC_B + 9 * c
    b00, b01, b02 = tc[o], tc[o + 1], tc[o + 2]
    b10, b11, b12 = tc[o + 3], tc[o + 4], tc[o + 5]
    b20, b21, b22 = tc[o + 6], tc[o + 7], tc[o + 8]
    for k in range(NZ):
        terms[0, k] = z[k]
    d0, d1, d2 = z[ID0], z[ID0 + 1], z[ID0 + 2]
    v0, v1, v2 = z[IDD0], z[IDD0 + 1], z[IDD0 + 2]
    a0, a1, a2 = z[IVA0], z[IVA0 + 1], z[IVA0 + 2]
    u0, u1, u2 = z[IVC0], z[IVC0 + 1], z[IVC0 + 2]
    vx, vy, w = z[IVX], z[IVY], z[IW]
    wr = reff * w if lim else 0.0
    s0 = math.sqrt(vx * vx + vy * vy + wr * wr)
    rest = not (s0 > 0.0)
    f0, f1, f2 = fstate[F_U0], fstate[F_U1], fstate[F_U2] if lim else 0.0
    inv_s0 = 1.0 / s0 if not rest else 0.0
    mo_held = z[IMO]  # the decoupled law's rotation friction (constant sign) and load
    for n in range(1, nterms + 1):
        m = n - 1
        inv = _INV[n]
        p0 = (k0 * d0 + ka0 * a0 + kv0 * u0) + c0 * v0
        p1 = (k1 * d1 + ka1 * a1 + kv1 * u1) + c1 * v1
        p2 = (k2 * d2 + ka2 * a2 + kv2 * u2) + c2 * v2
        # w[m]: the velocity's order-m coefficient (moving), or its order-(m+1) one (rest)
        if rest:
            # nu[m+1] without friction's order-m part: cw = (AX p, AY p, R_eff alpha p) / (m+1)
            cx = (ax0 * p0 + ax1 * p1 + ax2 * p2) * inv
            cy = (ay0 * p0 + ay1 * p1 + ay2 * p2) * inv
            cw = reff * (al0 * p0 + al1 * p1 + al2 * p2) * inv if lim else 0.0
            if m == 0:
                cx += (mi0 * ex + mi1 * ey) * inv
                cy += (mi2 * ex + mi3 * ey) * inv
                if lim:
                    cw += reff * alm * mx * inv
                # the breakaway direction makes w0 = cw - Fs Mi u0 parallel to u0
                wx = cx - fs * (mi0 * f0 + mi1 * f1)
                wy = cy - fs * (mi2 * f0 + mi3 * f1)
                ww = cw - fs * mw * f2
                s0 = math.sqrt(wx * wx + wy * wy + ww * ww)
                if not (s0 > 0.0):
                    return 0.0
                inv_s0 = 1.0 / s0
        else:
            wx, wy, ww = vx, vy, wr
        if m == 0:
            sm = s0
            if rest:
                e0, e1, e2 = f0, f1, f2
            else:
                e0, e1, e2 = vx * inv_s0, vy * inv_s0, wr * inv_s0
        else:
            # A = sum_{k=1}^{m-1} w[k] . w[m-k] - sigma[k] sigma[m-k] (symmetric: counted once)
            qm = 0.0
            ss = 0.0
            for k in range(1, (m + 1) >> 1):
                j = m - k
                qm += nl[4, k] * nl[4, j] + nl[5, k] * nl[5, j] + nl[6, k] * nl[6, j]
                ss += nl[0, k] * nl[0, j]
            qm = 2.0 * (qm - ss)
            if m % 2 == 0:
                k = m >> 1
                qm += (nl[4, k] * nl[4, k] + nl[5, k] * nl[5, k] + nl[6, k] * nl[6, k]
                       - nl[0, k] * nl[0, k])
            # r = sum_{k=1}^{m-1} sigma[k] u[m-k]
            t0_ = t1_ = t2_ = 0.0
            for k in range(1, m):
                sk = nl[0, k]
                t0_ -= sk * nl[1, m - k]
                t1_ -= sk * nl[2, m - k]
                t2_ -= sk * nl[3, m - k]
            h0, h1, h2 = nl[1, 0], nl[2, 0], nl[3, 0]  # u[0]
            hs = 0.5 * qm * inv_s0  # sigma[m] = u[0] . w[m] + hs
            if rest:
                # u[m] = (P w[m] - rr) / sigma0, rr = hs u[0] - t; w[m] = cw - beta Mi u[m]
                rr0, rr1, rr2 = hs * h0 - t0_, hs * h1 - t1_, hs * h2 - t2_
                bt = fs * inv * inv_s0
                # (1 + bt Mi P) w = cw + bt Mi rr, P = 1 - u0 u0^T
                g0_ = mi0 * h0 + mi1 * h1
                g1_ = mi2 * h0 + mi3 * h1
                g2_ = mw * h2
                m00, m01, m02 = 1.0 + bt * (mi0 - g0_ * h0), bt * (mi1 - g0_ * h1), -bt * g0_ * h2
                m10, m11, m12 = bt * (mi2 - g1_ * h0), 1.0 + bt * (mi3 - g1_ * h1), -bt * g1_ * h2
                m20, m21, m22 = -bt * g2_ * h0, -bt * g2_ * h1, 1.0 + bt * (mw - g2_ * h2)
                y0 = cx + bt * (mi0 * rr0 + mi1 * rr1)
                y1 = cy + bt * (mi2 * rr0 + mi3 * rr1)
                y2 = cw + bt * mw * rr2
                q00 = m11 * m22 - m12 * m21
                q01 = m12 * m20 - m10 * m22
                q02 = m10 * m21 - m11 * m20
                det = m00 * q00 + m01 * q01 + m02 * q02
                if not (abs(det) > 0.0):
                    return 0.0  # no series (a breakaway at the threshold to rounding)
                di = 1.0 / det
                wx = (q00 * y0 + (m02 * m21 - m01 * m22) * y1 + (m01 * m12 - m02 * m11) * y2) * di
                wy = (q01 * y0 + (m00 * m22 - m02 * m20) * y1 + (m02 * m10 - m00 * m12) * y2) * di
                ww = (q02 * y0 + (m01 * m20 - m00 * m21) * y1 + (m00 * m11 - m01 * m10) * y2) * di
            sm = h0 * wx + h1 * wy + h2 * ww + hs
            e0 = (wx - sm * h0 + t0_) * inv_s0
            e1 = (wy - sm * h1 + t1_) * inv_s0
            e2 = (ww - sm * h2 + t2_) * inv_s0
        nl[0, m] = sm
        nl[1, m], nl[2, m], nl[3, m] = e0, e1, e2
        nl[4, m], nl[5, m], nl[6, m] = wx, wy, ww
        fx = -fs * e0
        fy = -fs * e1
        if m == 0:
            fx += ex
            fy += ey
        gx = mi0 * fx + mi1 * fy
        gy = mi2 * fx + mi3 * fy
        gm = 0.0
        if lim:
            mo = -fs * reff * e2
            if m == 0:
                mo += mx
            gm = alm * mo
        elif rs and m == 0:
            gm = alm * mo_held
        g0 = r0 * gm + (tx0 * gx + ty0 * gy)
        g1 = r1 * gm + (tx1 * gx + ty1 * gy)
        g2 = r2 * gm + (tx2 * gx + ty2 * gy)
        coefs[EGX, m] = -(tx0 * p0 + tx1 * p1 + tx2 * p2)
        coefs[EGY, m] = -(ty0 * p0 + ty1 * p1 + ty2 * p2)
        coefs[EQ, m] = -(r0 * p0 + r1 * p1 + r2 * p2)
        cur = terms[n]
        ax = (ax0 * p0 + ax1 * p1) + (ax2 * p2 + gx)
        ay = (ay0 * p0 + ay1 * p1) + (ay2 * p2 + gy)
        cur[IXI] = vx * inv
        cur[IETA] = vy * inv
        vx = ax * inv
        vy = ay * inv
        cur[IVX] = vx
        cur[IVY] = vy
        if rs:
            al = (al0 * p0 + al1 * p1) + (al2 * p2 + gm)
            cur[ITH] = w * inv
            w = al * inv
            cur[IW] = w
        else:
            cur[ITH] = cur[IW] = 0.0
        wr = reff * w if lim else 0.0
        cur[IVC0] = cur[IVC0 + 1] = cur[IVC0 + 2] = 0.0
        cur[IFX] = cur[IFY] = cur[IMO] = 0.0
        d0, d1, d2 = v0 * inv, v1 * inv, v2 * inv
        v0 = ((b00 * p0 + b01 * p1) + (b02 * p2 + g0)) * inv
        v1 = ((b10 * p0 + b11 * p1) + (b12 * p2 + g1)) * inv
        v2 = ((b20 * p0 + b21 * p1) + (b22 * p2 + g2)) * inv
        q = tau * inv
        a0, a1, a2 = (u0 - a0) * q, (u1 - a1) * q, (u2 - a2) * q
        u0 = u1 = u2 = 0.0
        cur[ID0], cur[ID0 + 1], cur[ID0 + 2] = d0, d1, d2
        cur[IDD0], cur[IDD0 + 1], cur[IDD0 + 2] = v0, v1, v2
        cur[IVA0], cur[IVA0 + 1], cur[IVA0 + 2] = a0, a1, a2
    p0 = (k0 * d0 + ka0 * a0 + kv0 * u0) + c0 * v0
    p1 = (k1 * d1 + ka1 * a1 + kv1 * u1) + c1 * v1
    p2 = (k2 * d2 + ka2 * a2 + kv2 * u2) + c2 * v2
    coefs[EGX, nterms] = -(tx0 * p0 + tx1 * p1 + tx2 * p2)
    coefs[EGY, nterms] = -(ty0 * p0 + ty1 * p1 + ty2 * p2)
    coefs[EQ, nterms] = -(r0 * p0 + r1 * p1 + r2 * p2)
    for n in range(nterms + 1, nterms + COEF_PAD + 1):
        coefs[EGX, n] = coefs[EGY, n] = coefs[EQ, n] = 0.0
    # the adaptive step from w's last two coefficients (nl rows 4-6, orders up to nterms - 1)
    hmin = 1e300
    tol = fpar[P_NL_EPS] * s0
    for j in range(nterms - 2, nterms):
        cx, cy, cw = nl[4, j], nl[5, j], nl[6, j]
        cn = math.sqrt(cx * cx + cy * cy + cw * cw)
        if not (cn <= 1e300):
            return 0.0  # overflowed (no usable radius): the fine cells take it
        if cn > 0.0:
            hj = (tol / cn) ** (1.0 / j)
            if hj < hmin:
                hmin = hj
    return NL_SAFETY * hmin


@_jit
def _turning_step(z, fphis, frows, tc, base, istate, fstate, fpar, nterms, nterms_c, terms,
                  coefs, kinds, evo, nevo, zp, counters, nsw, nl, t, g, span):
    """One step of a sliding translation whose direction turns (or the limit surface's joint
    slide), at t (s past the sub-step's starting sub-point; the current sub-step ends at g,
    the tick at span): on its own nonlinear series (_taylor_nl: the friction direction is the
    velocity's, to the series' order) over the step that series supports, which may run past
    g up to the tick end, its events located on it as in the exact modes. Where that step is
    shorter than fpar[P_NL_MIN] fine cells (a slow slide, close to a stop) the rest of the
    sub-step goes at the fine points (_fine_interval: backward Euler, the stop and reversal
    events). Returns (nsw, t, sub-steps): sub-steps > 0 when it ended at that sub-point
    (counted from the start), 0 when it stopped at t inside the tick."""
    h = fpar[P_H]
    n_fine = fphis.shape[1] - 1
    hf = h / n_fine
    rem = g - t
    c = _mode_class(istate)
    hnl = _taylor_nl(tc, c, z, terms, nterms_c, coefs, nl, fstate, fpar)
    if hnl >= rem or hnl >= fpar[P_NL_MIN] * hf:
        length = min(hnl, span - t)
        counters[C_NL] += 1
        left, nsw, done = _to_next_event(z, length, c, terms, nterms_c, coefs, fpar[P_TOL],
                                         istate, fstate, fpar, kinds, base, evo, nevo,
                                         counters, nsw, True)
        if istate[S_TMODE] == 1:
            # the next step's friction direction: the velocity's
            _slide_dir_from_velocity(z, fstate, fpar)
            _set_slots(z, istate, fstate, fpar)
        if done and length == span - t:
            return nsw, t + length, int(span / h + 0.5)  # the tick end
        return nsw, t + (length if done else length - left), 0
    ksub = int(g / h + 0.5)
    off = h - rem
    if off <= fpar[P_TOL]:
        return _fine_interval(z, fphis, frows, tc, base, istate, fstate, fpar, nterms, terms,
                              coefs, kinds, evo, nevo, zp, counters, nsw, 0), g, ksub
    m = min(int(off / hf), n_fine - 1)
    part = (m + 1) * hf - off
    if part > 0.0:
        nsw = _resolve_cell(z, part, tc, base, istate, fstate, fpar, nterms, terms, coefs,
                            kinds, evo, nevo, counters, nsw)
    if m + 1 < n_fine:
        nsw = _fine_interval(z, fphis, frows, tc, base, istate, fstate, fpar, nterms, terms,
                             coefs, kinds, evo, nevo, zp, counters, nsw, m + 1)
    return nsw, g, ksub


@_jit
def _coarse_interval(z, fphis, frows, tc, base, istate, fstate, fpar, nterms, nterms_c, terms,
                     coefs, kinds, evo, nevo, zp, counters, nsw, nl, nsub):
    """Advance z from a sub-point (nsub sub-steps left in the tick) over the sub-step in which
    an event showed, or a sliding direction turns. Returns (nsw, sub-steps advanced: 1 unless
    a turning slide ran on past the sub-point).

    In the exact modes every switch is located on the sub-step's own Taylor series (nterms_c
    terms, no fine cells), the state computed only at the events. A sliding translation
    (decoupled law) is an exact mode while it is straight (_straight: its velocity series along
    the held direction); one whose direction turns, or the limit surface's joint slide, goes
    by _turning_step."""
    h = fpar[P_H]
    tol = fpar[P_TOL]
    t = 0.0  # advanced from the starting sub-point
    g = h  # the sub-point the current sub-step ends at
    counters[C_COARSE] += 1
    while True:
        c = _mode_class(istate)
        rem = g - t
        if istate[S_TMODE] == 1:
            straight = False
            if fpar[P_LAW] == LAW_DECOUPLED:
                _slide_dir_from_velocity(z, fstate, fpar)  # at rest: the breakaway direction
                _set_slots(z, istate, fstate, fpar)
                if _straight_start(z, base, tc, fstate, rem):
                    _taylor(tc, c, z, terms, nterms_c, coefs)
                    straight = _straight(terms, nterms_c, rem, fstate)
            if not straight:
                nsw, t, ksub = _turning_step(z, fphis, frows, tc, base, istate, fstate, fpar,
                                             nterms, nterms_c, terms, coefs, kinds, evo, nevo,
                                             zp, counters, nsw, nl, t, g, nsub * h)
                if ksub > 0:
                    return nsw, ksub
                while g <= t:
                    g += h
                continue
        else:
            _taylor(tc, c, z, terms, nterms_c, coefs)
        left, nsw, done = _to_next_event(z, rem, c, terms, nterms_c, coefs, tol, istate, fstate,
                                         fpar, kinds, base, evo, nevo, counters, nsw, True)
        if done:
            return nsw, int(g / h + 0.5)
        t += rem - left


@_jit
def run_ticks(drive, out, z, istate, fstate, counters, phis, rows, fphis, frows, tc, base,
              evo, nevo, fpar, nterms, nterms_c, zp, terms, coefs, kinds, nl):
    """Advance the plant by drive.shape[0] ticks in place.

    drive : (n, 3) commanded piezo voltages, V; out : (n, 3) pose [x, y, theta] at each tick's
    start (m, m, rad). phis/rows: (4, K+1, ...) transition matrices / functional rows at the
    coarse sub-points of a tick; fphis/frows: (4, M+1, ...) at the fine points of a coarse
    interval; tc: the Taylor recursion's coefficients (see TC_*); base: (3, NZ) rows of G x,
    G y, Q; evo/nevo: evolving rows per class; nterms / nterms_c: Taylor terms of a fine cell /
    of a coarse sub-step.
    """
    k_sub = phis.shape[1] - 1
    ext = fpar[P_FEXTX] != 0.0 or fpar[P_FEXTY] != 0.0
    lim = fpar[P_LAW] == LAW_LIMIT
    for i in range(drive.shape[0]):
        out[i, 0] = fstate[F_X]
        out[i, 1] = fstate[F_Y]
        out[i, 2] = fstate[F_TH]
        z[IVC0] = drive[i, 0]
        z[IVC0 + 1] = drive[i, 1]
        z[IVC0 + 2] = drive[i, 2]
        istate[S_TICK] += 1
        if ext:
            # the external force is fixed in the world: body components at this tick's angle
            ct, st = math.cos(fstate[F_TH]), math.sin(fstate[F_TH])
            fstate[F_EXB] = ct * fpar[P_FEXTX] + st * fpar[P_FEXTY]
            fstate[F_EYB] = -st * fpar[P_FEXTX] + ct * fpar[P_FEXTY]
            _set_slots(z, istate, fstate, fpar)
        nsw = 0
        # Vc jumps at the tick start: a stuck group can be beyond its threshold at s = 0.
        if lim:
            if istate[S_TMODE] == 0 and _event_state(base, z, istate, fstate, fpar):
                nsw += _switch(K_LBREAK, z, base, istate, fstate, fpar, counters)
        else:
            if istate[S_TMODE] == 0:
                gx = _bdot(base, EGX, z) + fstate[F_EXB]
                gy = _bdot(base, EGY, z) + fstate[F_EYB]
                if gx * gx + gy * gy > fpar[P_FS] * fpar[P_FS]:
                    nsw += _switch(K_TBREAK, z, base, istate, fstate, fpar, counters)
            if istate[S_RMODE] == 0:
                q = _bdot(base, EQ, z) + fpar[P_MEXT]
                if q > fpar[P_MS] or q < -fpar[P_MS]:
                    nsw += _switch(K_RBREAK, z, base, istate, fstate, fpar, counters)
        j = 0
        while j < k_sub:
            if istate[S_TMODE] == 1:
                counters[C_SLIDE] += 1
                straight = False
                if not lim and k_sub - j > 1:
                    _slide_dir_from_velocity(z, fstate, fpar)
                    _set_slots(z, istate, fstate, fpar)
                    straight = _straight_start(z, base, tc, fstate, (k_sub - j) * fpar[P_H])
                n = _slide_advance(phis, rows, k_sub - j, fpar[P_H], z, zp, base, istate, fstate,
                                   fpar, evo, nevo, fpar[P_TURN], fpar[P_TURN_SPAN], nsw, False,
                                   straight, counters)
                if n == 0:
                    # a sub-step turning by T > P_TURN: start from the span that T says fits
                    n_fine = fphis.shape[1] - 1
                    t2 = fstate[F_TURN2]
                    fstate[F_SPAN] = n_fine
                    if t2 > fpar[P_TURN] * fpar[P_TURN]:
                        fstate[F_SPAN] = max(1, int(0.8 * n_fine * fpar[P_TURN_FINE]
                                                    / math.sqrt(t2)))
                    nsw, n = _coarse_interval(z, fphis, frows, tc, base, istate, fstate,
                                              fpar, nterms, nterms_c, terms, coefs, kinds, evo,
                                              nevo, zp, counters, nsw, nl, k_sub - j)
                j += n
                continue
            c = _mode_class(istate)
            found = 0
            if nsw < MAX_SWITCHES_PER_TICK:
                for q in range(1, k_sub - j + 1):
                    if _event_rows(rows, c, q, z, istate, fstate, fpar):
                        found = q
                        break
            if found == 0:
                _prop(phis, c, k_sub - j, z)
                break
            if found > 1:
                _prop(phis, c, found - 1, z)
            j += found - 1
            fstate[F_SPAN] = fphis.shape[1] - 1
            nsw, n = _coarse_interval(z, fphis, frows, tc, base, istate, fstate, fpar, nterms,
                                      nterms_c, terms, coefs, kinds, evo, nevo, zp, counters,
                                      nsw, nl, k_sub - j)
            j += n
        if nsw >= MAX_SWITCHES_PER_TICK:
            counters[C_CAPPED] += 1
        # Fold the tick's body-frame motion into the world pose; keep the world velocity
        # continuous as the body axes turn by dtheta.
        th = fstate[F_TH]
        ct, st = math.cos(th), math.sin(th)
        xi, eta, dth = z[IXI], z[IETA], z[ITH]
        fstate[F_X] += ct * xi - st * eta
        fstate[F_Y] += st * xi + ct * eta
        fstate[F_TH] = th + dth
        if dth != 0.0:
            cd, sd = math.cos(dth), math.sin(dth)
            vx, vy = z[IVX], z[IVY]
            z[IVX] = cd * vx + sd * vy
            z[IVY] = -sd * vx + cd * vy
        z[IXI] = 0.0
        z[IETA] = 0.0
        z[ITH] = 0.0
