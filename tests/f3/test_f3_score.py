"""F3 = S_q(E_r) with constructed cases whose outcome is known exactly (docs/f3.md §1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grasp.uncertainty import (
    Stance,
    check_covariance,
    hand_error_covariance,
    hand_error_jacobian,
    planar_pose,
    sigma_offsets,
    to_approach_plane,
    true_grasps_in_arm,
)
from hardware.katana.kinematics import forward, forward_batch, jacobian
from hardware.katana.reach import F3Options, KatanaReach, joint_corrections


def _horizontal(e1: float, e2: float, q1: float = 0.0) -> np.ndarray:
    """Joints whose hand approaches horizontally: upper arm at e1, forearm at e2 (rad)."""
    return np.array([q1, e1, e2 - e1, e2, 0.0])


def _stance(eta=(0.0, 0.0, 0.0), base=None, model=None, mount=None) -> Stance:
    return Stance(np.array(eta, float), np.eye(4) if mount is None else mount,
                  np.zeros((3, 3)) if base is None else base,
                  np.zeros((3, 3)) if model is None else model)


def _in_map(stance: Stance, q: np.ndarray) -> np.ndarray:
    return stance.map_from_arm @ forward_batch(np.atleast_2d(q))


def test_zero_covariance_gives_exactly_the_fixed_base_value(mount):
    stance = _stance((0.3, -0.2, 0.7), mount=mount)
    rng = np.random.default_rng(3)
    q = rng.uniform([-2.5, 0.0, -2.0, -1.8, -2.5], [2.5, 2.0, 1.9, 1.7, 2.5], (40, 5))
    poses = _in_map(stance, q)
    poses[::4, :3, 3] += 0.9  # out of reach
    poses[1::4] = poses[1::4] @ planar_pose(0.0, 0.0, 0.3)  # approach out of the arm's plane
    fixed = KatanaReach(stance.map_from_arm).evaluate(poses)
    assert set(np.unique(fixed)) == {0.0, math.inf}
    np.testing.assert_array_equal(KatanaReach.at_stance(stance).evaluate(poses), fixed)
    # the paper's experiment: no stance at all is the same term
    np.testing.assert_array_equal(KatanaReach(stance.map_from_arm, stance=None).evaluate(poses),
                                  fixed)


def test_planner_with_a_zero_covariance_stance_ranks_as_on_a_fixed_base(box_model, home):
    from grasp.planner import plan

    _, model = box_model
    fixed = plan(model, table=0.35, reach=KatanaReach(home.map_from_arm))
    zero = plan(model, table=0.35, reach=KatanaReach.at_stance(home))
    assert fixed.grasps, fixed.reason
    assert [g.score for g in zero.grasps] == [g.score for g in fixed.grasps]
    assert all(g.f3 == 0.0 for g in zero.grasps)
    noisy = Stance(home.eta, home.base_from_arm, np.diag([1e-4, 1e-4, 1e-4]), np.eye(3) * 4e-6)
    scored = plan(model, table=0.35, reach=KatanaReach.at_stance(noisy))
    assert scored.grasps, scored.reason
    for g in scored.grasps:
        assert 0 < g.f3 < math.inf
        assert g.score == pytest.approx(g.f1 + g.f2 + g.f3)


def test_sigma_points_pushed_out_of_the_workspace_make_f3_infinite():
    stance = _stance()
    edge = _in_map(stance, _horizontal(math.radians(12), math.radians(2)))  # 1.2 mm from reach
    tight = _stance(base=np.diag([0.0002**2, 0.0002**2, 0.0]))
    wide = _stance(base=np.diag([0.005**2, 0.005**2, 0.0]))
    assert KatanaReach.at_stance(tight).evaluate(edge)[0] < math.inf
    detail = KatanaReach.at_stance(wide).detail(edge)
    assert detail.f3[0] == math.inf and detail.failed[0] > 0
    # allowing that many failures makes it finite again
    lenient = F3Options(max_failed=0.5)
    soft = KatanaReach.at_stance(wide, options=lenient).detail(edge)
    assert soft.f3[0] < math.inf
    # each failed point counts as a correction of failure_cost (1 rad): fewer fail, better
    failed_points = round(soft.failed[0] * 12)
    weight = 1 / (2 * lenient.spread**2)
    assert soft.s_q[0] >= lenient.failure_cost * math.sqrt(weight * failed_points) - 1e-12


def test_near_the_reach_limit_scores_worse_than_mid_workspace():
    cov = np.diag([0.003**2, 0.003**2, math.radians(0.3) ** 2])
    stance = _stance(base=cov, model=np.eye(3) * 0.001**2)
    mid = _in_map(stance, _horizontal(math.radians(60), math.radians(-30)))
    far = _in_map(stance, _horizontal(math.radians(30), 0.0))  # wrist 11 mm from its reach
    term = KatanaReach.at_stance(stance)
    f_mid, f_far = term.evaluate(np.concatenate([mid, far]))
    assert 0 < f_mid < f_far < math.inf


def test_sigma_points_agree_with_the_jacobian_pseudo_inverse_where_linear():
    """Base error along the arm's x only, grasp on that axis: the error stays in the arm's
    plane, so S_q = σ·|J⁺ e_x| to first order (J the Katana's geometric Jacobian)."""
    sigma = 0.0005
    stance = _stance(base=np.diag([sigma**2, 0.0, 0.0]))
    q = _horizontal(math.radians(50), math.radians(-20))
    detail = KatanaReach.at_stance(stance).detail(_in_map(stance, q))
    xi = np.zeros(6)
    xi[0] = -1.0  # the base moves +x, the grasp moves −x in the arm frame
    dq = np.linalg.pinv(jacobian(q)) @ xi
    assert detail.s_q[0] == pytest.approx(sigma * np.linalg.norm(dq), rel=0.01)
    assert detail.f3[0] == pytest.approx(detail.s_q[0] / F3Options().joint_scale)


def test_sigma_offsets_reproduce_the_second_moment_of_a_linear_map():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(6, 6))
    cov = a @ a.T * 1e-4
    offsets, w = sigma_offsets(cov, spread=2.0)
    assert offsets.shape == (12, 6)
    lin = rng.normal(size=(4, 6))
    moment = w * np.einsum("si,ki,kj,sj->", offsets, lin, lin, offsets)
    assert moment == pytest.approx(np.trace(lin @ cov @ lin.T), rel=1e-9)
    zero, _ = sigma_offsets(np.zeros((6, 6)))
    assert not zero.any()


def test_the_error_jacobian_matches_finite_differences(mount):
    stance = _stance((0.4, 0.1, 2.0), mount=mount)
    q = np.array([[0.3, 0.9, -1.2, 0.1, 0.4], [-0.5, 1.3, -0.6, -0.4, -1.0]])
    grasps = _in_map(stance, q)
    a = hand_error_jacobian(grasps, stance)
    nominal = true_grasps_in_arm(grasps, np.tile(stance.eta, (2, 1)), mount, np.zeros((2, 1, 6)))
    for k in range(6):
        e = np.zeros((2, 1, 6))
        e[:, :, k] = 1e-6
        moved = true_grasps_in_arm(grasps, np.tile(stance.eta, (2, 1)), mount, e)
        dp = (moved[:, 0, :3, 3] - nominal[:, 0, :3, 3]) / 1e-6
        rel = moved[:, 0, :3, :3] @ np.transpose(nominal[:, 0, :3, :3], (0, 2, 1))
        dphi = np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0],
                         rel[:, 1, 0] - rel[:, 0, 1]], axis=1) / 2e-6
        np.testing.assert_allclose(a[:, :3, k], dp, atol=1e-5)
        np.testing.assert_allclose(a[:, 3:, k], dphi, atol=1e-5)
    stance = Stance(stance.eta, mount, np.diag([1e-4, 4e-4, 1e-4]), np.eye(3) * 1e-6)
    e_r = hand_error_covariance(grasps, stance)
    assert e_r.shape == (2, 6, 6) and np.all(np.linalg.eigvalsh(e_r) > -1e-15)


def test_fitting_into_the_approach_plane():
    q = np.array([0.4, 1.0, -1.0, 0.3, 0.7])
    pose = forward(q)
    turned = pose.copy()  # the hand turned 3° about the vertical through the grasp origin
    turned[:3, :3] = planar_pose(0.0, 0.0, math.radians(3.0))[:3, :3] @ pose[:3, :3]
    out = to_approach_plane(np.stack([pose, turned]), math.radians(15), math.radians(5))
    assert out.ok.all()
    np.testing.assert_allclose(out.poses[0], pose, atol=1e-12)
    assert 0 < out.tilt[1] <= math.radians(3.0) + 1e-12
    p, z = out.poses[1, :3, 3], out.poses[1, :3, 2]
    n_v = np.array([-p[1], p[0], 0.0]) / np.hypot(p[0], p[1])
    assert abs(z @ n_v) < 1e-12
    strict = to_approach_plane(turned[None], math.radians(1), math.radians(1))
    assert not strict.ok[0]


@pytest.mark.parametrize("bad, message", [
    (np.full((3, 3), np.nan), "NaN"),
    (np.array([[1.0, 2, 0], [0, 1, 0], [0, 0, 1]]), "symmetric"),
    (-np.eye(3), "positive semi-definite"),
    (np.eye(2), "3×3"),
])
def test_bad_covariances_are_named(bad, message):
    with pytest.raises(ValueError, match=message):
        check_covariance(bad, 3, "base_covariance")
    with pytest.raises(ValueError, match="base_covariance"):
        Stance(np.zeros(3), np.eye(4), bad)


def test_batch_of_stances_equals_one_at_a_time(mount):
    from hardware.katana.reach import KatanaStanceReach

    rng = np.random.default_rng(4)
    stances = [Stance(np.array([0.1 * k, 0.0, 0.2 * k]), mount,
                      np.diag([1e-5, 2e-5, 1e-5]) * (k + 1), np.eye(3) * 1e-6) for k in range(3)]
    q = rng.uniform([-1, 0.5, -1.5, -0.5, -1], [1, 1.5, -0.5, 0.5, 1], (3, 4, 5))
    poses = np.stack([_in_map(s, q[k]) for k, s in enumerate(stances)])
    usable = np.ones((3, 4), bool)
    usable[1, 2] = False
    batch = KatanaStanceReach().evaluate_stances(stances, poses, usable)
    for k, s in enumerate(stances):
        one = KatanaReach.at_stance(s).evaluate(poses[k])
        np.testing.assert_allclose(batch[k][usable[k]], one[usable[k]], rtol=1e-12)
    assert batch[1, 2] == math.inf
    detail = joint_corrections(poses[0], np.tile(stances[0].eta, (4, 1)), mount,
                               np.tile(stances[0].error_covariance, (4, 1, 1)))
    np.testing.assert_allclose(detail.f3, batch[0], rtol=1e-12)


def test_links_that_dip_into_the_table_do_not_count(home):
    from grasp.stance import TableTop
    from hardware.katana.reach import link_points

    table = TableTop((0.0, 0.0), (0.8, 0.8), 0.0, 0.35)  # its top 0.10 m under the shoulder
    dipping = _horizontal(0.0, math.radians(-60))  # forearm down past the edge, wrist at 0.33 m
    clear = _horizontal(math.radians(60), math.radians(-30))
    poses = _in_map(home, np.stack([dipping, clear]))
    assert KatanaReach(home.map_from_arm).evaluate(poses).tolist() == [0.0, 0.0]
    with_table = KatanaReach(home.map_from_arm, table=table).evaluate(poses)
    assert with_table.tolist() == [math.inf, 0.0]
    noisy = Stance(home.eta, home.base_from_arm, np.diag([1e-6, 1e-6, 1e-6]))
    f3 = KatanaReach.at_stance(noisy, table=table).evaluate(poses)
    assert f3[0] == math.inf and 0 < f3[1] < math.inf
    pts = link_points(dipping, KatanaReach(home.map_from_arm).model)
    assert pts.shape == (18, 3)
    np.testing.assert_allclose(pts[0], 0.0)


def test_a_grasp_whose_pre_grasp_or_lift_is_out_of_reach_is_out_of_reach():
    """The pre-grasp and the lift are part of the reach (F3Options.approach, lift): near
    the edge of the workspace a grasp the arm reaches cannot be lifted 5 cm straight up,
    and the planner must go on to another."""
    stance = _stance()
    mid = _in_map(stance, _horizontal(math.radians(60), math.radians(-30)))
    edge = _in_map(stance, _horizontal(math.radians(12), math.radians(2)))  # 1.2 mm from reach
    poses = np.concatenate([mid, edge])
    for term in (KatanaReach(np.eye(4)), KatanaReach.at_stance(stance)):
        assert np.isfinite(term.evaluate(poses)).all()
    lifted = F3Options(lift=0.05)
    for term in (KatanaReach(np.eye(4), options=lifted),
                 KatanaReach.at_stance(stance, options=lifted)):
        f3 = term.evaluate(poses)
        assert np.isfinite(f3[0]) and f3[1] == math.inf
    # the pre-grasp 8 cm back along a horizontal approach from the edge is nearer the arm
    back = F3Options(approach=0.08)
    assert np.isfinite(KatanaReach(np.eye(4), options=back).evaluate(edge)).all()
    with pytest.raises(ValueError, match="lift"):
        F3Options(lift=-0.01)
