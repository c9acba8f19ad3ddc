"""Numba tick loop of the general 1-D plant (idmbench.model.general_plant): fixed-step RK4 of the
mechanics with explicit stuck / sliding modes and switches located inside the step.

State ``y = [x1, v1, r, v2, z, fh]`` (m, m/s, m, m/s, m, N): slider, counter-mass relative to
the slider (``r = x2 - x1``, translation invariant as in the exact kernel), the bristle
deflection of a LuGre / Dahl friction and the state of a Dahl element in the external forces.
The amplifier is not integrated: within a tick its input is constant and its output
``Va(t)``, ``Va'(t)`` is known in closed form (first order, first order with a slew limit of
its output rate, second order), so only the mechanics carry RK4's truncation error. The
drive-chain state ``amp = [Va, Va', h]`` is advanced tick by tick by the same closed form; h is
a Bouc-Wen hysteresis driven by Va (the piezo sees Va - h), solved exactly in Va
(:func:`idmbench.model._form_kernels.bw_segment`): with a first-order amplifier Va is monotonic
within a tick, so h at any instant is the tick-start h carried over Va's travel since.

Modes (istate[0]): 0 stuck (x1 held, v1 = 0), +1 / -1 sliding, 2 free (LuGre / Dahl: friction
is a state force, no stuck mode). Each RK4 step is checked at its end: sliding, the slider
velocity changed sign (stop); stuck, the force friction must cancel left the static band
(breakaway). The switch instant is located on the step length by Illinois regula falsi
(each trial one RK4 step from the step's start), the mode switched there (v1 set exactly to 0
at a stop, and a stop decides at once: stick or slide on), and the rest of the step done in
the new mode. A slew limit's end inside a tick is a step boundary too (the amplifier rate has
a kink there).
"""

from __future__ import annotations

import math

from numba import njit

from idmbench.model._form_kernels import bw_segment

NY = 6
X1, V1, R, V2, Z, FH = 0, 1, 2, 3, 4, 5

STUCK, SLIDE_POS, SLIDE_NEG, FREE = 0, 1, -1, 2

# Force-term kinds (general_plant.TERM_KINDS is the same order).
(T_CONST, T_X, T_V, T_VABSV, T_SIGNV, T_SINX, T_COSX, T_SINT, T_COST, T_DRIVE, T_DRIVE_RATE,
 T_T, T_TANHX, T_MUSINX, T_MUCOSX, T_DAHL) = range(16)

# fpar slots.
(P_K, P_C, P_D, P_M, P_MC, P_TAU, P_AMP_ORDER, P_W, P_ZETA, P_SLEW, P_FK_POS, P_FK_NEG,
 P_FS_POS, P_FS_NEG, P_VS, P_DELTA, P_SIG0, P_SIG1, P_SIG2, P_DT, P_TOL, P_E0, P_ES, P_BOW, P_SKEW,
 P_VREF, P_NDAHL, P_BWA, P_BWB, P_BWG) = range(30)
N_FPAR = 30

MAX_EVENTS_PER_TICK = 64
C_STICK, C_BREAKAWAY, C_REVERSAL, C_CAPPED = 0, 1, 2, 3
N_COUNTERS = 4

_jit = njit(cache=True, _nrt=False)
TWO_PI = 2.0 * math.pi


@_jit
def _amp(amp, vc, t, fpar, out):
    """Amplifier output and its rate at tick-local time t (s) from the tick-start state amp."""
    va0 = amp[0]
    order = fpar[P_AMP_ORDER]
    if order == 2.0:
        w, zeta = fpar[P_W], fpar[P_ZETA]
        x0, xd0 = va0 - vc, amp[1]
        if zeta < 1.0 - 1e-9:
            sig = zeta * w
            wd = w * math.sqrt(1.0 - zeta * zeta)
            e = math.exp(-sig * t)
            cs, sn = math.cos(wd * t), math.sin(wd * t)
            out[0] = vc + e * (x0 * cs + (xd0 + sig * x0) / wd * sn)
            out[1] = e * (xd0 * cs - (sig * xd0 + w * w * x0) / wd * sn)
        elif zeta > 1.0 + 1e-9:
            q = w * math.sqrt(zeta * zeta - 1.0)
            l1, l2 = -zeta * w + q, -zeta * w - q
            a = (xd0 - l2 * x0) / (l1 - l2)
            b = x0 - a
            e1, e2 = math.exp(l1 * t), math.exp(l2 * t)
            out[0] = vc + a * e1 + b * e2
            out[1] = a * l1 * e1 + b * l2 * e2
        else:
            e = math.exp(-w * t)
            out[0] = vc + (x0 + (xd0 + w * x0) * t) * e
            out[1] = (xd0 - w * (xd0 + w * x0) * t) * e
        return
    tau = fpar[P_TAU]
    u0 = vc - va0
    s = fpar[P_SLEW]
    if s > 0.0 and abs(u0) > s * tau:
        sg = 1.0 if u0 > 0.0 else -1.0
        t1 = (abs(u0) - s * tau) / s  # the rate limit holds until |vc - Va| = s tau
        if t < t1:
            out[0] = va0 + sg * s * t
            out[1] = sg * s
            return
        e = math.exp(-(t - t1) / tau)
        out[0] = vc - sg * s * tau * e
        out[1] = sg * s * e
        return
    e = math.exp(-t / tau)
    out[0] = vc + (va0 - vc) * e
    out[1] = -(va0 - vc) / tau * e


@_jit
def slew_end(amp, vc, fpar):
    """Tick-local time at which a slew-limited amplifier leaves its rate limit (-1: none)."""
    if fpar[P_AMP_ORDER] == 2.0 or fpar[P_SLEW] <= 0.0:
        return -1.0
    s, tau = fpar[P_SLEW], fpar[P_TAU]
    u0 = abs(vc - amp[0])
    if u0 <= s * tau:
        return -1.0
    return (u0 - s * tau) / s


@_jit
def bw_zero_time(amp, vc, fpar):
    """Tick-local time at which the Bouc-Wen h crosses 0 (-1: not within the tick). Its rate
    has a kink there (the gamma |h| term), which becomes a step boundary. First-order amplifier."""
    a, b, g = fpar[P_BWA], fpar[P_BWB], fpar[P_BWG]
    h, du = amp[2], vc - amp[0]
    if g == 0.0 or h == 0.0 or du == 0.0 or h * du > 0.0:
        return -1.0  # no kink, or Va moves the way h points (away from 0)
    lam = b - g  # dh/du = s alpha - (beta - gamma) h while h is on the other side of 0
    if abs(lam) < 1e-12:
        u0 = abs(h) / a if a > 0.0 else -1.0
    else:
        heq = (a if du > 0.0 else -a) / lam
        q = (h - heq) / (0.0 - heq)
        u0 = math.log(q) / lam if q > 0.0 else -1.0
    if not u0 > 0.0:
        return -1.0
    tau, s, big = fpar[P_TAU], fpar[P_SLEW], abs(du)
    if u0 >= big:
        return -1.0
    if s > 0.0 and big > s * tau:  # on the rate limit until t1, then the exponential tail
        t1 = (big - s * tau) / s
        if u0 <= s * t1:
            return u0 / s
        t = t1 - tau * math.log((big - u0) / (s * tau))
    else:
        t = -tau * math.log(1.0 - u0 / big)
    return t if t < fpar[P_DT] else -1.0


@_jit
def _terms(y, t, va, dva, tk, tc, ts, tx):
    """Sum of the external force terms on the slider, N, and the friction modulation factor."""
    f = 0.0
    mod = 1.0
    x1, v1 = y[X1], y[V1]
    for i in range(tk.shape[0]):
        k = tk[i]
        c = tc[i]
        if k == T_CONST:
            f += c
        elif k == T_X:
            f += c * (x1 - tx[i])
        elif k == T_V:
            f += c * v1
        elif k == T_VABSV:
            f += c * v1 * abs(v1)
        elif k == T_SIGNV:
            if v1 > 0.0:
                f += c
            elif v1 < 0.0:
                f -= c
        elif k == T_SINX:
            f += c * math.sin(TWO_PI * (x1 - tx[i]) / ts[i])
        elif k == T_COSX:
            f += c * math.cos(TWO_PI * (x1 - tx[i]) / ts[i])
        elif k == T_SINT:
            f += c * math.sin(TWO_PI * t * ts[i])
        elif k == T_COST:
            f += c * math.cos(TWO_PI * t * ts[i])
        elif k == T_DRIVE:
            f += c * va
        elif k == T_DRIVE_RATE:
            f += c * dva
        elif k == T_T:
            f += c * t
        elif k == T_TANHX:
            f += c * math.tanh((x1 - tx[i]) / ts[i])
        elif k == T_MUSINX:
            mod += c * math.sin(TWO_PI * (x1 - tx[i]) / ts[i])
        elif k == T_MUCOSX:
            mod += c * math.cos(TWO_PI * (x1 - tx[i]) / ts[i])
        elif k == T_DAHL:
            f -= y[FH]
    return f, max(mod, 0.0)


@_jit
def _decay(v, fpar):
    """Stribeck decay of (mu_s - mu_k) with slip speed: 0 (Coulomb), exp(-|v|/vs), exp(-(v/vs)^2)."""
    dl = fpar[P_DELTA]
    if dl == 0.0:
        return 0.0
    q = abs(v) / fpar[P_VS]
    if dl == 1.0:
        return math.exp(-q)
    if dl == 2.0:
        return math.exp(-q * q)
    return math.exp(-q ** dl)


@_jit
def _bouc_wen(va, dva, amp, fpar):
    """Bouc-Wen hysteretic voltage h driven by the amplifier output, and its rate, V and V/s:
    dh/dt = alpha Va' - beta |Va'| h - gamma Va' |h| from h = amp[2] at the tick start (Va = amp[0])."""
    a, b, g = fpar[P_BWA], fpar[P_BWB], fpar[P_BWG]
    if a == 0.0 and b == 0.0 and g == 0.0:
        return 0.0, 0.0
    du = va - amp[0]
    h = bw_segment(amp[2], abs(du), 1.0 if du > 0.0 else -1.0, a, b, g) if du != 0.0 else amp[2]
    return h, a * dva - b * abs(dva) * h - g * dva * abs(h)


@_jit
def _piezo(va, dva, fpar):
    """Free extension of the piezo over d, and its rate, V and V/s: the amplifier output Va
    bent by the single-valued nonlinearity 4 s (1 - s) (bow + skew (2 s - 1)) Vref, s = Va / Vref
    (zero at 0 V and Vref: d stays the chord's slope), plus the smooth drive part (creep)."""
    bow, skew = fpar[P_BOW], fpar[P_SKEW]
    if bow == 0.0 and skew == 0.0:
        return va, dva
    vref = fpar[P_VREF]
    s = va / vref
    g = bow + skew * (2.0 * s - 1.0)
    dev = 4.0 * s * (1.0 - s) * g
    slope = 4.0 * ((1.0 - 2.0 * s) * g + 2.0 * skew * s * (1.0 - s))
    return va + vref * dev, dva * (1.0 + slope)


@_jit
def _extension(va, dva, amp, fpar):
    """Free extension of the piezo over d (V) and its rate: the nonlinearity of Va less its
    hysteresis h, plus the smooth drive part (creep) at the tick start (its rate added by the caller)."""
    lv, dlv = _piezo(va, dva, fpar)
    h, dh = _bouc_wen(va, dva, amp, fpar)
    return lv - h + fpar[P_E0], dlv - dh


@_jit
def _rhs(y, mode, t_abs, t_loc, vc, amp, fpar, tk, tc, ts, tx, ab, dy):
    _amp(amp, vc, t_loc, fpar, ab)
    va, dva = ab[0], ab[1]
    d = fpar[P_D]
    v1, r, v2 = y[V1], y[R], y[V2]
    # extension l = d (g(Va) - h + e), g the piezo's nonlinearity, h its hysteresis, e the smooth
    # drive part (creep) interpolated over the tick
    lv, dlv = _extension(va, dva, amp, fpar)
    le = lv + fpar[P_ES] * t_loc
    fp = fpar[P_K] * (r - d * le) + fpar[P_C] * (v2 - v1 - d * (dlv + fpar[P_ES]))
    dy[R] = v2 - v1
    dy[V2] = -fp / fpar[P_MC]
    if mode == STUCK:
        dy[X1] = 0.0
        dy[V1] = 0.0
        dy[Z] = 0.0
        dy[FH] = 0.0
        return
    fa, mod = _terms(y, t_abs, va, dva, tk, tc, ts, tx)
    if mode == FREE:
        if v1 >= 0.0:
            fk, fs = fpar[P_FK_POS], fpar[P_FS_POS]
        else:
            fk, fs = fpar[P_FK_NEG], fpar[P_FS_NEG]
        g = mod * (fk + (fs - fk) * _decay(v1, fpar))
        s0 = fpar[P_SIG0]
        nd = fpar[P_NDAHL]
        if nd == 1.0:
            zd = v1 - s0 * abs(v1) * y[Z] / max(g, 1e-12)
        else:  # Dahl's exponent: z' = v |1 - sigma0 z sgn(v) / g|^n sgn(1 - sigma0 z sgn(v) / g)
            sg = 1.0 if v1 > 0.0 else (-1.0 if v1 < 0.0 else 0.0)
            r = 1.0 - s0 * y[Z] * sg / max(g, 1e-12)
            zd = v1 * abs(r) ** nd * (1.0 if r >= 0.0 else -1.0)
        ff = s0 * y[Z] + fpar[P_SIG1] * zd + fpar[P_SIG2] * v1
        dy[Z] = zd
    else:
        if mode > 0:
            fk, fs = fpar[P_FK_POS], fpar[P_FS_POS]
        else:
            fk, fs = fpar[P_FK_NEG], fpar[P_FS_NEG]
        ff = mode * mod * (fk + (fs - fk) * _decay(v1, fpar)) + fpar[P_SIG2] * v1
        dy[Z] = 0.0
    dy[X1] = v1
    dy[V1] = (fp + fa - ff) / fpar[P_M]
    dy[FH] = 0.0
    for i in range(tk.shape[0]):
        if tk[i] == T_DAHL:  # dFh/dt = k v (1 - Fh / F_max sgn v); coef F_max (N), scale k (N/m)
            sg = 1.0 if v1 > 0.0 else (-1.0 if v1 < 0.0 else 0.0)
            dy[FH] = ts[i] * v1 * (1.0 - y[FH] / tc[i] * sg)


@_jit
def _rk4(y, mode, t_abs, t_loc, h, vc, amp, fpar, tk, tc, ts, tx, w, out):
    k1, k2, k3, k4, yt, ab = w[0], w[1], w[2], w[3], w[4], w[5]
    _rhs(y, mode, t_abs, t_loc, vc, amp, fpar, tk, tc, ts, tx, ab, k1)
    for i in range(NY):
        yt[i] = y[i] + 0.5 * h * k1[i]
    _rhs(yt, mode, t_abs + 0.5 * h, t_loc + 0.5 * h, vc, amp, fpar, tk, tc, ts, tx, ab, k2)
    for i in range(NY):
        yt[i] = y[i] + 0.5 * h * k2[i]
    _rhs(yt, mode, t_abs + 0.5 * h, t_loc + 0.5 * h, vc, amp, fpar, tk, tc, ts, tx, ab, k3)
    for i in range(NY):
        yt[i] = y[i] + h * k3[i]
    _rhs(yt, mode, t_abs + h, t_loc + h, vc, amp, fpar, tk, tc, ts, tx, ab, k4)
    for i in range(NY):
        out[i] = y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@_jit
def _fnet(y, t_abs, t_loc, vc, amp, fpar, tk, tc, ts, tx, ab):
    """Force the friction must cancel on the slider at rest (v1 = 0 in y), N; and the mu factor."""
    _amp(amp, vc, t_loc, fpar, ab)
    va, dva = ab[0], ab[1]
    d = fpar[P_D]
    lv, dlv = _extension(va, dva, amp, fpar)
    le = lv + fpar[P_ES] * t_loc
    fp = fpar[P_K] * (y[R] - d * le) + fpar[P_C] * (y[V2] - d * (dlv + fpar[P_ES]))
    fa, mod = _terms(y, t_abs, va, dva, tk, tc, ts, tx)
    return fp + fa, mod


@_jit
def _excess(y, t_abs, t_loc, vc, amp, fpar, tk, tc, ts, tx, ab):
    """How far the applied force exceeds the static band (> 0: breakaway)."""
    f, mod = _fnet(y, t_abs, t_loc, vc, amp, fpar, tk, tc, ts, tx, ab)
    gp = f - mod * fpar[P_FS_POS]
    gm = -f - mod * fpar[P_FS_NEG]
    return gp if gp > gm else gm


@_jit
def _decide(y, t_abs, t_loc, vc, amp, fpar, tk, tc, ts, tx, ab):
    """Mode of a slider at rest: stuck, or sliding in the direction of the applied force."""
    f, mod = _fnet(y, t_abs, t_loc, vc, amp, fpar, tk, tc, ts, tx, ab)
    if f > mod * fpar[P_FS_POS]:
        return SLIDE_POS
    if -f > mod * fpar[P_FS_NEG]:
        return SLIDE_NEG
    return STUCK


@_jit
def _advance(y, istate, t_abs, t_loc, length, vc, amp, fpar, tk, tc, ts, tx, w, ynew, ytry,
             counters, nev):
    """Advance y by `length` in the current mode, switching modes inside the step."""
    rem = length
    tol = fpar[P_TOL]
    ab = w[5]
    while rem > tol:
        mode = istate[0]
        _rk4(y, mode, t_abs, t_loc, rem, vc, amp, fpar, tk, tc, ts, tx, w, ynew)
        if mode == FREE or nev >= MAX_EVENTS_PER_TICK:
            if mode == SLIDE_POS or mode == SLIDE_NEG:
                if mode * ynew[V1] < 0.0:
                    ynew[V1] = 0.0
            for i in range(NY):
                y[i] = ynew[i]
            return nev
        if mode == STUCK:
            g1 = _excess(ynew, t_abs + rem, t_loc + rem, vc, amp, fpar, tk, tc, ts, tx, ab)
            if g1 <= 0.0:
                for i in range(NY):
                    y[i] = ynew[i]
                return nev
            g0 = _excess(y, t_abs, t_loc, vc, amp, fpar, tk, tc, ts, tx, ab)
            if g0 > 0.0:
                th = 0.0  # beyond the band already at the start (rounding at a boundary)
            else:
                lo, glo, hi, ghi = 0.0, g0, 1.0, g1
                side = 0
                for _ in range(60):
                    th = lo - glo * (hi - lo) / (ghi - glo)
                    if not (lo < th < hi):
                        th = 0.5 * (lo + hi)
                    _rk4(y, STUCK, t_abs, t_loc, th * rem, vc, amp, fpar, tk, tc, ts, tx, w, ytry)
                    gt = _excess(ytry, t_abs + th * rem, t_loc + th * rem, vc, amp, fpar, tk, tc,
                                 ts, tx, ab)
                    if gt > 0.0:
                        hi, ghi = th, gt
                        if side == 1:
                            glo *= 0.5
                        side = 1
                    else:
                        lo, glo = th, gt
                        if side == -1:
                            ghi *= 0.5
                        side = -1
                    if (hi - lo) * rem <= tol:
                        break
                th = hi
                _rk4(y, STUCK, t_abs, t_loc, th * rem, vc, amp, fpar, tk, tc, ts, tx, w, ytry)
                for i in range(NY):
                    y[i] = ytry[i]
            s = th * rem
            t_abs += s
            t_loc += s
            rem -= s
            new = _decide(y, t_abs, t_loc, vc, amp, fpar, tk, tc, ts, tx, ab)
            if new == STUCK:  # a rounding disagreement at the band's edge: side of the force
                f, _ = _fnet(y, t_abs, t_loc, vc, amp, fpar, tk, tc, ts, tx, ab)
                new = SLIDE_POS if f > 0.0 else SLIDE_NEG
            istate[0] = new
            y[V1] = 0.0
            counters[C_BREAKAWAY] += 1
            nev += 1
            continue
        # sliding: the event is a sign change of the slider velocity
        f1 = mode * ynew[V1]
        if f1 > 0.0:
            for i in range(NY):
                y[i] = ynew[i]
            return nev
        f0 = mode * y[V1]
        lo, flo = 0.0, f0
        if f0 <= 0.0:
            # the slide starts from rest: find a point inside the step where it is under way
            th = 0.5
            flo = 0.0
            for _ in range(40):
                _rk4(y, mode, t_abs, t_loc, th * rem, vc, amp, fpar, tk, tc, ts, tx, w, ytry)
                if mode * ytry[V1] > 0.0:
                    lo, flo = th, mode * ytry[V1]
                    break
                th *= 0.5
            if flo <= 0.0:
                # no slip longer than ~1e-12 of the step: the slider stays where it is
                istate[0] = STUCK
                y[V1] = 0.0
                counters[C_STICK] += 1
                nev += 1
                continue
        hi, fhi = 1.0, f1
        side = 0
        for _ in range(60):
            th = lo - flo * (hi - lo) / (fhi - flo)
            if not (lo < th < hi):
                th = 0.5 * (lo + hi)
            _rk4(y, mode, t_abs, t_loc, th * rem, vc, amp, fpar, tk, tc, ts, tx, w, ytry)
            ft = mode * ytry[V1]
            if ft > 0.0:
                lo, flo = th, ft
                if side == 1:
                    fhi *= 0.5
                side = 1
            else:
                hi, fhi = th, ft
                if side == -1:
                    flo *= 0.5
                side = -1
            if (hi - lo) * rem <= tol:
                break
        _rk4(y, mode, t_abs, t_loc, hi * rem, vc, amp, fpar, tk, tc, ts, tx, w, ytry)
        for i in range(NY):
            y[i] = ytry[i]
        y[V1] = 0.0
        s = hi * rem
        t_abs += s
        t_loc += s
        rem -= s
        new = _decide(y, t_abs, t_loc, vc, amp, fpar, tk, tc, ts, tx, ab)
        istate[0] = new
        if new == STUCK:
            counters[C_STICK] += 1
        elif new != mode:
            counters[C_REVERSAL] += 1
        nev += 1
    return nev


@_jit
def _segment(y, istate, t0, a, b, vc, amp, fpar, tk, tc, ts, tx, w, ynew, ytry, counters, nev,
             clamped):
    """Tick-local stretch [a, b]: one RK4 step (the piezo rig: x1 held, no events) or _advance."""
    if clamped:
        _rk4(y, STUCK, t0 + a, a, b - a, vc, amp, fpar, tk, tc, ts, tx, w, ynew)
        for q in range(NY):
            y[q] = ynew[q]
        return nev
    return _advance(y, istate, t0 + a, a, b - a, vc, amp, fpar, tk, tc, ts, tx, w, ynew, ytry,
                    counters, nev)


@njit(cache=True, _nrt=False, nogil=True)
def run_ticks(drive, ext, out, y, amp, istate, counters, fpar, tk, tc, ts, tx, substeps, meas_x2,
              clamped, w, ynew, ytry):
    """Advance the general plant by len(drive) ticks in place.

    drive : (n,) commanded piezo voltage per tick (held over the tick), V
    ext   : (n + 1,) smooth part of the drive at the tick instants (creep), V: added to the
            amplifier output, linear over each tick; or (0,) for none
    out   : (n,) measured coordinate at the START of each tick, m (x1, or x2 on the piezo rig)
    y     : (6,) [x1, v1, r = x2 - x1, v2, z, fh]; amp: (3,) [Va, Va', h] at the tick start
    istate: (2,) int64 [mode, tick]; counters: (4,) int64 [stick, breakaway, reversal, capped]
    fpar  : float parameters (slots P_*); tk, tc, ts, tx: force terms (kind, coef, scale, x0)
    substeps: RK4 steps per tick; w: (6, 6) scratch, ynew, ytry: (6,) scratch
    """
    dt = fpar[P_DT]
    h = dt / substeps
    for i in range(drive.shape[0]):
        out[i] = y[X1] + y[R] if meas_x2 else y[X1]
        vc = drive[i]
        if ext.shape[0] > 0:
            fpar[P_E0] = ext[i]
            fpar[P_ES] = (ext[i + 1] - ext[i]) / dt
        t0 = istate[1] * dt
        istate[1] += 1
        nev = 0
        if istate[0] == STUCK and not clamped:
            # the drive (and with it the amplifier rate) jumps at the tick start
            new = _decide(y, t0, 0.0, vc, amp, fpar, tk, tc, ts, tx, w[5])
            if new != STUCK:
                istate[0] = new
                counters[C_BREAKAWAY] += 1
                nev += 1
        # kinks of the drive inside the tick become step boundaries: the slew limit's end, the
        # hysteresis' zero crossing
        t1 = slew_end(amp, vc, fpar)
        t2 = bw_zero_time(amp, vc, fpar) if fpar[P_AMP_ORDER] == 1.0 else -1.0
        if t2 < t1:
            t1, t2 = t2, t1
        for j in range(substeps):
            a, b = j * h, (j + 1) * h
            if a < t1 < b:
                nev = _segment(y, istate, t0, a, t1, vc, amp, fpar, tk, tc, ts, tx, w, ynew, ytry,
                               counters, nev, clamped)
                a = t1
            if a < t2 < b:
                nev = _segment(y, istate, t0, a, t2, vc, amp, fpar, tk, tc, ts, tx, w, ynew, ytry,
                               counters, nev, clamped)
                a = t2
            nev = _segment(y, istate, t0, a, b, vc, amp, fpar, tk, tc, ts, tx, w, ynew, ytry,
                           counters, nev, clamped)
        if not clamped:
            if nev >= MAX_EVENTS_PER_TICK:
                counters[C_CAPPED] += 1
        _amp(amp, vc, dt, fpar, w[5])
        amp[2] = _bouc_wen(w[5][0], w[5][1], amp, fpar)[0]
        amp[0], amp[1] = w[5][0], w[5][1]
