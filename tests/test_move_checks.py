"""The checks and rules the 1-D and planar closed-loop moves share: one refusal text, one gain rule.

The planar goto and controller reuse the 1-D code for these (idmbench/experiment/goto.py,
idmbench/control/controller.py); these tests hold both stages to the same one-line messages so
that neither drifts from the other. Fast: nothing is simulated.
"""

from __future__ import annotations

import re

import pytest

from idmbench.control.controller import GAIN_LIMITS, SHORT_STEP_FRACTION, MoveConfig, adapted_gain
from idmbench.control.planar_controller import PlanarMoveConfig
from idmbench.errors import ConfigError
from idmbench.experiment.goto import GotoRequest
from idmbench.experiment.planar_goto import PlanarGotoRequest
from idmbench.model.profile import parse_profile

PLANAR = parse_profile('[stage]\nkind = "planar"\n')

BAD_OPTIONS = [
    ({"tol_m": 1e-9}, "--tol 1 nm is below one laser count (4.944 nm at N = 128); nothing moved"),
    ({"dwell_s": -0.5}, "--dwell -0.5 s must be >= 0"),
    ({"hold_s": float("nan")}, "--hold nan s must be >= 0"),
    ({"timeout_s": 0.0}, "--timeout 0 s must be in (0, 3600] s"),
    ({"timeout_s": 4000.0}, "--timeout 4000 s must be in (0, 3600] s"),
    ({"max_amp_v": 150.0}, "--max-amp 150 V outside (0, 100] V"),
    ({"freq_hz": 30000.0}, "--freq: "),
]


def goto_1d(**kw):
    return GotoRequest.from_options(targets_m=[10e-6], **kw)


def goto_planar(**kw):
    return PlanarGotoRequest.from_options(target=(10e-6, 0.0, 0.0), profile=PLANAR, **kw)


@pytest.mark.parametrize("make", [goto_1d, goto_planar], ids=["1-D", "planar"])
@pytest.mark.parametrize("options, text", BAD_OPTIONS)
def test_both_stages_refuse_a_bad_window_time_or_limit_with_the_same_line(make, options, text):
    with pytest.raises(ConfigError) as err:
        make(**options)
    assert str(err.value).startswith(text) and "\n" not in str(err.value)


@pytest.mark.parametrize("make", [goto_1d, goto_planar], ids=["1-D", "planar"])
def test_good_options_pass_on_both_stages(make):
    req = make(tol_m=10e-9, dwell_s=0.0, hold_s=0.1, timeout_s=3600.0, max_amp_v=100.0)
    assert req.timeout_s == 3600.0 and req.max_amp_v == 100.0


BAD_TICKS = [
    ({"dwell_ticks": -1}, "dwell_ticks must be >= 0"),
    ({"settle_ticks": -3}, "settle_ticks must be >= 0"),
    ({"timeout_ticks": 0}, "timeout and average_ticks must be >= 1 tick, period_ticks >= 8"),
    ({"average_ticks": 0}, "timeout and average_ticks must be >= 1 tick, period_ticks >= 8"),
    ({"period_ticks": 7}, "timeout and average_ticks must be >= 1 tick, period_ticks >= 8"),
    ({"max_code": 0}, "max_code 0 outside 1..255"),
    ({"max_code": 256}, "max_code 256 outside 1..255"),
]


def config_1d(**kw):
    return MoveConfig(**{"target_counts": 100.0, "tol_counts": 2.0, "dwell_ticks": 400, "timeout_ticks": 40_000,
                         **kw})


def config_planar(**kw):
    return PlanarMoveConfig(**{"target": (10e-6, 0.0, 0.0), "tol_m": 10e-9, "tol_rad": 2e-6, "dwell_ticks": 400,
                               "timeout_ticks": 40_000, "geometry": PLANAR.planar_laser, **kw})


@pytest.mark.parametrize("make", [config_1d, config_planar], ids=["1-D", "planar"])
@pytest.mark.parametrize("fields, text", BAD_TICKS)
def test_both_controllers_refuse_the_same_bad_ticks_and_codes(make, fields, text):
    make().validate()  # the base config is good
    with pytest.raises(ValueError, match=f"^{re.escape(text)}$"):
        make(**fields).validate()


def test_adapted_gain_halves_after_a_short_step_and_follows_a_good_one():
    lo, hi = GAIN_LIMITS
    assert adapted_gain(1.0, SHORT_STEP_FRACTION / 2) == 0.5  # fell short: halved
    assert adapted_gain(1.0, -1.0) == 0.5  # the wrong way: halved
    assert adapted_gain(lo, 0.0) == lo  # never below the limit
    assert adapted_gain(1.0, 0.6) == pytest.approx(0.8)  # halfway to the measured 0.6
    assert adapted_gain(1.0, 0.6, weight=1.0) == pytest.approx(0.6)  # all the way (the 1-D shaped steps)
    assert adapted_gain(3.0, 10.0) == hi  # never above the limit
