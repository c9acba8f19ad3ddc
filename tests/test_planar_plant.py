"""Planar stick-slip plant (idmbench.model.planar_plant): symmetries, reference, friction laws.

Per-cycle motion: 300 Hz at 20 kHz repeats exactly every 3 cycles (200 ticks), so the motion
per cycle is the pose difference over a multiple of 200 ticks divided by the cycles, taken
after the start-up cycles. The independent reference (tests/planar_reference.py) is a
fixed-step RK4 of the full eq. 3.6 mass matrix in world coordinates with located events; at
its 2.5 us step it is itself within ~0.3 % of its converged translation (rotation 1e-6).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from idmbench.model.drive import codes_to_volts
from idmbench.model.effects import EffectSet
from idmbench.model.planar_drive import (PAIR_DIRECTIONS, ChannelSpec, PlanarDriveSpec, pair_move,
                                         planar_da_codes, rotation)
from idmbench.model.planar_effects import (ContactPressure, LimitSurface, PlanarTilt,
                                           apply_planar_effects, planar_effects_from_dict)
from idmbench.model.planar_params import PlanarParams
from idmbench.model.planar_plant import PlanarPlant

sys.path.insert(0, str(Path(__file__).resolve().parent))
from planar_reference import PlanarReference  # noqa: E402

P0 = PlanarParams()
OFF = ChannelSpec("off")
ACT1 = PlanarDriveSpec((ChannelSpec(), OFF, OFF), cycles=13)


def volts(spec) -> np.ndarray:
    return codes_to_volts(planar_da_codes(spec))


def per_cycle(pose: np.ndarray, start: int = 200, periods: int = 3) -> np.ndarray:
    """Mean (dx m, dy m, dtheta rad) per cycle over `periods` x 3 cycles from tick `start`."""
    return (pose[start + 200 * periods] - pose[start]) / (3 * periods)


def run(spec, params=P0, **kw) -> np.ndarray:
    return PlanarPlant(params, **kw).run(volts(spec))


# ------------------------------------------------------------------------------ symmetries
def test_in_phase_forward_on_all_three_is_pure_clockwise_rotation():
    pose = run(rotation("cw", cycles=13))
    assert not pose[:, :2].any()  # x, y exactly 0.0 at every tick
    d = per_cycle(pose)
    assert d[2] < 0
    # design notes 2b (independent reference): about -3.23 mdeg per cycle
    assert math.degrees(d[2]) * 1e3 == pytest.approx(-3.23, rel=0.02)
    ccw = per_cycle(run(rotation("ccw", cycles=13)))
    assert ccw[2] > 0


def test_pair_2_forward_3_backward_aligned_is_pure_translation_along_plus_y():
    pose = run(pair_move("+y", cycles=13))
    th0 = pose[200, 2]
    # after the start-up (the mirror channel starts at 100 V) the rotation is exactly still
    assert np.all(pose[200:, 2] == th0)
    d = per_cycle(pose)
    # straight along the plate's own +y axis (turned by the start-up angle th0)
    assert math.atan2(d[1], d[0]) == pytest.approx(math.pi / 2 + th0, abs=1e-9)
    assert d[1] > 1e-6


def test_six_pair_directions_are_60_degrees_apart_with_aligned_edges():
    for ang in PAIR_DIRECTIONS:
        pose = run(pair_move(ang, cycles=10))
        th0 = pose[200, 2]
        assert np.all(pose[200:, 2] == th0), ang
        d = per_cycle(pose, periods=2)
        heading = math.degrees(math.atan2(d[1], d[0]) - th0) % 360
        assert heading == pytest.approx(ang, abs=1e-6)


def test_unaligned_edges_rotate_a_little_and_head_a_few_degrees_off():
    d = per_cycle(run(pair_move("+y", cycles=13, align_edges=False)))
    rot_mdeg = math.degrees(d[2]) * 1e3
    off_deg = 90 - math.degrees(math.atan2(d[1], d[0]))
    assert 0.1 < rot_mdeg < 1.0  # design notes: about +0.38 mdeg per cycle
    assert 1.0 < off_deg < 5.0  # design notes: about 2.7 deg off
    # measured here: 0.392 mdeg and 2.91 deg (the design notes quote 0.38 and 2.7; see the report)
    assert rot_mdeg == pytest.approx(0.38, rel=0.1) and off_deg == pytest.approx(2.7, rel=0.1)


def test_actuator_1_alone_moves_along_plus_x_and_turns_clockwise():
    d = per_cycle(run(ACT1))
    assert d[0] > 0 and abs(d[1]) < 1e-3 * d[0] and d[2] < 0
    # design notes 2b: about 0.74 um along +x with -0.87 mdeg per cycle
    assert d[0] * 1e6 == pytest.approx(0.74, rel=0.03)
    assert math.degrees(d[2]) * 1e3 == pytest.approx(-0.87, rel=0.03)


# ------------------------------------------------------------------------------ API
def test_chunks_give_the_same_result_bit_for_bit():
    v = volts(pair_move("+y", cycles=6, align_edges=False))
    for params in (P0, P0.with_(friction="limit_surface")):
        whole = PlanarPlant(params).run(v)
        p = PlanarPlant(params)
        cuts = [0, 1, 37, 38, 150, 299, len(v)]
        parts = np.concatenate([p.run(v[a:b]) for a, b in zip(cuts[:-1], cuts[1:])])
        np.testing.assert_array_equal(parts, whole)
        p.reset()
        np.testing.assert_array_equal(p.run(v), whole)


def test_rest_state_and_input_checks():
    p = PlanarPlant(P0)
    np.testing.assert_array_equal(p.run(np.zeros((50, 3))), 0.0)
    s = p.state
    assert s["translation"] == "stuck" and s["rotation"] == "stuck" and s["tick"] == 50
    assert s["d_m"] == (0.0, 0.0, 0.0) and s["x_m"] == 0.0
    p.run(volts(ACT1)[:120])
    s = p.state
    assert s["tick"] == 170 and s["x_m"] > 0 and s["va_v"][0] > 0
    assert p.event_counts["translation_breakaway"] > 0 and p.switch_count > 0
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        p.run(np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        p.run(np.full((2, 3), np.nan))
    with pytest.raises(ValueError, match="substeps"):
        PlanarPlant(P0, substeps=0)
    with pytest.raises(ValueError, match="ext_force_n"):
        PlanarPlant(P0, ext_force_n=(1.0,))


# ------------------------------------------------------------------------------ reference
@pytest.mark.parametrize("case", ["rotation", "act1", "pair", "act1_limit"])
def test_plant_agrees_with_the_independent_reference(case):
    params = P0.with_(friction="limit_surface") if case == "act1_limit" else P0
    spec = {"rotation": rotation("cw", 0.1, cycles=2), "act1": ACT1,
            "pair": pair_move("+y", cycles=2), "act1_limit": ACT1}[case]
    v = volts(spec)[:100]  # the first fast edges and their ringing (1.5 cycles)
    plant = PlanarPlant(params).run(v)
    ref = PlanarReference(params).run(v)
    # translation: the reference's own step error is ~0.3 %; a wrong mass matrix term, sign or
    # friction law moves it by several % or more
    scale = max(np.abs(ref[:, :2]).max(), 1e-9)
    assert np.abs(plant[:, :2] - ref[:, :2]).max() < 6e-3 * scale, case
    rscale = np.abs(ref[:, 2]).max()
    tol = 6e-3 if case == "act1_limit" else 1e-4
    assert np.abs(plant[:, 2] - ref[:, 2]).max() < tol * rscale, case


# ------------------------------------------------------------------------------ friction laws
def test_external_load_below_threshold_stays_exactly_still_and_above_moves():
    fs, ms = P0.friction_force_n, P0.friction_moment_nm
    for law in ("decoupled", "limit_surface"):
        p = P0.with_(friction=law)
        still = PlanarPlant(p, ext_moment_nm=0.95 * ms).run(np.zeros((40, 3)))
        assert not still.any(), law
        turn = PlanarPlant(p, ext_moment_nm=1.05 * ms).run(np.zeros((40, 3)))
        assert turn[-1, 2] > 0 and np.abs(turn[:, :2]).max() < 1e-20, law
        slide = PlanarPlant(p, ext_force_n=(0.0, -1.05 * fs)).run(np.zeros((40, 3)))
        assert slide[-1, 1] < 0 and abs(slide[-1, 0]) < 1e-9 * abs(slide[-1, 1]), law
        # decoupled: the rotation is exactly still; limit surface: rounding of the joint direction
        assert abs(slide[-1, 2]) <= (0.0 if law == "decoupled" else 1e-15), law


def test_combined_force_and_moment_break_away_earlier_on_the_limit_surface():
    fs, ms = P0.friction_force_n, P0.friction_moment_nm
    load = dict(ext_force_n=(0.8 * fs, 0.0), ext_moment_nm=-0.8 * ms)
    dec = PlanarPlant(P0, **load).run(np.zeros((40, 3)))
    assert not dec.any()  # each below its own limit
    lim = PlanarPlant(P0.with_(friction="limit_surface"), **load).run(np.zeros((40, 3)))
    assert lim[-1, 0] > 0 and lim[-1, 2] < 0  # 0.64 + 0.64 > 1: both move, together


def test_limit_surface_slides_with_less_force_when_turning():
    # a plate that translates and turns at once: the shared budget gives each less friction
    dec, lim = run(ACT1), run(ACT1, P0.with_(friction="limit_surface"))
    d_dec, d_lim = per_cycle(dec), per_cycle(lim)
    assert d_lim[0] > d_dec[0] and abs(d_lim[2]) > abs(d_dec[2])
    # pure rotation (x, y held by symmetry) is the same under both laws
    r_dec, r_lim = run(rotation("cw", cycles=6)), run(rotation("cw", cycles=6),
                                                       P0.with_(friction="limit_surface"))
    np.testing.assert_allclose(r_lim[:, 2], r_dec[:, 2], rtol=1e-9, atol=1e-15)


def test_moment_factor_toward_the_rim_slows_rotation():
    r23 = per_cycle(run(rotation("cw", cycles=13)))[2]
    r1 = per_cycle(run(rotation("cw", cycles=13), P0.with_(moment_factor=1.0)))[2]
    assert r23 < 0 and r1 < 0 and abs(r1) < abs(r23)


def test_planar_effects_map_onto_params_and_load():
    eff = planar_effects_from_dict({"limit_surface": {}, "contact_pressure": {"moment_factor": 0.9},
                                    "planar_tilt": {"angle_deg": 0.5, "azimuth_deg": 90.0}})
    params, force, moment = apply_planar_effects(eff, P0)
    assert params.friction == "limit_surface" and params.moment_factor == 0.9 and moment == 0.0
    f = (P0.M + sum(P0.m)) * P0.g * math.sin(math.radians(0.5))
    assert force == pytest.approx((0.0, -f), abs=1e-15)
    assert apply_planar_effects((), P0) == (P0, (0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="contact_pressure.*moment_factor: 0.5 outside"):
        planar_effects_from_dict({"contact_pressure": {"moment_factor": 0.5}})
    with pytest.raises(ValueError, match="unknown effect"):
        planar_effects_from_dict({"tilt": {"angle_deg": 1}})
    with pytest.raises(ValueError, match="limit_surface.*unknown parameter"):
        planar_effects_from_dict({"limit_surface": {"x": 1}})
    assert LimitSurface().validate() and ContactPressure().validate() and PlanarTilt().validate()
    # the same through the effect set's hook that the planar bench model calls
    assert EffectSet(eff).planar_plant(P0) == (params, force, moment)


def test_tilt_uphill_slows_a_pair_move():
    up = PlanarTilt(angle_deg=0.3, azimuth_deg=90.0)
    _, force, _ = apply_planar_effects((up,), P0)
    flat = per_cycle(run(pair_move("+y", cycles=13)))[1]
    tilted = per_cycle(run(pair_move("+y", cycles=13), ext_force_n=force))[1]
    assert 0 < tilted < flat


@pytest.mark.parametrize("params", [PlanarParams(), PlanarParams(
    m=(0.05, 0.07, 0.03), r=(0.05, 0.04, 0.06), phi_deg=(80.0, 200.0, 340.0),
    friction="limit_surface")], ids=["table-3.1", "unequal-limit-surface"])
def test_factored_taylor_recursion_matches_the_mode_matrices(params):
    """The kernel's Taylor recursion (factored through the piezo forces) gives the terms
    A^n z / n! of each mode's matrix and the force rows' coefficients, unequal counter-masses
    and radii included."""
    from idmbench.model import _planar_kernel as k

    plant = PlanarPlant(params)
    rng = np.random.default_rng(3)
    scale = np.array([1e-6] * 3 + [1e-3] * 3 + [1e-6] * 3 + [1e-3] * 3 + [50.0] * 6 + [1.0] * 3)
    for c in range(4):
        z = rng.normal(size=k.NZ) * scale
        terms = np.zeros((plant._nterms + 1, k.NZ))
        coefs = np.full((k.N_EV, plant._nterms + 1 + k.COEF_PAD), 7.0)
        k._taylor(plant._tc, c, z, terms, plant._nterms, coefs)
        ref = np.zeros_like(terms)
        ref[0] = z
        for n in range(1, plant._nterms + 1):
            ref[n] = plant._modes[c] @ ref[n - 1] / n
        assert np.max(np.abs(terms - ref) / (np.max(np.abs(ref), axis=0) + 1e-300)) < 1e-12
        # the force and moment friction must hold, from the same recursion
        force = plant._base @ ref.T
        assert not coefs[:3, plant._nterms + 1:].any()  # the padding _horner reads
        assert np.max(np.abs(coefs[:3, :plant._nterms + 1] - force) / np.max(np.abs(force), axis=1)[:, None]) < 1e-12


@pytest.mark.parametrize("params", [PlanarParams(), PlanarParams().with_(friction="limit_surface")],
                         ids=["decoupled", "limit_surface"])
def test_transition_products_over_each_class_columns_match_the_dense_product(params):
    """The kernel's products run over each class's columns only (_planar_kernel.COLS, the
    displacement rows starting from their own value): the same as the dense Phi z; the build
    refuses matrices with a nonzero outside those columns."""
    from idmbench.model import _planar_kernel as k
    from idmbench.model.planar_plant import _check_actuator_columns

    plant = PlanarPlant(params)
    rng = np.random.default_rng(5)
    scale = np.array([1e-6] * 3 + [1e-3] * 3 + [1e-6] * 3 + [1e-3] * 3 + [50.0] * 6 + [1.0] * 3)
    classes = (0, 3) if params.friction == "limit_surface" else range(4)
    for c in classes:
        z = rng.normal(size=k.NZ) * scale
        ev = plant._evo[c, :plant._nevo[c]]
        for phis in (plant._phis, plant._fphis):
            for j in (1, phis.shape[1] - 1):
                out = np.empty(k.NZ)
                k._prop_to(phis, c, j, z, out)
                dense = phis[c, j] @ z
                np.testing.assert_allclose(out[ev], dense[ev], rtol=1e-13,
                                           atol=1e-15 * np.abs(dense).max())
    args = (plant._phis, plant._fphis, plant._rows, plant._frows, plant._base, plant._evo,
            plant._nevo, int(plant._fpar[k.P_LAW]))
    _check_actuator_columns(*args)
    c = classes[-1] if params.friction == "limit_surface" else 1
    bad = plant._phis.copy()
    bad[c, 1, plant._evo[c, 0], k.IETA] = 1e-3  # a column the class's products skip
    with pytest.raises(AssertionError, match="column pattern"):
        _check_actuator_columns(bad, *args[1:])


def test_event_series_evaluation_matches_polyval():
    """_horner (the event root's inner loop, split by the power mod 4, reading the zero
    padding past the last term) gives the series and its derivative."""
    from idmbench.model import _planar_kernel as k

    rng = np.random.default_rng(5)
    for nterms in (4, 8, 13, 15, 22):
        coefs = np.zeros((k.N_EV, nterms + 1 + k.COEF_PAD))
        coefs[:, :nterms + 1] = rng.normal(size=(k.N_EV, nterms + 1)) * 0.5 ** np.arange(nterms + 1)
        c = coefs[k.EQ, :nterms + 1][::-1]
        for s in (0.0, 1e-3, 0.37, 1.0, 1.9):
            p, dp = k._horner(coefs, k.EQ, nterms, s)
            assert p == pytest.approx(np.polyval(c, s), rel=1e-13, abs=1e-15)
            assert dp == pytest.approx(np.polyval(np.polyder(c), s), rel=1e-13, abs=1e-15)


def test_straight_slide_test_refuses_a_turning_velocity_series():
    """A slide is solved exactly on its series only while its velocity stays along the held
    direction (_straight; _straight_start on the first two terms): a planted component across
    the direction above STRAIGHT_TOL makes it refuse."""
    from idmbench.model import _planar_kernel as k

    plant = PlanarPlant(P0)
    n, h = plant._nterms_c, plant._fpar[k.P_H]
    fstate = np.zeros(k.N_FSTATE)
    u = np.array([0.6, 0.8])
    fstate[k.F_U0], fstate[k.F_U1] = u
    terms = np.zeros((n + 1, k.NZ))
    along = 1e-3 * (-1.0 / (3 * h)) ** np.arange(n + 1)
    terms[:, k.IVX], terms[:, k.IVY] = along * u[0], along * u[1]
    assert k._straight(terms, n, h, fstate)
    for order, rel, ok in ((0, 1e-8, True), (3, 1e-3, False), (1, 1e-5, False)):
        t = terms.copy()
        t[order, k.IVX] += -u[1] * rel * 1e-3 / h ** order
        t[order, k.IVY] += u[0] * rel * 1e-3 / h ** order
        assert k._straight(t, n, h, fstate) == ok, (order, rel)
    # the first-two-terms test from a state: at rest under a force along u it is straight,
    # across it it is not
    z = np.zeros(k.NZ)
    z[k.IVX], z[k.IVY] = 1e-4 * u
    z[k.IFX], z[k.IFY] = -P0.friction_force_n * u
    assert k._straight_start(z, plant._base, plant._tc, fstate, h)
    z[k.IFX] += 0.5 * u[1] * P0.friction_force_n
    z[k.IFY] -= 0.5 * u[0] * P0.friction_force_n
    assert not k._straight_start(z, plant._base, plant._tc, fstate, h)


def test_state_at_an_event_matches_the_series_row_by_row():
    """_state_at (fifteen rows in locals, advanced order by order) is Horner's rule per row on
    a real series of every class: the rows held in that class come out bitwise as they were,
    the commanded voltages and force slots are not touched."""
    from idmbench.model import _planar_kernel as k

    plant = PlanarPlant(P0)
    rng = np.random.default_rng(8)
    n = plant._nterms_c
    scale = np.array([1e-6] * 3 + [1e-3] * 3 + [1e-6] * 3 + [1e-3] * 3 + [50.0] * 6 + [1.0] * 3)
    for c in range(4):
        z0 = rng.normal(size=k.NZ) * scale
        terms = np.zeros((n + 1, k.NZ))
        k._taylor(plant._tc, c, z0.copy(), terms, n, plant._coefs.copy())
        z = z0.copy()
        s = 0.7 * plant._fpar[k.P_H]
        k._state_at(terms, n, s, z)
        ev = plant._evo[c, :plant._nevo[c]]
        held = np.setdiff1d(np.arange(k.NZ), ev)
        assert np.array_equal(z[held], z0[held])
        assert np.array_equal(z[15:], z0[15:])
        for r in range(15):
            acc = terms[n, r]
            for m in range(n - 1, -1, -1):
                acc = acc * s + terms[m, r]
            assert z[r] == acc
        assert not np.array_equal(z[ev], z0[ev])  # the evolving rows did move


def test_straight_slides_are_solved_on_their_series_and_do_not_depend_on_the_grid():
    """The aligned +y pair slides straight: its events are located on the sub-steps' own
    series (no fine cells after the start-up), its slides go in spans up to the next event,
    and the per-cycle motion does not depend on the sub-step grid."""
    v = volts(pair_move("+y", cycles=12))
    plant = PlanarPlant(P0)
    start = plant.run(v[:200])  # the start-up cycles turn the plate: not straight
    w0, sw0 = plant.work_counts, plant.switch_count
    pose = np.concatenate([start, plant.run(v[200:])])
    w = {key: val - w0[key] for key, val in plant.work_counts.items()}
    n = len(v) - 200
    assert w["coarse_cells"] > 0.5 * (plant.switch_count - sw0) > 0
    assert w["fine_intervals"] <= 0.02 * n
    assert w["slide_steps"] < 4.0 * n  # 5.3 a tick with sub-step-long slide steps
    fine = PlanarPlant(P0, substeps=32).run(v)
    step = pose[-1] - pose[200]
    assert np.abs(fine[-1] - fine[200] - step).max() < 1e-9 * np.abs(step).max()


# ------------------------------------------------------------------------------ turning slides
def _turning_states(params, spec, want, rest):
    """Real sliding states of a run whose slide direction turns: (plant, z, istate, fstate)
    at tick starts (the next tick's voltages in z), sliding (rest=False) or just broken away
    from rest at the tick start (rest=True)."""
    from idmbench.model import _planar_kernel as k

    v = volts(spec)
    plant = PlanarPlant(params)
    out = []
    for i in range(len(v) - 1):
        plant.run(v[i:i + 1])
        z, ist, fst = plant._z.copy(), plant._istate.copy(), plant._fstate.copy()
        z[k.IVC0:k.IVC0 + 3] = v[i + 1]
        fpar = plant._fpar
        if rest:
            if ist[k.S_TMODE] != 0 or not k._event_state(plant._base, z, ist, fst, fpar):
                continue
            lim = fpar[k.P_LAW] == k.LAW_LIMIT
            k._switch(k.K_LBREAK if lim else k.K_TBREAK, z, plant._base, ist, fst, fpar,
                      plant._counters.copy())
            if ist[k.S_TMODE] != 1:
                continue
        elif ist[k.S_TMODE] != 1:
            continue
        k._slide_dir_from_velocity(z, fst, fpar)
        k._set_slots(z, ist, fst, fpar)
        out.append((plant, z, ist, fst))
        if len(out) == want:
            break
    return out


def _friction_ode(plant, c, fstate):
    """dz/dt of the mode matrix of class c with the friction slots set from the velocity at
    every evaluation (-Fs nu / |nu|): the ODE the nonlinear series solves."""
    from idmbench.model import _planar_kernel as k

    fpar, a = plant._fpar, plant._modes[c]
    lim = fpar[k.P_LAW] == k.LAW_LIMIT
    fs, reff = fpar[k.P_FS], fpar[k.P_REFF]

    def rhs(_t, y):
        y = y.copy()
        n0, n1, n2 = y[k.IVX], y[k.IVY], reff * y[k.IW] if lim else 0.0
        s = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        y[k.IFX] = fstate[k.F_EXB] - fs * n0 / s
        y[k.IFY] = fstate[k.F_EYB] - fs * n1 / s
        if lim:
            y[k.IMO] = fpar[k.P_MEXT] - fs * reff * n2 / s
        return a @ y
    return rhs


@pytest.mark.parametrize("law, rest", [("decoupled", False), ("decoupled", True), ("limit_surface", False),
                                       # DOP853 needs ~600,000 steps on this stiff ODE (~100 s): a long case
                                       pytest.param("limit_surface", True, marks=pytest.mark.long)])
def test_nonlinear_series_of_a_turning_slide_matches_a_tight_reference(law, rest):
    """_taylor_nl (the friction direction's own series) over the step it says it supports
    agrees with DOP853 at rtol 1e-13 of the same ODE (friction from the velocity at every
    stage), on real states of slides that turn, moving and just broken away from rest; the
    slides do turn (a held direction would be off by far more than the tolerance)."""
    from scipy.integrate import solve_ivp

    from idmbench.model import _planar_kernel as k

    params = P0.with_(friction=law)
    spec = (pair_move("+y", cycles=2, align_edges=False) if law == "decoupled" else ACT1)
    states = _turning_states(params, spec, 3 if rest else 6, rest)
    assert len(states) >= 3
    max_turn = 0.0
    for plant, z, ist, fst in states:
        fpar, n = plant._fpar, plant._nterms_c
        c = int(k._mode_class(ist))
        terms = np.zeros((k.MAX_TERMS + 1, k.NZ))
        coefs = np.zeros((k.N_EV, k.MAX_TERMS + 1 + k.COEF_PAD))
        nl = np.zeros((7, k.MAX_TERMS + 1))
        hnl = k._taylor_nl(plant._tc, c, z, terms, n, coefs, nl, fst, fpar)
        assert hnl > 0.0
        s = min(hnl, fpar[k.P_H])
        # up to before a stop (the ODE is singular there; the series' events find it)
        for x in np.linspace(0.0, s, 65)[1:]:
            zx = z.copy()
            k._state_at(terms, n, x, zx)
            if zx[k.IVX] * fst[k.F_U0] + zx[k.IVY] * fst[k.F_U1] <= 0.0:
                s = 0.5 * x
                break
        t0 = 0.1 * s if rest else 0.0  # from rest: the ODE from off its (stiff) singular point
        za = z.copy()
        k._state_at(terms, n, t0, za)
        ref = solve_ivp(_friction_ode(plant, c, fst), (t0, s), za, method="DOP853",
                        rtol=1e-13, atol=1e-30).y[:, -1]
        got = z.copy()
        k._state_at(terms, n, s, got)
        vscale = math.hypot(ref[k.IVX], ref[k.IVY])
        assert math.hypot(*(got[k.IVX:k.IVY + 1] - ref[k.IVX:k.IVY + 1])) < 1e-10 * vscale
        xscale = math.hypot(ref[k.IXI], ref[k.IETA])
        assert math.hypot(*(got[:2] - ref[:2])) < 1e-10 * xscale
        assert abs(got[k.IW] - ref[k.IW]) <= 1e-10 * max(abs(ref[k.IW]), 1e-12)
        assert np.allclose(got[k.ID0:k.IVA0 + 3], ref[k.ID0:k.IVA0 + 3], rtol=1e-9,
                           atol=1e-12 * np.abs(ref[k.ID0:k.IVA0 + 3]).max())
        u1 = ref[k.IVX:k.IVY + 1] / vscale
        max_turn = max(max_turn, math.hypot(*(u1 - fst[k.F_U0:k.F_U1 + 1])))
        # its events' force rows are the piezo forces of the same series
        q, _ = k._horner(coefs, k.EQ, n, s)
        assert q == pytest.approx(float(plant._base[k.EQ] @ got), rel=1e-9, abs=1e-12)
    assert max_turn > 1e-2


def test_nonlinear_series_of_a_straight_slide_is_the_held_direction_series():
    """Where the slide is straight (friction along a fixed u), the nonlinear series has no
    friction terms past the first order and equals the exact held-direction series (_taylor)
    to rounding: a state moving along u under a net force along u, unequal counter-masses."""
    from idmbench.model import _planar_kernel as k

    params = P0.with_(m=(0.05, 0.06, 0.04))
    plant = PlanarPlant(params)
    n = plant._nterms_c
    u = np.array([0.6, -0.8])
    # piezos at rest with no force (Va = Vc = 0, d = 0): only friction and a load along u act
    z = np.zeros(k.NZ)
    z[k.IVX], z[k.IVY] = 2e-3 * u
    fst = np.zeros(k.N_FSTATE)
    ist = np.zeros(k.N_ISTATE, dtype=np.int64)
    ist[k.S_TMODE] = 1
    fpar = plant._fpar.copy()
    fst[k.F_EXB], fst[k.F_EYB] = 3.0 * params.friction_force_n * u
    fpar[k.P_FEXTX], fpar[k.P_FEXTY] = fst[k.F_EXB], fst[k.F_EYB]
    k._slide_dir_from_velocity(z, fst, fpar)
    k._set_slots(z, ist, fst, fpar)
    # the mass matrix is not isotropic: a load along u accelerates along Mi u; a straight
    # slide needs Mi (F_ext - Fs u) along u, so pick u an eigenvector of the mass matrix
    e, q = np.linalg.eigh(np.linalg.inv(np.array([[plant._tc[k.TC_MI], plant._tc[k.TC_MI + 1]],
                                                  [plant._tc[k.TC_MI + 2],
                                                   plant._tc[k.TC_MI + 3]]])))
    u = q[:, 0]
    z[k.IVX], z[k.IVY] = 2e-3 * u
    fst[k.F_EXB], fst[k.F_EYB] = 3.0 * params.friction_force_n * u
    k._slide_dir_from_velocity(z, fst, fpar)
    k._set_slots(z, ist, fst, fpar)
    c = int(k._mode_class(ist))
    held = np.zeros((k.MAX_TERMS + 1, k.NZ))
    k._taylor(plant._tc, c, z, held, n, plant._coefs.copy())
    assert k._straight(held, n, plant._fpar[k.P_H], fst)
    series = np.zeros((k.MAX_TERMS + 1, k.NZ))
    nl = np.zeros((7, k.MAX_TERMS + 1))
    hnl = k._taylor_nl(plant._tc, c, z, series, n, plant._coefs.copy(), nl, fst, fpar)
    assert hnl > plant._fpar[k.P_H]
    # the direction turns by < STRAIGHT_TOL over the sub-step: the two series give the same
    # state to that fraction of the friction impulse, and the same lower orders to rounding
    h = plant._fpar[k.P_H]
    za, zb = z.copy(), z.copy()
    k._state_at(held, n, h, za)
    k._state_at(series, n, h, zb)
    dv = math.hypot(za[k.IVX] - z[k.IVX], za[k.IVY] - z[k.IVY])
    assert dv > 0.0
    assert math.hypot(za[k.IVX] - zb[k.IVX], za[k.IVY] - zb[k.IVY]) < 1e-6 * dv
    dx = math.hypot(za[k.IXI], za[k.IETA])
    assert math.hypot(za[k.IXI] - zb[k.IXI], za[k.IETA] - zb[k.IETA]) < 1e-6 * dx
    for r in range(15):
        scale = np.abs(held[:3, r]).max()
        assert np.abs(series[:3, r] - held[:3, r]).max() <= 1e-13 * max(scale, 1e-300), r


def test_turning_slides_run_on_their_own_series():
    """The lag-0.1 rotation's slides turn: they run on their own series (nl steps), no longer
    at the fine points, and the per-cycle motion agrees with 32 sub-steps."""
    v = volts(rotation("cw", 0.1, cycles=15))
    plant = PlanarPlant(P0)
    pose = plant.run(v)
    w = plant.work_counts
    assert w["nl_steps"] > 1.0 * len(v)
    assert w["fine_intervals"] < 0.3 * len(v)  # 1.4 a tick at the fine points before
    fine = PlanarPlant(P0, substeps=32).run(v)
    a, b = per_cycle(pose), per_cycle(fine)
    assert math.hypot(*(a[:2] - b[:2])) < 1e-3 * math.hypot(*b[:2])
    assert abs(a[2] - b[2]) < 1e-6 * abs(b[2])
