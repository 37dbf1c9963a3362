"""DrivingConfig (driving/config.py): one validated config, its CLI options and its dict form."""
from __future__ import annotations

import math
from dataclasses import asdict, fields

import pytest

from interfuser_lite.driving.config import DrivingConfig
from interfuser_lite.driving.safe_distance import S_BAR_M
from interfuser_lite.driving.safety_lp import V_MAX_MPS


def test_defaults_are_the_papers_controller():
    d = DrivingConfig()
    assert d.controller == "lp" and d.lp_form == "paper" and d.lp_solver == "closed" and d.deadlock_timeouts
    assert d.lp_params().v_max == V_MAX_MPS and d.controller_config().s_bar_m == S_BAR_M
    assert not d.controller_config().curve_limit_lp and d.controller_config().curve_lat_acc_mps2 is None
    assert d.density_momentum == 0 and d.traffic_momentum == 0          # no temporal filters


@pytest.mark.parametrize("f", [0.5, 1.5, 2.0])
def test_the_safety_factor_scales_the_margin_and_the_speed_limit(f):
    d = DrivingConfig(safety_factor=f)
    assert d.controller_config().s_bar_m == pytest.approx(2.0 * f)      # s_bar = 2 f
    assert d.lp_params().v_max == pytest.approx(6.5 / f)                 # v_max = 6.5 / f


@pytest.mark.parametrize("options, message", [
    ({"threads": 0}, "--threads must be a whole number >= 1"),
    ({"threads": 1.5}, "--threads must be a whole number >= 1"),
    ({"safety_factor": math.inf}, "--safety-factor must be a finite number > 0"),
    ({"safety_factor": math.nan}, "--safety-factor must be a finite number > 0"),
    ({"safety_factor": 0.0}, "--safety-factor must be a finite number > 0"),
    ({"safety_factor": -1.0}, "--safety-factor must be a finite number > 0"),
    ({"safety_factor": "1"}, "--safety-factor must be a finite number > 0"),
    ({"controller": "pid"}, "--controller must be one of lp, reference, none, got 'pid'"),
    ({"lp_form": "other"}, "--lp-form must be one of paper, consistent"),
    ({"lp_solver": "gurobi"}, "--lp-solver must be one of closed, cvxpy"),
    ({"curve_lat_acc": 0.0}, "--curve-lat-acc must be a finite number > 0"),
    ({"curve_lat_acc": math.inf}, "--curve-lat-acc must be a finite number > 0"),
    ({"views_every": 0}, "views_every must be a whole number >= 1"),
    ({"deadlock_timeouts": "no"}, "deadlock_timeouts must be True or False"),
    ({"keep_records": 1}, "keep_records must be True or False"),
    ({"checkpoint": ""}, "--checkpoint must be a path string or None"),
    ({"density_momentum": 1.0}, "--density-momentum must be a number in [0, 1)"),
    ({"density_momentum": -0.1}, "--density-momentum must be a number in [0, 1)"),
    ({"density_momentum": math.nan}, "--density-momentum must be a number in [0, 1)"),
    ({"traffic_momentum": 1.5}, "--traffic-momentum must be a number in [0, 1)"),
    ({"traffic_momentum": "0.5"}, "--traffic-momentum must be a number in [0, 1)"),
])
def test_a_bad_value_is_one_error_naming_the_option_and_its_range(options, message):
    with pytest.raises(ValueError) as err:
        DrivingConfig(**options)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)
    assert "LPParams" not in str(err.value)     # no internal names


def test_an_unknown_option_names_the_valid_ones():
    with pytest.raises(ValueError) as err:
        DrivingConfig.from_options({"saftey_factor": 1.0})
    text = str(err.value)
    assert "unknown driving option 'saftey_factor'" in text and "did you mean 'safety_factor'?" in text
    assert all(f.name in text for f in fields(DrivingConfig))


def test_the_dict_form_round_trips():
    d = DrivingConfig(controller="reference", safety_factor=1.25, curve_lat_acc=2.0, checkpoint="runs/x.pt")
    assert DrivingConfig.from_options(asdict(d)) == d
    assert DrivingConfig.from_options({}) == DrivingConfig()


def test_frozen():
    with pytest.raises(AttributeError):
        DrivingConfig().controller = "none"
