"""Other forms of the library's drive effects: Bouc-Wen hysteresis, exponential and
direction-dependent creep. Each operator against an independent integration of its equation."""

import math

import numpy as np
import pytest

from idmbench.model.constants import DT_S
from idmbench.model.effects import (LIBRARY, BoucWenHysteresis, CreepAsymmetric, CreepExponential,
                                    effects_from_dict, physics_of)

V = np.concatenate([np.linspace(0, 100, 500), np.linspace(100, 20, 400), np.linspace(20, 80, 300),
                    np.zeros(10), np.full(10, 100.0), np.linspace(100, 0, 77)])


def _bouc_wen_euler(v, a, b, g, dv_max=1e-3):
    h, prev, out = 0.0, 0.0, []
    for x in v:
        n = max(1, int(abs(x - prev) / dv_max))
        dv = (x - prev) / n
        for _ in range(n):
            h += a * dv - b * abs(dv) * h - g * dv * abs(h)
        prev = x
        out.append(x - h)
    return np.array(out)


@pytest.mark.parametrize("a, b, g", [(0.35, 0.0075, 0.0025), (0.2, 0.002, -0.0015), (0.5, 0.03, 0.02)])
def test_bouc_wen_operator_is_the_exact_solution_of_its_equation(a, b, g):
    out = BoucWenHysteresis(alpha=a, beta=b, gamma=g).operator()(V)
    assert np.max(np.abs(out - _bouc_wen_euler(V, a, b, g))) < 2e-3 * a * 100 / 35  # Euler's own error


def test_bouc_wen_is_chunking_invariant_and_a_loop():
    op = BoucWenHysteresis(alpha=0.35, beta=0.0075, gamma=0.0025).operator()
    whole = op(V)
    op.reset()
    assert np.array_equal(np.concatenate([op(V[:333]), op(V[333:])]), whole)
    up, down = whole[250], whole[500 + 150 + 1]  # 50 V rising, ~60 V falling: branches differ
    assert down - up > 5.0


def test_exponential_creep_step_response():
    e = CreepExponential(a1=0.01, tau1_s=0.005, a2=0.02, tau2_s=0.1).operator()(np.full(4001, 100.0))
    t = np.arange(4001) * DT_S
    want = 100 * (1 + 0.01 * -np.expm1(-t / 0.005) + 0.02 * -np.expm1(-t / 0.1))
    assert np.max(np.abs(e - want)) < 100 * 0.03 * DT_S / 0.005  # one tick of lag at most


def test_asymmetric_creep_differs_after_rising_and_falling_voltage():
    op = CreepAsymmetric(a_rise=0.02, tau_rise_s=0.01, a_fall=0.08, tau_fall_s=0.05).operator()
    out = op(np.r_[np.full(4000, 100.0), np.zeros(8000)])
    assert out[3999] == pytest.approx(102.0, abs=1e-3)  # 2 % after the rise
    assert out[-1] == pytest.approx(2.0 - 8.0, abs=0.01)  # the fall's 8 % on top of the rise's 2 %
    assert out[4000 + int(0.05 / DT_S)] == pytest.approx(2.0 - 8.0 * (1 - math.exp(-1)), abs=0.02)


def test_forms_are_library_members_of_one_physics_and_profiles_take_them():
    for name, family in (("hysteresis_bouc_wen", "hysteresis"), ("creep_exponential", "creep"),
                         ("creep_asymmetric", "creep"), ("tilt", "tilt")):
        assert name in LIBRARY and physics_of(name) == family
    es = effects_from_dict({"hysteresis_bouc_wen": {"alpha": 0.3, "beta": 0.01}, "creep_asymmetric": {"a_fall": 0.07}})
    assert [e.name for e in es] == ["hysteresis_bouc_wen", "creep_asymmetric"]
