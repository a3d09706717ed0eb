"""Choosing the base stop pose η jointly with the grasp (docs/f3.md §2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grasp.stance import (
    BaseGeometry,
    PerStance,
    TableTop,
    pool_from_grasps,
    prepare_stances,
    stance_candidates,
)
from hardware.katana.reach import KatanaReach, KatanaStanceReach

TABLE = TableTop((0.0, 0.0), (0.8, 0.8), 0.0, 0.35)
TARGET = (0.0, 0.28)


@pytest.fixture(scope="module")
def pool(box_model):
    from grasp.planner import plan

    _, model = box_model
    result = plan(model, table=TABLE.height, top=200)
    assert result.grasps, result.reason
    return pool_from_grasps(result.grasps)


@pytest.fixture(scope="module")
def search(pool):
    return prepare_stances(*pool, TABLE, TARGET, KatanaStanceReach(),
                           model_covariance=np.eye(3) * 0.002**2)


def _predict(scale: float):
    """A covariance growing with the drive length: σ = scale · distance (m, m, rad)."""
    def predict(start, goal):
        d = math.hypot(goal[0] - start[0], goal[1] - start[1])
        return np.diag([1e-6 + (scale * d) ** 2] * 2 + [1e-6 + (scale * d) ** 2])
    return predict


def test_candidates_keep_clear_of_the_table_and_within_the_arm_reach():
    geometry = BaseGeometry()
    etas = stance_candidates(TABLE, TARGET, geometry)
    assert len(etas) > 10
    assert (TABLE.distance(etas[:, :2]) >= geometry.radius + geometry.clearance - 1e-9).all()
    c, s = np.cos(etas[:, 2]), np.sin(etas[:, 2])
    arm = etas[:, :2] + geometry.base_from_arm[0, 3] * np.column_stack([c, s])
    r = np.linalg.norm(arm - TARGET, axis=1)
    assert ((r >= geometry.reach_min) & (r <= geometry.reach_max)).all()
    # every candidate faces the table within the heading offsets
    towards = np.column_stack([c, s])
    inward = -np.sign(etas[:, :2]) * (np.abs(etas[:, :2]) > 0.4)
    assert (np.einsum("ij,ij->i", towards, inward) > 0.5).all()
    blocked = stance_candidates(TABLE, TARGET, geometry, free=lambda e: e[:, 0] < 0.0)
    assert len(blocked) < len(etas) and (blocked[:, 0] < 0).all()


def test_the_choice_is_the_minimum_over_grasps_and_stop_poses(search, pool):
    predict = _predict(0.005)
    start = np.array([0.5, 1.8, -1.0])
    choice = search.choose(start, predict, runner_ups=3)
    assert choice.best is not None, choice.reason
    ranked = [choice.best, *choice.runner_ups]
    assert [o.score for o in ranked] == sorted(o.score for o in ranked)
    assert len({tuple(o.stance.eta) for o in ranked}) == len(ranked)
    # the same search one stance at a time through the planner's reach-term protocol
    slow = prepare_stances(*pool, TABLE, TARGET, PerStance(KatanaReach.at_stance),
                           model_covariance=np.eye(3) * 0.002**2).choose(start, predict, 3)
    assert slow.best.score == pytest.approx(choice.best.score, rel=1e-12)
    np.testing.assert_array_equal(slow.best.stance.eta, choice.best.stance.eta)
    # its covariance is the predictor's at that stop pose
    np.testing.assert_allclose(choice.best.stance.base_covariance,
                               predict(start, choice.best.stance.eta))
    f1f2 = pool[1][choice.best.grasp]
    assert choice.best.score == pytest.approx(f1f2 + choice.best.f3)


def test_a_fixed_base_scores_f3_zero_and_a_longer_drive_costs_more(search, pool):
    exact = prepare_stances(*pool, TABLE, TARGET, KatanaStanceReach())  # model known exactly
    zero = exact.choose(np.array([0.0, 1.5, 0.0]), lambda s, g: np.zeros((3, 3)))
    assert zero.best is not None and zero.best.f3 == 0.0
    assert zero.best.score == pytest.approx(pool[1].min())
    near = search.choose(np.array([0.0, 1.0, -1.57]), _predict(0.01))
    far = search.choose(np.array([0.0, 2.5, -1.57]), _predict(0.01))
    assert near.best is not None and far.best is not None
    assert near.best.f3 < far.best.f3


def test_a_fallback_names_the_least_bad_stop_pose_when_none_is_safe(search):
    from hardware.katana.reach import F3Options

    far = np.array([0.0, 4.0, -1.57])
    strict = search.choose(far, _predict(0.03))  # 2σ ≈ 20 cm at the table
    assert strict.best is None and not strict.fallback
    lenient = KatanaStanceReach(options=F3Options(max_failed=0.75))
    loose = search.choose(far, _predict(0.03), fallback=lenient)
    assert loose.best is not None and loose.fallback and loose.best.f3 < math.inf
    near = search.choose(np.array([0.0, 1.0, -1.57]), _predict(0.005), fallback=lenient)
    assert near.best is not None and not near.fallback  # the strict choice stands


def test_an_unreachable_object_gets_a_reason(pool):
    big = TableTop((0.0, 0.0), (3.0, 3.0), 0.0, 0.35)
    search = prepare_stances(*pool, big, (0.0, 0.0), KatanaStanceReach())
    choice = search.choose(np.zeros(3) + [3.0, 0.0, 0.0], _predict(0.01))
    assert choice.best is None and "no stop pose" in choice.reason
    with pytest.raises(ValueError, match="start"):
        search.choose(np.array([np.nan, 0, 0]), _predict(0.01))
    with pytest.raises(ValueError, match="table size"):
        TableTop((0.0, 0.0), (0.0, 1.0))


def test_the_benchmark_refuses_bad_arguments_in_one_line():
    import subprocess
    import sys

    for args in (["correct", "--views", "7"], ["stance", "--start-sigma", "x"]):
        out = subprocess.run([sys.executable, "-m", "hardware.katana.f3_bench", *args],
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 2
        assert len(out.stderr.strip().splitlines()) == 1, out.stderr
