"""The paper's desired-speed LP (safety_lp.py): closed form against cvxpy, and its properties."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from interfuser_lite.driving.safety_lp import (
    V_MAX_MPS,
    LPParams,
    build_cvxpy,
    closed_form_batch,
    desired_speed,
    violations,
)


def random_instances(n: int, seed: int) -> np.ndarray:
    """(n, 3) [v0, s1, s2]: speeds up to 8 m/s (above v_max too), distances including exact zeros."""
    rng = np.random.default_rng(seed)
    v0 = rng.uniform(0.0, 8.0, n)
    s1 = rng.uniform(0.0, 12.0, n) * (rng.random(n) > 0.1)
    s2 = rng.uniform(0.0, 20.0, n) * (rng.random(n) > 0.1)
    v0[: n // 20] = 0.0  # standing still
    return np.column_stack([v0, s1, s2])


@pytest.mark.parametrize("form, n", [("paper", 500), ("consistent", 150)])
def test_closed_form_agrees_with_cvxpy(form, n):
    inst = random_instances(n, seed=0 if form == "paper" else 1)
    infeasible = 0
    for v0, s1, s2 in inst:
        a = desired_speed(v0, s1, s2, form=form)
        b = desired_speed(v0, s1, s2, solver="cvxpy", form=form, cvxpy_solver="CLARABEL")
        assert a.feasible == b.feasible, (v0, s1, s2, a, b)
        infeasible += not a.feasible
        if a.feasible:
            assert abs(a.v1 - b.v1) <= 1e-6, (v0, s1, s2, a, b)
        else:
            assert a.v1 == 0.0 == b.v1
    assert 0.1 * n < infeasible < 0.9 * n  # both kinds really were tested


def test_cvxpy_problem_is_built_once_and_dpp():
    p1 = build_cvxpy(LPParams(), "paper")
    p2 = build_cvxpy(LPParams(), "paper")
    assert p1 is p2 and p1[0].is_dpp()


def test_batch_matches_scalar():
    inst = random_instances(300, seed=3)
    v1, feas = closed_form_batch(inst[:, 0], inst[:, 1], inst[:, 2])
    for (v0, s1, s2), v, f in zip(inst, v1, feas):
        r = desired_speed(v0, s1, s2)
        assert r.feasible == f and r.v1 == pytest.approx(v, abs=1e-12)


finite = dict(allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(
    v0=st.floats(0.0, 10.0, **finite), s1=st.floats(0.0, 30.0, **finite), s2=st.floats(0.0, 40.0, **finite),
    f=st.floats(0.5, 2.0, **finite), form=st.sampled_from(["paper", "consistent"]),
)
def test_answer_satisfies_every_constraint_and_is_maximal(v0, s1, s2, f, form):
    params = LPParams(v_max=V_MAX_MPS / f)   # a safety factor's speed limit (driving.config.DrivingConfig)
    r = desired_speed(v0, s1, s2, params, form=form)
    if r.feasible:
        assert (violations(v0, r.v1, r.v2, s1, s2, params, form) <= 1e-9).all()
        # No larger v1 admits any v2 (check a fine grid of v2).
        v2 = np.linspace(0.0, params.v_max, 2001)
        worse = [violations(v0, r.v1 + 1e-3, x, s1, s2, params, form).max() for x in v2]
        assert min(worse) > 0
    else:
        assert r.v1 == 0.0
        # No (v1, v2) on a grid is feasible.
        g = np.linspace(0.0, params.v_max, 101)
        assert all(violations(v0, a, b, s1, s2, params, form).max() > 1e-9 for a in g[::5] for b in g[::5])


def test_paper_cases_by_hand():
    # Free road, standing: the speed change per step is a_max / T = 2 m/s.
    assert desired_speed(0.0, 100.0, 100.0).v1 == pytest.approx(2.0)
    # Free road at speed: v_max caps it.
    assert desired_speed(6.0, 100.0, 100.0).v1 == pytest.approx(6.5)
    # Blocked, standing: stay.
    r = desired_speed(0.0, 0.0, 0.0)
    assert r.feasible and r.v1 == 0.0
    # Too fast to keep within s1: (v0 + v1) T <= s1 needs v1 <= -4 < 0 -> infeasible -> brake.
    r = desired_speed(6.0, 1.0, 5.0)
    assert not r.feasible and r.v1 == 0.0
    # s2 binds: v0 + 2 v1 + v2 <= s2 / T with v2 >= v1 - 2 -> v1 <= (s2/T - v0 + 2) / 3.
    assert desired_speed(3.0, 100.0, 6.0).v1 == pytest.approx((12.0 - 3.0 + 2.0) / 3.0)
    # Consistent form: the speed may change by a_max T = 0.5 m/s per step.
    assert desired_speed(0.0, 100.0, 100.0, form="consistent").v1 == pytest.approx(0.5)


def test_bad_input():
    with pytest.raises(ValueError, match="v_max > 0"):
        LPParams(v_max=0.0)
    with pytest.raises(ValueError, match="solver"):
        desired_speed(1.0, 2.0, 3.0, solver="gurobi")
    with pytest.raises(ValueError, match="form"):
        desired_speed(1.0, 2.0, 3.0, form="other")
    with pytest.raises(ValueError, match="finite"):
        desired_speed(float("nan"), 2.0, 3.0)
