"""The diagnosis's speed-ups change no bit: memoised simulations, batched Jacobian columns and
grids, the rig's plant built without the tables it never uses, shared transition tables."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from idmbench.diagnose import fitting
from idmbench.diagnose.fitting import Problem, fit
from idmbench.experiment.characterize import PLAN
from idmbench.experiment.plan import record_on_model
from idmbench.ident.prepare import prepare_all
from idmbench.model import plant as plant_mod
from idmbench.model.effects import LIBRARY, EffectSet
from idmbench.model.params import PlantParams
from idmbench.model.plant import Plant, SliderForces, simulate
from idmbench.model.profile import parse_profile

P0 = PlantParams()


@pytest.fixture(scope="module")
def problem() -> Problem:
    """Three short recordings (two rig runs, one forward sawtooth) of a bench with a tilt and creep."""
    keep = {"piezo-step-hold", "piezo-triangle", "idm-fwd-100V-300Hz"}
    plan = tuple(dataclasses.replace(e, spec=dataclasses.replace(e.spec, cycles=min(e.spec.cycles, 4)))
                 for e in PLAN if e.name in keep)
    recs = record_on_model(parse_profile("[plant]\nk = 1.03e7\nmu = 0.3\n[effects.tilt]\nangle_deg = 0.4\n"
                                         "[effects.creep]\nrate = 0.02\n"), plan)
    return Problem(prepare_all(recs))


def _fresh_simulation(pr: Problem, j: int, params: PlantParams, effects: EffectSet) -> np.ndarray:
    """Recording j simulated the way the fits did before any memo: a new plant, a new operator."""
    p = pr.preps[j]
    pp, forces = effects.plant(params)
    op = effects.drive_operator()
    return simulate(pp, op(p.v) if op else p.v, p.setup, forces=SliderForces(**forces), fs_hz=pr.fs)


MODELS = [
    (P0, EffectSet()),
    (P0.with_(mu=0.41), EffectSet()),
    (P0.with_(k=1.2e7), EffectSet()),
    (P0, EffectSet((LIBRARY["tilt"](angle_deg=0.3),))),
    (P0, EffectSet((LIBRARY["creep"](rate=0.03),))),
    (P0.with_(mu=0.2), EffectSet((LIBRARY["creep"](rate=0.03), LIBRARY["viscous_friction"](b_n_s_per_m=40.0)))),
    (P0.with_(mu=0.41), EffectSet()),  # a repeat: served from the memo
]


def test_rig_positions_do_not_depend_on_mu_or_slider_forces():
    # what lets the memo share the rig's simulations across mu and every slider effect
    drive = np.repeat(np.random.default_rng(3).uniform(0.0, 100.0, 300), 12)
    ref = simulate(P0, drive, "piezo")
    for mu, forces in ((0.05, SliderForces()), (1.4, SliderForces(f_ext_n=0.2, viscous_n_s_per_m=80.0,
                                                                   cable_n_per_m=3000.0, cable_x0_m=3e-5)),
                       (0.3, SliderForces(mu_k_pos=0.3, mu_s_pos=0.6))):
        assert simulate(P0.with_(mu=mu), drive, "piezo", forces=forces).tobytes() == ref.tobytes()


def test_rig_tables_and_shared_tables_give_the_same_bits():
    drive = np.repeat(np.random.default_rng(4).uniform(0.0, 100.0, 200), 10)
    for setup in ("piezo", "idm"):
        plant_mod._TABLES.clear()
        first = Plant(P0, setup)
        again = Plant(P0.with_(mu=0.5), setup)  # the same matrices: the memoised tables
        assert again._phis is first._phis
        plant_mod._TABLES.clear()
        fresh = Plant(P0.with_(mu=0.5), setup)
        assert fresh.run(drive).tobytes() == again.run(drive).tobytes()
    # the rig's whole-tick matrix is the full tables' one, bit for bit
    rig, idm = Plant(P0, "piezo"), Plant(P0, "idm")
    assert rig._phis[0, -1].tobytes() == idm._phis[0, -1].tobytes()


@pytest.mark.parametrize("parallel", [True, False])
def test_simulate_many_and_memo_equal_fresh_simulations(problem, parallel, monkeypatch):
    monkeypatch.setattr(fitting, "PARALLEL", parallel)
    pr = Problem(problem.preps)
    pr.smooth_creep = False  # creep held per tick: the exact engine's batched path (the screening's)
    for j in range(len(pr.preps)):
        many = pr.simulate_many(j, MODELS)
        for x, (params, effects) in zip(many, MODELS):
            ref = _fresh_simulation(pr, j, params, effects)
            assert x.tobytes() == ref.tobytes()
            assert pr.simulate(j, params, effects).tobytes() == ref.tobytes()
            assert not x.flags.writeable  # shared with the memo
    rig = [j for j, p in enumerate(pr.preps) if p.setup == "piezo"]
    n = pr.simulations
    for j in rig:  # mu and a slider effect do not enter the rig: nothing simulated again
        pr.simulate(j, P0.with_(mu=0.77), EffectSet((LIBRARY["tilt"](angle_deg=-0.2),)))
    assert pr.simulations == n


def test_batched_jacobian_gives_the_same_fit(problem, monkeypatch):
    weights = [1.0] * len(problem.preps)
    effect = (LIBRARY["tilt"](angle_deg=0.2),)
    batched = fit(Problem(problem.preps), P0, effect, ["k", "mu"], weights=weights, max_nfev=6)

    def no_workers(*a, workers=None, **k):
        return real(*a, **k)

    real = fitting.least_squares
    monkeypatch.setattr(fitting, "least_squares", no_workers)
    plain = fit(Problem(problem.preps), P0, effect, ["k", "mu"], weights=weights, max_nfev=6)
    assert batched.nfev == plain.nfev
    assert batched.params == plain.params and batched.effects == plain.effects
    assert all(a.tobytes() == b.tobytes() for a, b in zip(batched.resid, plain.resid))


def test_smooth_creep_is_the_general_plant_with_the_continuous_extension(problem):
    """With smooth_creep (the default, and the selected model's final refit) a creep model is
    simulated as the emulator does: the general plant, creep as a continuous extension."""
    pr = Problem(problem.preps)
    params, effects = MODELS[4]
    for j in range(len(pr.preps)):
        plant = effects.make_plant(params, pr.preps[j].setup, fs_hz=pr.fs)
        ref = effects.drive_and_run(plant, effects.drive_operator(), pr.preps[j].v)
        assert pr.simulate(j, params, effects).tobytes() == ref.tobytes()
        held = _fresh_simulation(pr, j, params, effects)
        assert not np.array_equal(ref, held)  # the two creep paths really differ



def test_fit_without_stderr_is_the_same_fit(problem):
    effect = (LIBRARY["tilt"](angle_deg=0.2),)
    weights = [1.0] * len(problem.preps)
    full = fit(Problem(problem.preps), P0, effect, ["k", "mu"], weights=weights, max_nfev=6)
    bare = fit(Problem(problem.preps), P0, effect, ["k", "mu"], weights=weights, max_nfev=6, stderr=False)
    assert full.stderr and bare.stderr == {}
    assert bare.params == full.params and bare.effects == full.effects and bare.nfev == full.nfev
    assert all(a.tobytes() == b.tobytes() for a, b in zip(full.resid, bare.resid))


def test_drive_effect_rig_starts_stop_when_two_reach_the_same_minimum(problem, monkeypatch):
    """The rig fits of a drive effect's grid stop once a second start ends at the best cost:
    fewer fits, the same minimum as fitting every start."""
    from idmbench.diagnose import engine, search

    pr = Problem(problem.preps)
    pr.smooth_creep = False
    rig = [j for j, p in enumerate(pr.preps) if p.setup == "piezo"]
    weights = [1.0 / float(np.sqrt(np.mean(r * r))) / np.sqrt(len(r))
               for r in (pr.residual(j, P0, EffectSet()) for j in range(len(pr.preps)))]
    calls = []
    real_fit = engine.fit

    def counted(*a, **k):
        calls.append(a[2])
        return real_fit(*a, **k)

    monkeypatch.setattr(engine, "fit", counted)
    cost, _, effect = engine._drive_effect_start(pr, P0, "creep", weights, rig, [])
    n_adaptive = len(calls)
    calls.clear()
    agree = search.RIG_AGREE
    monkeypatch.setattr(search, "RIG_AGREE", -1.0)  # never agree: every start fitted
    cost_all, _, _ = engine._drive_effect_start(pr, P0, "creep", weights, rig, [])
    assert len(calls) == len(search.grid_effects("creep")) + 1 > n_adaptive  # the grid and the neutral
    print("relative difference", cost / cost_all - 1)
    assert cost == pytest.approx(cost_all, rel=2 * agree)
    assert effect.params["rate"] > 0


def test_candidates_come_back_in_the_order_asked_whatever_the_dispatch(monkeypatch):
    from idmbench.diagnose import engine

    monkeypatch.setenv("IDMBENCH_WORKERS", "2")
    names = ["tilt", "creep", "creep_exponential", "hysteresis_bouc_wen", "stribeck"]
    assert sorted(names, key=engine._expected_cost)[:2] == ["creep_exponential", "hysteresis_bouc_wen"]
    assert [n for n, _ in engine._map_candidates(_echo, names)] == names


def _echo(name: str) -> tuple[str, int]:
    return name, len(name)


RIG_DRIVE_EFFECTS = [LIBRARY["hysteresis"](width=0.1), LIBRARY["creep"](rate=0.02), LIBRARY["amp_bandwidth"](cutoff_hz=3000.0),
                     LIBRARY["amp_slew_rate"](slew_v_per_s=4e5), LIBRARY["piezo_nonlinearity"](bow=0.04),
                     LIBRARY["hysteresis_bouc_wen"](alpha=0.3, beta=0.01, gamma=0.002),
                     LIBRARY["creep_exponential"](a1=0.02, tau1_s=0.03, a2=0.01, tau2_s=0.5)]


@pytest.mark.parametrize("effect", RIG_DRIVE_EFFECTS, ids=lambda e: e.name)
def test_rig_positions_are_linear_in_d(problem, effect):
    """What lets the rig fits solve d in closed form (fitting.fit's project_d)."""
    pr = Problem(problem.preps)
    pr.smooth_creep = False  # the screening's exact engine
    es = EffectSet((effect,))
    rig = [j for j, p in enumerate(pr.preps) if p.setup == "piezo"]
    assert fitting.rig_linear_in_d(pr, rig, es)
    for j in rig:
        x = pr.simulate(j, P0, es)
        x2 = pr.simulate(j, P0.with_(d=P0.d * 1.37, mu=0.5), es)
        assert np.max(np.abs(x2 / 1.37 - x)) <= 1e-13 * np.max(np.abs(x))
    idm = [j for j, p in enumerate(pr.preps) if p.setup == "idm"]
    assert not fitting.rig_linear_in_d(pr, rig + idm, es)  # the slider's stick-slip is not
    pr.smooth_creep = True
    assert not fitting.rig_linear_in_d(pr, rig, EffectSet((LIBRARY["creep"](rate=0.02),)))  # nor the general plant


def test_project_gain_is_the_least_squares_gain_within_bounds():
    rng = np.random.default_rng(5)
    sims = [rng.normal(size=300), rng.normal(size=200)]
    meas = [2.5 * sims[0] + 7.0, 2.5 * sims[1] - 3.0]  # a laser zero each: removed
    assert fitting.project_gain(meas, sims, [1.0, 3.0]) == pytest.approx(2.5, rel=1e-12)
    assert fitting.project_gain(meas, sims, [1.0, 3.0], hi=2.0) == 2.0
    assert fitting.project_gain(meas, [np.ones(300), np.ones(200)], [1.0, 1.0]) == 1.0  # flat: no gain


def test_projected_rig_fit_reaches_the_full_fits_minimum_with_fewer_evaluations(problem):
    pr = Problem(problem.preps)
    pr.smooth_creep = False
    rig = [j for j, p in enumerate(pr.preps) if p.setup == "piezo"]
    weights = [1.0 / float(np.sqrt(np.mean(r * r))) / np.sqrt(len(r))
               for r in (pr.residual(j, P0, EffectSet()) for j in range(len(pr.preps)))]
    start = P0.with_(d=P0.d * 1.3, k=P0.k * 0.9)
    effect = (LIBRARY["creep"](rate=0.005),)
    full = fit(pr, start, effect, ["k", "c", "d"], recs=rig, weights=weights, stderr=False)
    proj = fit(pr, start, effect, ["k", "c", "d"], recs=rig, weights=weights, stderr=False, project_d=True)
    wsse = [sum(float(np.sum((weights[j] * r) ** 2)) for j, r in zip(rig, f.resid)) for f in (full, proj)]
    assert wsse[1] <= wsse[0] * (1 + 1e-4)
    assert proj.params.d == pytest.approx(full.params.d, rel=1e-3)
    assert proj.nfev < full.nfev
    assert "d" in proj.free


def test_a_neutral_zero_in_log_space_starts_the_fit_at_the_neutral_cost(problem):
    """Viscous b = 0 (neutral, in log space): the fit starts where the cost is the neutral one,
    not at b's scale."""
    pr = Problem(problem.preps)
    weights = [1.0] * len(pr.preps)
    neutral = LIBRARY["viscous_friction"]()
    assert neutral.b_n_s_per_m == 0.0
    (free,) = fitting.effect_frees(neutral)
    at_start = neutral.with_params(b_n_s_per_m=free.value(0.0))
    assert 0.0 < at_start.b_n_s_per_m <= 1e-3 * neutral.SCALE["b_n_s_per_m"]
    from idmbench.diagnose import search

    c0 = search.cost(pr, P0, EffectSet((neutral,)), weights)
    assert search.cost(pr, P0, EffectSet((at_start,)), weights) == pytest.approx(c0, rel=1e-3)
    f = fit(pr, P0, (neutral,), ["mu"], weights=weights, max_nfev=10, stderr=False)
    assert sum(float(np.sum(r ** 2)) for r in f.resid) <= c0


VIBRATION = "[effects.floor_vibration]\namplitude_m = 2e-8\nfreq_hz = 47.0\n"


@pytest.mark.parametrize("vibration", [True, False], ids=["sensor-vibration", "clean"])
def test_the_clamped_rig_tells_a_sensor_vibration_from_a_yielding_contact_and_bounds_slider_effects(vibration):
    """engine._held_ratio and engine._rig_bound, which keep the pre-sliding fits (the slowest of
    all) out when the data show they cannot help: a vibration of the sensor moves the rig (slider
    clamped) at rest as much as the IDM's slider, and leaves on the rig an rms that no slider
    effect can remove (the bound holds for a slider effect fitted with k, c, d, mu); a clean
    bench's rig is still at rest and bounds nothing."""
    from idmbench.diagnose import engine

    keep = {"piezo-step-hold", "piezo-small-steps", "idm-fwd-45V-300Hz", "idm-fwd-60V-200Hz-d80"}
    plan = tuple(dataclasses.replace(e, spec=dataclasses.replace(e.spec, cycles=min(e.spec.cycles, 4)))
                 for e in PLAN if e.name in keep)
    recs = record_on_model(parse_profile("[plant]\nk = 1.05e7\nmu = 0.31\n" + (VIBRATION if vibration else "")), plan)
    pr = Problem(prepare_all(recs))
    params = P0.with_(k=1.05e7, mu=0.31)
    nominal = fitting.Fit(params, EffectSet(), [], [pr.residual(j, params, EffectSet()) for j in range(len(pr.preps))])
    floor = engine._floor(pr.preps)
    held, rig_held = engine._held_ratio(pr, nominal, floor), engine._held_ratio(pr, nominal, floor, "piezo")
    bound = engine._rig_bound(pr, params)
    weights = [1e9] * len(pr.preps)
    tilted = fit(pr, params, (LIBRARY["tilt"](angle_deg=0.1),), ["k", "c", "d", "mu"], weights=weights, stderr=False)
    assert tilted.rms >= bound * (1 - 1e-6)  # a lower bound for any slider effect
    assert nominal.rms >= bound * (1 - 1e-6)
    assert engine._rig_bound(pr, params, [("tilt", tilted), ("none", nominal)]) <= bound  # a fit's own rig share
    if vibration:
        assert rig_held > engine.SIGNIFICANT_RATIO and rig_held >= held, (held, rig_held)
        assert bound > engine.EXPLAINED_RATIO * floor, (bound, floor)
    else:
        assert rig_held < 1.3 and bound < 1.3 * floor, (rig_held, bound, floor)


def test_the_rig_bound_gives_up_rather_than_fit_every_start_of_many_rig_recordings():
    """engine._rig_bound fits the rig from every combination of the starts (2^n fits): with more
    rig recordings whose drive starts above 0 V than RIG_BOUND_CHOICES it shows no bound (0.0,
    the pre-sliding fits then run) without a single simulation, instead of 2^n fits."""
    from idmbench.diagnose import engine

    step = next(e for e in PLAN if e.name == "piezo-step-hold")
    plan = tuple(dataclasses.replace(step, name=f"piezo-step-{i}", spec=dataclasses.replace(step.spec, amp_v=60.0 + 5 * i))
                 for i in range(engine.RIG_BOUND_CHOICES + 1))
    pr = Problem(prepare_all(record_on_model(parse_profile("[plant]\nk = 1.05e7\n"), plan)))
    assert all(p.setup == "piezo" and p.v[0] != 0 for p in pr.preps)
    before = pr.simulations
    assert engine._rig_bound(pr, P0) == 0.0 and pr.simulations == before
    # one fewer: the bound is fitted (every combination of the starts)
    pr_few = Problem(pr.preps[:engine.RIG_BOUND_CHOICES])
    assert engine._rig_bound(pr_few, P0) > 0.0 and pr_few.simulations > 0
