"""Numba tick loop of the stick-slip plant (exact piecewise-LTI propagation with in-tick events).

The augmented state is ``z = [x1, v1, r, v2, Va, Vc, Fc]`` (SI units: m, m/s, m, m/s, V, V, N)
with ``r = x2 - x1``. Keeping the counter-mass relative to the slider makes the arithmetic
exactly translation invariant: the stick/slip decisions never depend on how far the slider has
travelled (with absolute x2 the rounding of x2 - x1 changes each time x1 crosses a power of
two, and the grazing micro-slips of the sawtooth turn that into nm-level changes of the step).
``Vc`` (commanded piezo voltage, zero-order held over a tick) and ``Fc`` (the constant force of
the current mode) have zero derivative, so every mode is homogeneous linear, ``z' = A z``, and
``z(t + s) = expm(A s) z(t)`` exactly. Sliding + and sliding - share one matrix (they differ
only in ``Fc``), so there are two mode classes: 0 = stuck, 1 = sliding.

Event handling is hierarchical: the event function (v1 while sliding, Fnet while stuck) is
checked at the K coarse sub-points of a tick (one dot product each, precomputed rows, computed
side by side with the propagation to the tick's end from one lane table); in a
flagged coarse interval a bisection over M fine points (again one dot product each) finds the
fine cell with the sign change; inside that cell (h/M, ~0.2 us at the defaults) a short Taylor
series of the exact solution gives the event function as a polynomial, whose root is found by
safeguarded Newton. Fine cells are short so the series needs only ~5 terms
(a 1e-12 relative tail). Helpers are inlined into run_ticks: the calls cost more than the
arithmetic of a switch. The piezo rig (no events) runs in a loop of its own with the state in
registers. Every rearrangement keeps each sum's order, so the bits are those of the kernel
before it (tests/test_plant_kernel.py against tests/plant_kernel_reference.py).

Everything here is called from :mod:`idmbench.model.plant`, which builds the matrices; this
module only knows the array layout documented in :func:`run_ticks`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

NZ = 7
IX1, IV1, IR, IV2, IVA, IVC, IFC = 0, 1, 2, 3, 4, 5, 6

# Mode codes kept in istate[0]: the slide direction, 0 when stuck.
STUCK, SLIDE_POS, SLIDE_NEG = 0, 1, -1

# Counter slots.
C_STICK, C_BREAKAWAY, C_REVERSAL, C_CAPPED = 0, 1, 2, 3
N_COUNTERS = 4

# fpar slots (float parameters of the kernel).
P_FS_POS, P_FS_NEG, P_FK_POS, P_FK_NEG, P_F0, P_H, P_TOL, P_G = 0, 1, 2, 3, 4, 5, 6, 7
N_FPAR = 8

MAX_SWITCHES_PER_TICK = 64

# No NRT (numba's reference counting) anywhere in the kernel: the atomic incref/decref of the
# array arguments of every helper call cost more than the arithmetic. Nothing here allocates;
# the caller passes the scratch arrays.
_jit = njit(cache=True, _nrt=False)
_jit_inline = njit(cache=True, _nrt=False, inline="always")

MAX_TERMS = 60

# 1/n table: a division per Taylor term sits on the critical path of every switch.
_INV = np.array([0.0] + [1.0 / n for n in range(1, MAX_TERMS + 1)])


# Helpers index the full precomputed arrays (array, cls, j) rather than taking views.
@_jit_inline
def _dot(rows, cls, q, z):
    s = 0.0
    for k in range(NZ):
        s += rows[cls, q, k] * z[k]
    return s


@_jit_inline
def _propagate(phis, cls, j, z, tmp, r0):
    # Only rows r0..Va evolve in the mode (stuck: r, v2, Va; sliding: x1..Va); the others
    # are constants of the mode and are left untouched, so a held x1 stays bitwise.
    for r in range(r0, IVA + 1):
        s = 0.0
        for k in range(NZ):
            s += phis[cls, j, r, k] * z[k]
        tmp[r] = s
    for r in range(r0, IVA + 1):
        z[r] = tmp[r]


@_jit_inline
def _lanes(mat, cls, j, z, acc, width):
    """acc[l] = sum_k mat[cls, j, k, l] z[k] for l < width: independent dot products in the
    lanes of the last axis, each summed as :func:`_dot` sums (0.0, then k = 0..6 in order: the
    same bits), written so that the compiler's loop vectorizer computes them side by side."""
    m = mat[cls, j]
    z0, z1, z2, z3, z4, z5, z6 = z[0], z[1], z[2], z[3], z[4], z[5], z[6]
    for l in range(width):
        acc[l] = ((((((0.0 + m[0, l] * z0) + m[1, l] * z1) + m[2, l] * z2) + m[3, l] * z3)
                   + m[4, l] * z4) + m[5, l] * z5) + m[6, l] * z6


@_jit_inline
def _taylor(sliding, z, av, bv, g, terms, nterms):
    """terms[n, :5] = n-th Taylor coefficient of (x1, v1, r, v2, Va) about the current point.

    Written out for the known sparsity of the mode matrices: this is the hot part of every
    switch. Vc and Fc are constant, so they only enter the first-order term.
    """
    x1, v1, r, v2, va, vc, fc = z[0], z[1], z[2], z[3], z[4], z[5], z[6]
    terms[0, 0], terms[0, 1], terms[0, 2], terms[0, 3], terms[0, 4] = x1, v1, r, v2, va
    b0, b1, b2, b3, b4 = bv[0], bv[1], bv[2], bv[3], bv[4]
    terms[1, 4] = g * (vc - va)
    if sliding:
        a0, a1, a2, a3, a4 = av[0], av[1], av[2], av[3], av[4]
        terms[1, 0] = v1
        terms[1, 1] = a0 * x1 + a1 * v1 + a2 * r + a3 * v2 + a4 * va + av[5] * vc + av[6] * fc
        terms[1, 2] = v2 - v1
        terms[1, 3] = b0 * x1 + b1 * v1 + b2 * r + b3 * v2 + b4 * va + bv[5] * vc
        for n in range(2, nterms + 1):
            inv = _INV[n]
            p0, p1, p2, p3, p4 = (terms[n - 1, 0], terms[n - 1, 1], terms[n - 1, 2],
                                  terms[n - 1, 3], terms[n - 1, 4])
            terms[n, 0] = p1 * inv
            terms[n, 1] = (a0 * p0 + a1 * p1 + a2 * p2 + a3 * p3 + a4 * p4) * inv
            terms[n, 2] = (p3 - p1) * inv
            terms[n, 3] = (b0 * p0 + b1 * p1 + b2 * p2 + b3 * p3 + b4 * p4) * inv
            terms[n, 4] = -g * p4 * inv
    else:
        # Stuck: x1 held, v1 = 0 exactly.
        terms[1, 0] = 0.0
        terms[1, 1] = 0.0
        terms[1, 2] = v2
        terms[1, 3] = b0 * x1 + b2 * r + b3 * v2 + b4 * va + bv[5] * vc
        for n in range(2, nterms + 1):
            inv = _INV[n]
            p2, p3, p4 = terms[n - 1, 2], terms[n - 1, 3], terms[n - 1, 4]
            terms[n, 0] = 0.0
            terms[n, 1] = 0.0
            terms[n, 2] = p3 * inv
            terms[n, 3] = (b2 * p2 + b3 * p3 + b4 * p4) * inv
            terms[n, 4] = -g * p4 * inv


@_jit_inline
def _poly_eval(coef, nterms, s):
    p = coef[nterms]
    dp = 0.0
    for n in range(nterms - 1, -1, -1):
        dp = dp * s + p
        p = p * s + coef[n]
    return p, dp


@_jit_inline
def _state_at(terms, nterms, s, z, r0):
    # Horner on the evolving components r0..4 (x1, v1 are constants while stuck).
    for k in range(r0, 5):
        acc = terms[nterms, k]
        for n in range(nterms - 1, -1, -1):
            acc = acc * s + terms[n, k]
        z[k] = acc


@_jit_inline
def _fnet(fr, z, f0):
    """Force the friction must cancel: Fp + F_ext - k_cable (x1 - x0), N."""
    return (fr[0] * z[0] + fr[1] * z[1] + fr[2] * z[2] + fr[3] * z[3] + fr[4] * z[4]
            + fr[5] * z[5] + f0)


@_jit_inline
def _find_root(coef, nterms, length, p_end, tol):
    """s in (0, length] where phi(s) (polynomial coef) becomes > 0, on the event side.

    phi(0) <= 0 (no event at the start) and p_end = phi(length) > 0 are given. Safeguarded
    Newton from the secant point; the result is within tol of the root, on its event side.
    """
    lo, hi = 0.0, length
    plo, phi_ = coef[0], p_end
    # Start from the root of the quadratic part (the cell is so short that the cubic term
    # moves it by ~(rho h)^3 relative): Newton then needs about one step, where the secant
    # start needed three or four.
    c1, c2 = coef[1], coef[2]
    disc = c1 * c1 - 4.0 * c2 * plo
    x = -1.0
    if c1 > 0.0 and disc >= 0.0:
        x = -2.0 * plo / (c1 + np.sqrt(disc))
    if not (lo < x < hi):
        x = lo - plo * (hi - lo) / (phi_ - plo)
        if not (lo < x < hi):
            x = 0.5 * (lo + hi)
    for _ in range(100):
        p, dp = _poly_eval(coef, nterms, x)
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
            # Newton has converged on one side; step across to close the bracket.
            xn = x - 0.5 * tol if x == hi else x + 0.5 * tol
            if not (lo < xn < hi):
                xn = 0.5 * (lo + hi)
        x = xn
    return hi


@_jit_inline
def _set_mode(z, istate, new_mode, fpar):
    # The switch instant: v1 is exactly 0 and Fc takes the new mode's constant force.
    z[IV1] = 0.0
    istate[0] = new_mode
    if new_mode == SLIDE_POS:
        z[IFC] = fpar[P_F0] - fpar[P_FK_POS]
    elif new_mode == SLIDE_NEG:
        z[IFC] = fpar[P_F0] + fpar[P_FK_NEG]
    else:
        z[IFC] = fpar[P_F0]


@_jit_inline
def _after_stop(z, istate, frow, fpar, counters):
    # A sliding slider reached v1 = 0: stick if the static band holds Fnet, otherwise go
    # straight on in the direction of Fnet (direct reversal) without any stuck interval.
    old = istate[0]
    f = _fnet(frow, z, fpar[P_F0])
    if f > fpar[P_FS_POS]:
        new = SLIDE_POS
    elif f < -fpar[P_FS_NEG]:
        new = SLIDE_NEG
    else:
        new = STUCK
    _set_mode(z, istate, new, fpar)
    if new == STUCK:
        counters[C_STICK] += 1
        return 1
    if new != old:
        counters[C_REVERSAL] += 1
        return 1
    return 0  # grazing stop that continues the same way: not a switch


@_jit_inline
def _event_fn(mode, g, fpar):
    # Strict tests on purpose: a slide that starts at v1 = 0 must not trigger at once.
    if mode == STUCK:
        return g > fpar[P_FS_POS] or g < -fpar[P_FS_NEG]
    return mode * g < 0.0


@_jit_inline
def _resolve_cell(z, istate, length, av, bv, frow, fpar, nterms, terms, coef, counters, nsw):
    """Advance z by `length` (one fine cell or what is left of it) handling every switch in it.

    The root of the event function is located on the Taylor series of the exact solution,
    the mode switched there, and the remainder of the cell is done in the new mode (which may
    switch again). Returns the updated switch count of the tick.
    """
    tol = fpar[P_TOL]
    g = fpar[P_G]
    rem = length
    while True:
        mode = istate[0]
        sliding = mode != STUCK
        r0 = IX1 if sliding else IR
        _taylor(sliding, z, av, bv, g, terms, nterms)
        if rem <= tol or nsw >= MAX_SWITCHES_PER_TICK:
            # Leftover too short to matter, or chattering: finish without further switches.
            _state_at(terms, nterms, rem, z, r0)
            return nsw
        if sliding:
            # Event side is s*v1 < 0: phi = -s*v1 with the strict test phi > 0.
            for n in range(nterms + 1):
                coef[n] = -mode * terms[n, IV1]
        else:
            # phi = Fnet - Fs_pos (breakaway +) or -Fnet - Fs_neg (breakaway -), whichever is
            # beyond the band at the end of the stretch.
            f2, f3, f4 = frow[IR], frow[IV2], frow[IVA]
            for n in range(nterms + 1):
                coef[n] = f2 * terms[n, IR] + f3 * terms[n, IV2] + f4 * terms[n, IVA]
            coef[0] += frow[IX1] * z[IX1] + frow[IVC] * z[IVC] + fpar[P_F0]
        p_end, _ = _poly_eval(coef, nterms, rem)
        up = True  # breakaway direction, stuck mode only
        if not sliding:
            if p_end > fpar[P_FS_POS]:
                coef[0] -= fpar[P_FS_POS]
                p_end -= fpar[P_FS_POS]
            elif p_end < -fpar[P_FS_NEG]:
                up = False
                for n in range(nterms + 1):
                    coef[n] = -coef[n]
                coef[0] -= fpar[P_FS_NEG]
                p_end = -p_end - fpar[P_FS_NEG]
            else:
                p_end = 0.0
        if not (p_end > 0.0):
            # No event on this stretch (or only a rounding disagreement with the detector).
            _state_at(terms, nterms, rem, z, r0)
            return nsw
        if coef[0] > 0.0:
            s = 0.0  # already beyond at the start (rounding at a grid point): switch now
        else:
            s = _find_root(coef, nterms, rem, p_end, tol)
            _state_at(terms, nterms, s, z, r0)
        rem -= s
        if sliding:
            nsw += _after_stop(z, istate, frow, fpar, counters)
            if istate[0] == mode:
                # Grazing: the same slide goes on; count it so a pathological loop is bounded.
                nsw += 1
        else:
            _set_mode(z, istate, SLIDE_POS if up else SLIDE_NEG, fpar)
            counters[C_BREAKAWAY] += 1
            nsw += 1


@_jit_inline
def _resolve_coarse(z, istate, fphis, frows, av, bv, frow, fpar, nterms, terms, coef, tmp,
                    counters, nsw):
    """Advance z over one coarse interval whose end the coarse detector flagged.

    Bisection over the fine points finds the fine cell holding the sign change; it is resolved
    by :func:`_resolve_cell`; then the rest of the coarse interval is checked again in the
    (possibly new) mode. Returns the updated switch count of the tick.
    """
    n_fine = fphis.shape[1] - 1
    hf = fpar[P_H] / n_fine
    m = 0  # current fine point
    while m < n_fine:
        mode = istate[0]
        cls = 0 if mode == STUCK else 1
        r0 = IR if mode == STUCK else IX1
        left = n_fine - m
        if nsw >= MAX_SWITCHES_PER_TICK or not _event_fn(mode, _dot(frows, cls, left, z), fpar):
            _propagate(fphis, cls, left, z, tmp, r0)
            return nsw
        lo, hi = 0, left
        while hi - lo > 1:
            mid = (lo + hi) >> 1
            if _event_fn(mode, _dot(frows, cls, mid, z), fpar):
                hi = mid
            else:
                lo = mid
        if lo > 0:
            _propagate(fphis, cls, lo, z, tmp, r0)
            m += lo
        nsw = _resolve_cell(z, istate, hf, av, bv, frow, fpar, nterms, terms, coef, counters,
                            nsw)
        m += 1
    return nsw


@_jit
def powers(e, out):
    """out[j] = out[j - 1] @ e for j = 1..len(out) - 1 (out[0] given), each element summed in
    the order of its inner index from 0.0, as ``np.einsum("ij,jk->ik", ...)`` sums it (the same
    bits, tests/test_plant_kernel.py; the transition tables' powers, without a Python call each)."""
    n = e.shape[0]
    for j in range(1, out.shape[0]):
        for i in range(n):
            for k in range(n):
                s = 0.0
                for m in range(n):
                    s += out[j - 1, i, m] * e[m, k]
                out[j, i, k] = s


@_jit_inline
def _run_clamped(drive, out, z, istate, p):
    """The piezo rig's ticks (x1 held, stuck for ever, no events): z <- p z on the evolving rows
    r, v2, Va, with the state in registers. Each row is summed as :func:`_propagate` sums it
    (from 0.0, k = 0..6 in order), so the bits are those of a _propagate per tick."""
    x1, v1, r, v2, va, vc, fc = z[0], z[1], z[2], z[3], z[4], z[5], z[6]
    for i in range(drive.shape[0]):
        out[i] = x1 + r  # x2 = x1 + r; x1 is exactly 0 on the rig
        vc = drive[i]
        nr = ((((((0.0 + p[IR, 0] * x1) + p[IR, 1] * v1) + p[IR, 2] * r) + p[IR, 3] * v2) + p[IR, 4] * va)
              + p[IR, 5] * vc) + p[IR, 6] * fc
        nv2 = ((((((0.0 + p[IV2, 0] * x1) + p[IV2, 1] * v1) + p[IV2, 2] * r) + p[IV2, 3] * v2)
                + p[IV2, 4] * va) + p[IV2, 5] * vc) + p[IV2, 6] * fc
        nva = ((((((0.0 + p[IVA, 0] * x1) + p[IVA, 1] * v1) + p[IVA, 2] * r) + p[IVA, 3] * v2)
                + p[IVA, 4] * va) + p[IVA, 5] * vc) + p[IVA, 6] * fc
        r, v2, va = nr, nv2, nva
    z[IR], z[IV2], z[IVA], z[IVC] = r, v2, va, vc
    istate[1] += drive.shape[0]


@njit(cache=True, _nrt=False, nogil=True)  # nogil: a writer thread can format meanwhile
def run_ticks(drive, out, z, istate, counters, phis, cmat, fphis, frows, av, bv, frow, fpar,
              nterms, meas, clamped, tmp, acc, terms, coef):
    """Advance the plant by len(drive) ticks in place.

    drive   : (n,) commanded piezo voltage per tick, V
    out     : (n,) measured coordinate at the start of each tick, m (written)
    z       : (7,) augmented state [x1, v1, r = x2 - x1, v2, Va, Vc, Fc], updated in place
    istate  : (2,) int64: [mode, tick]
    counters: (4,) int64: [stick, breakaway, reversal, capped ticks]
    phis    : (2, K+1, 7, 7) expm(A_cls j h), j = 0..K, h = tick / K; cls 0 stuck, 1 sliding
    cmat    : (2, K, 7, W) for a state at sub-point j = 0..K-1 of a tick, one dot product a
              lane (last axis): lanes 0..4 rows x1..Va of expm(A_cls (K - j) h), lanes
              5..4+K-j the event rows of the sub-points j+1..K (cls 0: frow @ phi, Fnet;
              cls 1: row v1 of phi), the rest 0
    fphis   : (2, M+1, 7, 7) expm(A_cls m h / M), m = 0..M (fine points of a coarse interval)
    frows   : (2, M+1, 7) event rows of fphis
    av, bv  : (7,) rows v1' and v2' of the sliding matrix (stuck: v1' = 0, v1 = 0)
    frow    : (7,) Fnet = frow . z in the stuck mode (frow[6] = 1 multiplies Fc = F0)
    fpar    : Fs_pos, Fs_neg, Fk_pos, Fk_neg, F0 (N), h (s), tol (s), 1/tau (1/s)
    nterms  : Taylor order used inside a fine cell
    meas    : IX1 -> output x1, IR -> output x2 = x1 + r
    clamped : piezo rig, x1 held forever (stuck, no events; measures x2 whatever meas)
    tmp, acc, terms, coef : scratch, shapes (7,), (W,), (nterms + 1, 5), (nterms + 1,)
    """
    k_sub = phis.shape[1] - 1
    width = cmat.shape[3]
    if clamped:
        _run_clamped(drive, out, z, istate, phis[0, k_sub])
        return
    for i in range(drive.shape[0]):
        # meas: 0 -> x1; 2 -> x2 = x1 + r (the piezo rig, where x1 is exactly 0)
        out[i] = z[IX1] + z[IR] if meas == IR else z[IX1]
        z[IVC] = drive[i]
        istate[1] += 1
        nsw = 0
        if istate[0] == STUCK:
            # Vc jumps at the tick start and with it ldot, so Fnet can leave the band at s = 0.
            f = _fnet(frow, z, fpar[P_F0])
            if f > fpar[P_FS_POS]:
                _set_mode(z, istate, SLIDE_POS, fpar)
                counters[C_BREAKAWAY] += 1
                nsw += 1
            elif f < -fpar[P_FS_NEG]:
                _set_mode(z, istate, SLIDE_NEG, fpar)
                counters[C_BREAKAWAY] += 1
                nsw += 1
        j = 0  # current coarse sub-point of the tick
        while j < k_sub:
            mode = istate[0]
            cls = 0 if mode == STUCK else 1
            r0 = IR if mode == STUCK else IX1
            # the state at the tick's end and the event function at every sub-point ahead, at
            # once (the same dot products as one _dot per sub-point and a _propagate)
            _lanes(cmat, cls, j, z, acc, width)
            found = 0
            if nsw < MAX_SWITCHES_PER_TICK:
                for q in range(1, k_sub - j + 1):
                    if _event_fn(mode, acc[4 + q], fpar):
                        found = q
                        break
            if found == 0:
                for r in range(r0, IVA + 1):
                    z[r] = acc[r]
                break
            if found > 1:
                _propagate(phis, cls, found - 1, z, tmp, r0)
            j += found
            nsw = _resolve_coarse(z, istate, fphis, frows, av, bv, frow, fpar, nterms, terms,
                                  coef, tmp, counters, nsw)
        if nsw >= MAX_SWITCHES_PER_TICK:
            counters[C_CAPPED] += 1
