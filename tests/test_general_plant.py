"""The general plant (idmbench.model.general_plant): agreement with the exact engine where the law
is Coulomb, with the independent foreign simulator on its own forms (Stribeck curve, saturating
cable with a Dahl element, second-order amplifier, continuous slew limit), and what the
pre-sliding laws add."""

import numpy as np
import pytest

import foreign_sim as fs
from idmbench.model.effects import (AmpSecondOrder, AmpSlewContinuous, CableSaturating, EffectSet, FrictionDahl,
                                    StribeckGaussian, Tilt)
from idmbench.model.general_plant import (AmplifierLaw, ForceTerm, FrictionLaw, GeneralPlant, PiezoLaw,
                                          simulate_general)
from idmbench.model.params import PlantParams
from idmbench.model.plant import Plant, SliderForces, simulate

FS = 20000


def saw(cycles=20, f=300, amp=100.0, duty=0.95):
    n = cycles * FS // f
    ph = (np.arange(n) * f % FS) / FS
    v = np.where(ph < duty, amp * ph / duty, amp * (1 - ph) / (1 - duty))
    return np.round(v / 100 * 255) * 100 / 255


def test_coulomb_agrees_with_the_exact_engine():
    p = PlantParams()
    for duty in (0.95, 0.05):
        v = saw(duty=duty)
        xe = simulate(p, v, substeps=16)
        assert abs(xe[-1]) > 15e-6  # it travels
        assert np.max(np.abs(simulate_general(p, v) - xe)) < 0.05e-9
    # every force of SliderForces, static above kinetic per direction
    fo = SliderForces(mu_k_pos=0.31, mu_k_neg=0.29, mu_s_pos=0.36, mu_s_neg=0.33, f_ext_n=-0.02,
                      viscous_n_s_per_m=20.0, cable_n_per_m=1000.0, cable_x0_m=1e-5)
    v = saw(duty=0.05)
    assert np.max(np.abs(simulate_general(p, v, forces=fo) - simulate(p, v, forces=fo, substeps=16))) < 0.05e-9
    # the same forces as terms, and the rig
    terms = [ForceTerm("const", -0.02), ForceTerm("v", -20.0), ForceTerm("x", -1000.0, x0_m=1e-5)]
    assert np.max(np.abs(simulate_general(p, v, terms=terms) - simulate(p, v, forces=SliderForces(
        f_ext_n=-0.02, viscous_n_s_per_m=20.0, cable_n_per_m=1000.0, cable_x0_m=1e-5), substeps=16))) < 0.05e-9
    assert np.max(np.abs(simulate_general(p, v, setup="piezo") - simulate(p, v, setup="piezo"))) < 1e-12


@pytest.mark.parametrize("effect, over, kw", [
    ("stribeck_exp", {}, {"friction": FrictionLaw("stribeck_gauss", mu_s=0.39, v_s_m_s=1e-3)}),
    ("cable", {"hyst_N": 0.02}, {"terms": [ForceTerm("tanh_x", -0.1, 30e-6), ForceTerm("dahl", 0.02, 2e4)]}),
    ("amp_2nd_order", {}, {"amplifier": AmplifierLaw(2, 3000.0, 0.7)}),
    ("slew", {}, {"amplifier": AmplifierLaw(slew_v_per_s=5e5)}),
    # the foreign d (Va + a2 Va^2 / 100 V) / (1 + a2) is the chord bent by -a2 / (4 (1 + a2)) at 50 V
    ("poly_nonlinearity", {"a2": 0.19}, {"piezo": PiezoLaw(bow=-0.19 / (4 * 1.19))}),
    ("dahl_presliding", {"sigma0": 2e6, "n": 2.0}, {"friction": FrictionLaw("dahl", sigma0_n_per_m=2e6, dahl_exponent=2.0)}),
    # the foreign LuGre's Fs = 1.25 Fc is our breakaway mu_s = 1.25 mu
    ("lugre_presliding", {"sigma0": 3e6, "sigma1": 300.0, "fs_ratio": 1.25, "v_s": 1e-3},
     {"friction": FrictionLaw("lugre", mu_s=1.25 * 0.3, sigma0_n_per_m=3e6, sigma1_n_s_per_m=300.0, v_s_m_s=1e-3)}),
    # the foreign l = gain d (Va - h): the same loop on the amplifier output, d the bench's gain d
    ("bouc_wen", {"alpha": 0.35, "beta": 0.0075, "gamma": 0.0025},
     {"piezo": PiezoLaw(bw_alpha=0.35, bw_beta=0.0075, bw_gamma=0.0025)}),
], ids=["stribeck_gauss", "cable_tanh_dahl", "amp_2nd_order", "slew", "piezo_quadratic", "dahl_exponent", "lugre",
        "bouc_wen_output"])
def test_forms_agree_with_the_independent_foreign_simulator(effect, over, kw):
    bench = fs.ForeignBench(effects={effect: over})
    # the Bouc-Wen bench's d is d x the gain that keeps its 100 V stroke (the quadratic's chord is d)
    params = PlantParams(d=float(fs._param_vector(bench, "idm")[fs.P_D])) if effect == "bouc_wen" else PlantParams()
    shows = 0.0
    for setup, duty in (("idm", 0.95), ("idm", 0.05), ("piezo", 0.5)):
        codes = fs.drive_codes("sawtooth", 100, 300, duty, 15)
        xf = fs.simulate(bench, setup, codes)["x"]
        xg = simulate_general(params, codes * 100.0 / 255.0, setup=setup, **kw)
        assert np.max(np.abs(xf - xg)) < 0.05e-9, (setup, duty)
        nominal = simulate_general(PlantParams(), codes * 100.0 / 255.0, setup=setup)
        shows = max(shows, float(np.sqrt(np.mean((xg - nominal) ** 2))))
    assert shows > 10e-9  # and the form matters at this size


def test_stribeck_curve_limits():
    p = PlantParams(mu=0.3)
    v = saw()
    # a Stribeck velocity far above every slip speed: kinetic = static
    x = simulate_general(p, v, friction=FrictionLaw("stribeck_exp", mu_s=0.36, v_s_m_s=1e3))
    assert np.max(np.abs(x - simulate(p.with_(mu=0.36), v, substeps=16))) < 0.1e-9
    # far below: the static/kinetic split of the exact engine
    # far below: the static/kinetic split of the exact engine (a breakaway that starts at
    # v = 0 with mu_s stays below v_s for a while: a few nm over 20 um)
    xe = simulate(p, v, forces=SliderForces(mu_s_pos=0.36, mu_s_neg=0.36), substeps=16)
    gaps = [np.max(np.abs(simulate_general(p, v, friction=FrictionLaw("stribeck_gauss", mu_s=0.36, v_s_m_s=vs)) - xe))
            for vs in (1e-6, 1e-9)]
    assert gaps[1] < 5e-9 and gaps[1] < gaps[0]
    # in between the steps lie between the two
    xs = simulate_general(p, v, friction=FrictionLaw("stribeck_gauss", mu_s=0.36, v_s_m_s=1e-3))
    assert simulate(p.with_(mu=0.36), v)[-1] < xs[-1] < xe[-1]


def test_presliding_friction_yields_before_it_slips():
    p = PlantParams()
    push = [ForceTerm("const", 0.5)]  # below breakaway (mu N = 0.88 N), no drive
    assert np.all(simulate_general(p, np.zeros(4000), terms=push) == 0.0)  # Coulomb: stuck, not a picometre
    moved = {}
    for s0 in (1e6, 4e6):
        # LuGre with well-damped bristles settles at a deflection of the order of F / sigma0
        law = FrictionLaw("lugre", sigma0_n_per_m=s0, sigma1_n_s_per_m=4 * np.sqrt(s0 * p.M))
        x = simulate_general(p, np.zeros(4000), friction=law, terms=push)
        x64 = simulate_general(p, np.zeros(4000), friction=law, terms=push, substeps=64)
        assert np.max(np.abs(x - x64)) < 1e-6 * abs(x[-1])  # converged in the step
        assert 1.0 < x[-1] * s0 / 0.5 < 2.0 and abs(x[-1] - x[-2]) < 1e-15
        moved[s0] = x[-1]
    assert moved[1e6] / moved[4e6] == pytest.approx(4.0, rel=1e-6)  # pre-sliding scales as 1 / sigma0
    # Dahl (no bristle damping) creeps on under the bias while the contact still rings: the
    # model's known drift, more than the elastic F / sigma0 and bounded
    x = simulate_general(p, np.zeros(4000), friction=FrictionLaw("dahl", sigma0_n_per_m=1e6), terms=push)
    assert 2 * 0.5 / 1e6 < x[-1] < 50 * 0.5 / 1e6
    # stiff bristles approach Coulomb's steps
    v = saw(cycles=10)
    xc = simulate(p, v)
    gap = [abs(simulate_general(p, v, friction=FrictionLaw("lugre", sigma0_n_per_m=s0, sigma1_n_s_per_m=300.0))[-1]
               - xc[-1]) for s0 in (3e6, 1e8)]
    assert gap[1] < 0.1 * gap[0] and gap[1] < 0.02 * abs(xc[-1])


def test_runs_chunk_invariant_and_reset():
    p = PlantParams()
    v = saw(cycles=6)
    kw = dict(friction=FrictionLaw("stribeck_exp", mu_s=0.36), amplifier=AmplifierLaw(slew_v_per_s=4e5),
              terms=[ForceTerm("tanh_x", -0.05, 2e-5), ForceTerm("dahl", 0.01, 1e4), ForceTerm("sin_t", 0.01, 50.0)])
    g = GeneralPlant(p, **kw)
    whole = g.run(v)
    g.reset()
    parts = np.concatenate([g.run(v[:333]), g.run(v[333:])])
    assert np.array_equal(whole, parts)
    assert g.state["tick"] == len(v) and g.switch_count > 0


def test_terms_act_as_documented():
    p = PlantParams()
    v = saw(cycles=10)
    x0 = simulate_general(p, v)
    # a force proportional to the drive, pushing forward: more forward travel
    assert simulate_general(p, v, terms=[ForceTerm("drive", 0.002)])[-1] > x0[-1] + 1e-7
    # friction modulated along the guide: the steps change
    assert abs(simulate_general(p, v, terms=[ForceTerm("mu_sin_x", 0.1, 100e-6)])[-1] - x0[-1]) > 5e-8
    # a floor vibration force, no drive: the free slider... stays stuck below breakaway
    assert np.all(simulate_general(p, np.zeros(200), terms=[ForceTerm("sin_t", 0.1, 100.0)]) == 0.0)


def test_bad_input_is_refused():
    p = PlantParams()
    with pytest.raises(ValueError, match="kind"):
        FrictionLaw("viscous")
    with pytest.raises(ValueError, match="sigma0"):
        FrictionLaw("lugre")
    with pytest.raises(ValueError, match="kind"):
        ForceTerm("x_cubed", 1.0)
    with pytest.raises(ValueError, match="scale"):
        ForceTerm("tanh_x", 1.0)
    with pytest.raises(ValueError, match="slew"):
        AmplifierLaw(2, 3000.0, 0.7, slew_v_per_s=1e5)
    with pytest.raises(ValueError, match="mu_s"):
        GeneralPlant(p, friction=FrictionLaw(mu_s=0.1))
    with pytest.raises(ValueError, match="bw_alpha"):
        PiezoLaw(bw_alpha=1.2)
    with pytest.raises(ValueError, match="first-order amplifier"):
        GeneralPlant(p, piezo=PiezoLaw(bw_alpha=0.3, bw_beta=0.01), amplifier=AmplifierLaw(2, 3000.0, 0.7))
    with pytest.raises(ValueError, match="finite"):
        GeneralPlant(p).run(np.array([0.0, np.nan]))


def test_effects_choose_the_plant_they_need():
    p = PlantParams()
    assert isinstance(EffectSet((Tilt(angle_deg=0.3),)).make_plant(p, "idm", fs_hz=FS), Plant)
    for e in (StribeckGaussian(0.2, 1e-3), FrictionDahl(1e6), CableSaturating(2000.0, 1e-5, 0.1),
              AmpSecondOrder(3000.0, 0.7), AmpSlewContinuous(5e5)):
        plant = (Tilt(angle_deg=0.3) + e).make_plant(p, "idm", fs_hz=FS)
        assert isinstance(plant, GeneralPlant)
    # a saturating cable with a very high saturation force is the linear cable spring
    v = saw(duty=0.05)
    lin = EffectSet((fs_cable := __import__("idmbench.model.effects", fromlist=["CableSpring"]).CableSpring(2000.0, 1e-5),))
    xl = lin.make_plant(p, "idm", fs_hz=FS, substeps=16).run(v)
    xs = EffectSet((CableSaturating(2000.0, 1e-5, 100.0),)).make_plant(p, "idm", fs_hz=FS).run(v)
    assert fs_cable.k_n_per_m == 2000.0 and np.max(np.abs(xl - xs)) < 0.2e-9
    with pytest.raises(ValueError, match="cannot act together"):
        AmpSecondOrder() + AmpSlewContinuous()


def test_creep_enters_as_a_continuous_extension():
    # a creep that differs between rising and falling voltage drifts without bound under a
    # sawtooth (here ~ -100 V equivalent): held per tick, its steps shake the piezo damper
    # each tick and the slider's steps drift from the foreign simulator's (continuous) ones
    from idmbench.model.effects import CreepAsymmetric

    c = {"a_up": 0.006, "tau_up_s": 0.03, "a_down": 0.022, "tau_down_s": 0.03}
    codes = np.concatenate([fs.drive_codes("sawtooth", 100, 600, 0.95, 40), fs.drive_codes("sawtooth", 100, 600, 0.05, 40)])
    v = codes * 100.0 / 255.0
    xf = fs.simulate(fs.ForeignBench(effects={"asym_creep": c}), "idm", codes)["x"]
    effects = EffectSet((CreepAsymmetric(c["a_up"], c["tau_up_s"], c["a_down"], c["tau_down_s"]),))
    plant = effects.make_plant(PlantParams(), "idm", fs_hz=FS)
    assert isinstance(plant, GeneralPlant)
    x = effects.drive_and_run(plant, effects.drive_operator(), v)
    assert np.max(np.abs(x - xf)) < 0.3e-9  # (8 RK4 steps per tick in the fits: 0.15 nm here)
    held = simulate(PlantParams(), effects.drive_operator()(v), substeps=16)  # the creep held per tick
    assert np.max(np.abs(held - xf)) > 5e-9
    # chunked runs continue the extension exactly
    plant.reset()
    op = effects.drive_operator()
    parts = np.concatenate([effects.drive_and_run(plant, op, v[:1000]), effects.drive_and_run(plant, op, v[1000:])])
    assert np.array_equal(parts, x)
