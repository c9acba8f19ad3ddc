"""Stick-slip plant (idmbench.model.plant): physics, numerics, API.

Per-cycle step, as used throughout: the slider position at the start of the first tick of each
fast edge of the sawtooth (the falling edge for duty 0.95, the rising edge for duty 0.05),
i.e. after the whole slow ramp, when the slider is back at (near) rest. The step of cycle n is
the difference between two such consecutive positions. Position samples taken at the cycle
start instead fall in the ringing after the edge and mix the cycles' motion.

The independent reference below is a plain fixed-step RK4 on the original coordinates with
bisection event location; it shares no code with the plant.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from idmbench.model.params import PlantParams
from idmbench.model.plant import Plant, SliderForces, simulate

FS = 20_000
P0 = PlantParams()
N_FORCE = P0.normal_force_n  # (M + m) g
TICKS_PER_3_CYCLES = 200  # 300 Hz at 20 kHz: 66.67 ticks per period, exactly periodic every 3


# --------------------------------------------------------------------------------------
# drive and measurement helpers (local on purpose: the project's waveform module is separate)
# --------------------------------------------------------------------------------------
def sawtooth(n: int, f_hz: int = 300, amp_v: float = 100.0, duty: float = 0.95,
             fs: int = FS) -> tuple[np.ndarray, np.ndarray]:
    """8-bit DA sawtooth: (drive V, phase). phase_i = frac(i f / fs), computed exactly.

    Exact integer phase on purpose: with floating-point i*f/fs the phase error grows with i
    and flips a DA code now and then (at powers of two of i*f/fs), so the drive would not be
    exactly 3-periodic and neither would the steps.
    """
    phase = (np.arange(n, dtype=np.int64) * f_hz % fs) / fs
    v = np.where(phase < duty, amp_v * phase / duty, amp_v * (1.0 - phase) / (1.0 - duty))
    code = np.clip(np.round(v / 100.0 * 255.0), 0, 255)
    return code * 100.0 / 255.0, phase


def edge_ticks(phase: np.ndarray, duty: float) -> np.ndarray:
    """First tick of each fast edge."""
    fast = phase >= duty if duty > 0.5 else phase < duty
    starts = np.flatnonzero(fast[1:] & ~fast[:-1]) + 1
    if not (duty > 0.5) and fast[0]:
        starts = np.concatenate([[0], starts])
    return starts


def cycle_steps(x: np.ndarray, phase: np.ndarray, duty: float) -> np.ndarray:
    e = edge_ticks(phase, duty)
    e = e[e < len(x)]
    return np.diff(x[e])


def run_steps(n_cycles: int, duty: float = 0.95, amp_v: float = 100.0, *, params=P0,
              forces=None, substeps: int = 8) -> np.ndarray:
    n = math.ceil(n_cycles * TICKS_PER_3_CYCLES / 3) + 2
    drive, phase = sawtooth(n, amp_v=amp_v, duty=duty)
    x = simulate(params, drive, forces=forces, substeps=substeps)
    return cycle_steps(x, phase, duty)


# --------------------------------------------------------------------------------------
# independent reference: fixed-step RK4 + bisection on the step length at every switch
# --------------------------------------------------------------------------------------
def reference_rk4(params: PlantParams, drive: np.ndarray, forces: SliderForces | None = None,
                  fs: float = FS, nsub: int = 250) -> tuple[np.ndarray, list[int]]:
    """x1 at the start of each tick, and the list of modes entered (0 stuck, +-1 sliding)."""
    fo = forces or SliderForces()
    big_m, m, k, c, d = params.M, params.m, params.k, params.c, params.d
    tau = 1.0 / (2.0 * math.pi * params.amp_cutoff_hz)
    n_f = (big_m + m) * params.g
    mkp = params.mu if fo.mu_k_pos is None else fo.mu_k_pos
    mkn = params.mu if fo.mu_k_neg is None else fo.mu_k_neg
    fk = {1: mkp * n_f, -1: mkn * n_f}
    fs_pos = (mkp if fo.mu_s_pos is None else fo.mu_s_pos) * n_f
    fs_neg = (mkn if fo.mu_s_neg is None else fo.mu_s_neg) * n_f
    b, kc, x0, fext = fo.viscous_n_s_per_m, fo.cable_n_per_m, fo.cable_x0_m, fo.f_ext_n
    dt = 1.0 / fs
    h = dt / nsub

    def fnet(y, vc):
        x1, v1, x2, v2, va = y
        ldot = d * (vc - va) / tau
        return k * (x2 - x1 - d * va) + c * (v2 - v1 - ldot) + fext - kc * (x1 - x0)

    def deriv(y, vc, mode):
        x1, v1, x2, v2, va = y
        ldot = d * (vc - va) / tau
        fp = k * (x2 - x1 - d * va) + c * (v2 - v1 - ldot)
        if mode == 0:
            dx1 = a1 = 0.0
        else:
            dx1 = v1
            a1 = (fp + fext - kc * (x1 - x0) - b * v1 - mode * fk[mode]) / big_m
        return (dx1, a1, v2, -fp / m, (vc - va) / tau)

    def rk4(y, vc, mode, s):
        k1 = deriv(y, vc, mode)
        k2 = deriv(tuple(a + 0.5 * s * q for a, q in zip(y, k1)), vc, mode)
        k3 = deriv(tuple(a + 0.5 * s * q for a, q in zip(y, k2)), vc, mode)
        k4 = deriv(tuple(a + s * q for a, q in zip(y, k3)), vc, mode)
        return tuple(a + s / 6.0 * (p + 2 * q + 2 * r + w)
                     for a, p, q, r, w in zip(y, k1, k2, k3, k4))

    def event(y, vc, mode):
        if mode == 0:
            f = fnet(y, vc)
            return f > fs_pos or f < -fs_neg
        return mode * y[1] < 0.0

    def mode_at_rest(y, vc):
        f = fnet(y, vc)
        return 1 if f > fs_pos else (-1 if f < -fs_neg else 0)

    y = (0.0, 0.0, 0.0, 0.0, 0.0)
    mode = mode_at_rest(y, 0.0)
    modes: list[int] = []
    out = np.empty(len(drive))
    for i, vc in enumerate(map(float, drive)):
        out[i] = y[0]
        if mode == 0:
            mode = mode_at_rest(y, vc)
            if mode:
                modes.append(mode)
        left = dt
        while left > 1e-3 * h:
            s = min(h, left)
            yn = rk4(y, vc, mode, s)
            if not event(yn, vc, mode):
                y, left = yn, left - s
                continue
            lo, hi = 0.0, s
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if event(rk4(y, vc, mode, mid), vc, mode):
                    hi = mid
                else:
                    lo = mid
            y, left = rk4(y, vc, mode, hi), left - hi
            y = (y[0], 0.0, y[2], y[3], y[4])
            if mode == 0:
                mode = 1 if fnet(y, vc) > 0 else -1
            else:
                mode = mode_at_rest(y, vc)
            modes.append(mode)
    return out, modes


# --------------------------------------------------------------------------------------
# 1. sticking
# --------------------------------------------------------------------------------------
def test_sticks_below_breakaway():
    # One DA code (0.39 V) every 20 ticks up to 100 V: each code step makes a transient force
    # on the slider well below mu N (smooth-ramp inertial force is ~0), so it never moves.
    drive = np.repeat(np.arange(256) * 100.0 / 255.0, 20)
    plant = Plant(P0)
    x = plant.run(np.concatenate([drive, np.full(2000, 100.0)]))
    assert np.all(x == 0.0) and not np.any(np.signbit(x))
    st = plant.state
    assert st["x1_m"] == 0.0 and st["v1_m_s"] == 0.0 and st["mode"] == "stuck"
    assert plant.switch_count == 0
    assert st["x2_m"] == pytest.approx(P0.d * 100.0, rel=1e-9)  # counter-mass followed l


def test_fast_ramp_does_slip():
    # Contrast: 8 codes per tick gives code steps whose transient exceeds mu N.
    drive = np.repeat(np.arange(0, 256, 8) * 100.0 / 255.0, 1)
    plant = Plant(P0)
    plant.run(drive)
    assert plant.switch_count > 0 and plant.state["x1_m"] < 0.0


# --------------------------------------------------------------------------------------
# 2-4. default bench, 100 V 300 Hz sawtooth
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fwd_steps() -> np.ndarray:
    return run_steps(60, duty=0.95)


@pytest.fixture(scope="module")
def bwd_steps() -> np.ndarray:
    return run_steps(60, duty=0.05)


def test_momentum_bound(fwd_steps, bwd_steps):
    bound = P0.m / (P0.M + P0.m) * P0.d * 100.0  # 1.667 um
    assert np.max(np.abs(fwd_steps)) <= bound
    assert np.max(np.abs(bwd_steps)) <= bound
    assert np.max(np.abs(fwd_steps)) > 0.6 * bound  # and not trivially far from it


def test_forward_step_and_three_cycle_pattern(fwd_steps):
    st = fwd_steps[6:]
    assert np.all(st > 0)
    assert st.mean() == pytest.approx(1.09e-6, rel=0.03)  # design notes: about 1.1 um
    # Exactly 3-periodic once the start-up transient is gone (the drive repeats every 200
    # ticks and the plant is translation invariant): n and n+3 agree far below 1 nm.
    assert np.max(np.abs(st[3:] - st[:-3])) < 1e-12
    pattern = st[:3]
    # The pattern is real: the three steps differ by far more than any numerical error.
    assert np.ptp(pattern) > 100e-9
    adjacent = np.abs(np.diff(np.concatenate([pattern, pattern[:1]])))
    assert np.sum(adjacent > 100e-9) >= 2
    # Regression pin of this model's pattern (phase-aligned so the largest step is 2nd).
    # The design notes quote about 1.11 / 1.32 / 0.84 um: same 3-cycle sum (3.27 um), but a
    # different split, see the report; the spec'd physics gives 1.060 / 1.176 / 1.034 um.
    rolled = np.roll(pattern, 1 - int(np.argmax(pattern)))
    np.testing.assert_allclose(rolled, [1.0605e-6, 1.1759e-6, 1.0336e-6], atol=2e-9)


def test_backward_moves_negative(bwd_steps):
    st = bwd_steps[6:]
    assert np.all(st < 0)
    assert st.mean() == pytest.approx(-1.09e-6, rel=0.03)
    assert np.max(np.abs(st[3:] - st[:-3])) < 1e-12


# --------------------------------------------------------------------------------------
# 5. convergence and independent reference
# --------------------------------------------------------------------------------------
def test_substep_convergence():
    steps = {k: run_steps(40, substeps=k) for k in (8, 16, 32)}
    assert np.max(np.abs(steps[8] - steps[16])) < 0.5e-9
    assert np.max(np.abs(steps[16] - steps[32])) < 0.5e-9
    assert abs(steps[8].mean() - steps[32].mean()) < 0.05e-9


@pytest.mark.parametrize("duty", [0.95, 0.05])
def test_matches_independent_reference(duty):
    n = 6 * TICKS_PER_3_CYCLES // 3 + 2  # 6 cycles
    drive, phase = sawtooth(n, duty=duty)
    x = simulate(P0, drive)
    x_ref, _ = reference_rk4(P0, drive)
    st, st_ref = cycle_steps(x, phase, duty), cycle_steps(x_ref, phase, duty)
    np.testing.assert_allclose(st, st_ref, rtol=1e-3)  # the brief's 0.1 %
    assert np.max(np.abs(x - x_ref)) < 1e-12  # measured: ~2e-15 m at the default 8 substeps


def test_forces_match_independent_reference():
    forces = SliderForces(mu_k_pos=0.25, mu_k_neg=0.33, mu_s_pos=0.3, mu_s_neg=0.4,
                          f_ext_n=0.05, viscous_n_s_per_m=2.0, cable_n_per_m=2000.0,
                          cable_x0_m=0.5e-6)
    drive, _ = sawtooth(4 * TICKS_PER_3_CYCLES // 3 + 2, duty=0.95)
    x = simulate(P0, drive, forces=forces)
    x_ref, _ = reference_rk4(P0, drive, forces=forces)
    assert np.max(np.abs(x_ref)) > 3e-6
    assert np.max(np.abs(x - x_ref)) < 1e-12  # measured: ~1e-15 m


# --------------------------------------------------------------------------------------
# 6. direct reversal
# --------------------------------------------------------------------------------------
def test_direct_reversal_after_fast_edge():
    # A 100 V step in one tick: the slider is thrown backwards (slide -), then the piezo
    # ringing drags it forwards before it can stop: v1 passes through 0 with the spring force
    # far beyond mu N, so it must go straight from slide - to slide + with no stuck interval.
    drive = np.full(60, 100.0)
    plant = Plant(P0)
    direct = 0
    for v in drive:
        before, c0 = plant.state, plant.event_counts
        plant.run(np.array([v]))
        after, c1 = plant.state, plant.event_counts
        if (before["v1_m_s"] < 0 < after["v1_m_s"] or before["v1_m_s"] > 0 > after["v1_m_s"]):
            if c1["stick"] == c0["stick"]:
                assert c1["reversal"] > c0["reversal"]
                direct += 1
    assert direct >= 3
    assert plant.event_counts["reversal"] >= 3 and plant.state["mode"] == "stuck"
    # The whole trajectory, reversals included, agrees with the reference, and so does the
    # sequence of modes (-1 -> +1 directly, then alternating, then stuck).
    x = Plant(P0).run(np.concatenate([drive, [100.0]]))
    x_ref, modes_ref = reference_rk4(P0, np.concatenate([drive, [100.0]]))
    assert np.max(np.abs(x - x_ref)) < 1e-12
    assert modes_ref[:3] == [-1, 1, -1]
    assert sum(1 for a, b in zip(modes_ref, modes_ref[1:]) if a * b == -1) == \
        plant.event_counts["reversal"]
    assert x[-1] < 0 and abs(x[-1]) < P0.m / (P0.M + P0.m) * P0.d * 100.0


def test_sawtooth_switches():
    drive, _ = sawtooth(2 * TICKS_PER_3_CYCLES)
    plant = Plant(P0)
    plant.run(drive)
    ev = plant.event_counts
    assert plant.switch_count == ev["stick"] + ev["breakaway"] + ev["reversal"] > 100
    assert ev["reversal"] > 0 and ev["capped_ticks"] == 0


# --------------------------------------------------------------------------------------
# 7. chunking invariance
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("setup", ["idm", "piezo"])
def test_chunking_is_bitwise_invariant(setup):
    drive, _ = sawtooth(3000)
    whole = Plant(P0, setup)
    x_all = whole.run(drive)
    rng = np.random.default_rng(20240611)
    chunked = Plant(P0, setup)
    parts, i = [], 0
    while i < len(drive):
        n = int(rng.choice([0, 1, 2, 3, 7, 50, 333]))
        parts.append(chunked.run(drive[i:i + n]))
        i += n
    x_chunks = np.concatenate(parts)
    assert x_chunks.tobytes() == x_all.tobytes()
    assert chunked.state == whole.state
    assert chunked.event_counts == whole.event_counts
    # reset goes back to the very same start
    chunked.reset()
    assert chunked.run(drive).tobytes() == x_all.tobytes()


# --------------------------------------------------------------------------------------
# 8. piezo rig
# --------------------------------------------------------------------------------------
def _zero_crossings(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    i = np.flatnonzero(np.signbit(y[1:]) != np.signbit(y[:-1]))
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


def test_piezo_step_response():
    v_step = 60.0
    plant = Plant(P0, "piezo")
    x2 = plant.run(np.full(400, v_step))
    assert plant.state["x1_m"] == 0.0 and plant.state["v1_m_s"] == 0.0
    assert plant.switch_count == 0
    assert x2[-1] == pytest.approx(P0.d * v_step, rel=1e-9)  # settles to d V
    # Ringing frequency from the zero crossings of x2 - d V at the bench rate (20 kHz).
    t = np.arange(len(x2)) / FS
    zc = _zero_crossings(t[:60], x2[:60] - P0.d * v_step)
    f_ring = 1.0 / (2.0 * np.mean(np.diff(zc[1:])))
    assert f_ring == pytest.approx(2.25e3, rel=0.03)  # design notes: about 2.25 kHz

    # Damping ratio and an accurate frequency, sampled at 2 MHz (the plant takes any fs).
    fine = Plant(P0, "piezo", fs_hz=2e6)
    y = fine.run(np.full(8000, v_step)) - P0.d * v_step
    tf = np.arange(len(y)) / 2e6
    zc = _zero_crossings(tf, y)
    f_d = 1.0 / (2.0 * np.mean(np.diff(zc[1:9])))
    peaks = np.array([np.max(np.abs(y[(tf > a) & (tf < b)])) for a, b in zip(zc[1:9], zc[2:10])])
    delta = np.mean(np.log(peaks[:-1] / peaks[1:])) * 2.0  # half periods -> per period
    zeta = delta / math.sqrt(4.0 * math.pi**2 + delta**2)
    zeta_th = P0.c / (2.0 * math.sqrt(P0.k * P0.m))
    f_th = math.sqrt(P0.k / P0.m) * math.sqrt(1.0 - zeta_th**2) / (2.0 * math.pi)
    assert zeta == pytest.approx(0.14, abs=0.01) and zeta == pytest.approx(zeta_th, rel=0.02)
    assert f_d == pytest.approx(f_th, rel=0.003)


def test_piezo_ignores_friction():
    drive, _ = sawtooth(600)
    a = simulate(P0, drive, "piezo")
    b = simulate(P0.with_(mu=0.0), drive, "piezo", forces=SliderForces(f_ext_n=5.0))
    assert a.tobytes() == b.tobytes()


# --------------------------------------------------------------------------------------
# 9. slider forces: sanity directions
# --------------------------------------------------------------------------------------
def _mean_step(forces, duty, n_cycles=30):
    return run_steps(n_cycles, duty=duty, forces=forces)[6:].mean()


def test_asymmetric_friction():
    nom_f, nom_b = _mean_step(None, 0.95), _mean_step(None, 0.05)
    harder_fwd = SliderForces(mu_k_pos=0.4, mu_k_neg=0.2)
    f, b = _mean_step(harder_fwd, 0.95), _mean_step(harder_fwd, 0.05)
    assert 0 < f < nom_f and b < nom_b < 0  # forward shrinks, backward grows
    mirror = SliderForces(mu_k_pos=0.2, mu_k_neg=0.4)
    assert _mean_step(mirror, 0.95) == pytest.approx(-b, rel=0.02)


def test_external_force_shifts_steps():
    push = SliderForces(f_ext_n=0.1)
    nom_f, nom_b = _mean_step(None, 0.95), _mean_step(None, 0.05)
    assert _mean_step(push, 0.95) > nom_f and nom_b < _mean_step(push, 0.05) < 0


def test_cable_spring_makes_step_drift_with_position():
    steps = run_steps(150, forces=SliderForces(cable_n_per_m=3000.0))
    early, late = steps[3:9].mean(), steps[-6:].mean()
    assert 0 < late < 0.6 * early  # pulled back harder as the slider travels
    # relaxed at x0 far ahead: the cable helps at first
    ahead = run_steps(30, forces=SliderForces(cable_n_per_m=3000.0, cable_x0_m=200e-6))
    assert ahead[6:].mean() > _mean_step(None, 0.95)


def test_viscous_friction_reduces_step():
    assert 0 < _mean_step(SliderForces(viscous_n_s_per_m=5.0), 0.95) < _mean_step(None, 0.95)


def test_static_excess_holds_longer():
    # Static 0.6 vs kinetic 0.3: a constant force between the two never starts the slider.
    plant = Plant(P0, forces=SliderForces(mu_s_pos=0.6, mu_s_neg=0.6, f_ext_n=0.45 * N_FORCE))
    assert np.all(plant.run(np.zeros(200)) == 0.0) and plant.switch_count == 0
    plant = Plant(P0, forces=SliderForces(f_ext_n=0.45 * N_FORCE))
    x = plant.run(np.zeros(200))
    assert plant.state["mode"] == "slide+" and np.all(np.diff(x[1:]) > 0)


# --------------------------------------------------------------------------------------
# API and validation
# --------------------------------------------------------------------------------------
def test_simulate_equals_fresh_plant_and_state_keys():
    drive, _ = sawtooth(500)
    plant = Plant(P0)
    assert simulate(P0, drive).tobytes() == plant.run(drive).tobytes()
    st = plant.state
    assert set(st) == {"x1_m", "v1_m_s", "x2_m", "v2_m_s", "va_v", "mode", "tick"}
    assert st["tick"] == 500 and st["mode"] in ("stuck", "slide+", "slide-")
    assert isinstance(plant.switch_count, int)
    assert plant.run(np.array([])).shape == (0,)
    plant.reset()
    assert plant.state == {"x1_m": 0.0, "v1_m_s": 0.0, "x2_m": 0.0, "v2_m_s": 0.0,
                           "va_v": 0.0, "mode": "stuck", "tick": 0}
    assert plant.switch_count == 0


@pytest.mark.parametrize("kwargs", [
    {"setup": "bogus"}, {"substeps": 0}, {"substeps": 2.5}, {"substeps": True},
    {"fs_hz": 0.0}, {"fs_hz": float("nan")},
    {"forces": SliderForces(mu_k_pos=0.4, mu_s_pos=0.3)},
    {"forces": "nope"},
])
def test_rejects_bad_construction(kwargs):
    with pytest.raises(ValueError):
        Plant(P0, **kwargs)


@pytest.mark.parametrize("bad", [np.array([0.0, np.nan]), np.array([np.inf]),
                                 np.zeros((2, 2))])
def test_rejects_bad_drive(bad):
    with pytest.raises(ValueError):
        Plant(P0).run(bad)


def test_rejects_bad_forces():
    with pytest.raises(ValueError):
        SliderForces(mu_k_pos=-0.1)
    with pytest.raises(ValueError):
        SliderForces(f_ext_n=float("inf"))
    with pytest.raises(ValueError):
        SliderForces(cable_n_per_m=-1.0)
