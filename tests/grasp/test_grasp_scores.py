"""F1, F2, hand collision and the ranking (docs/method.md §3, §6) on constructed inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grasp.balance import gravity_balance
from grasp.cloud import OrientedCloud
from grasp.config import PlannerConfig
from grasp.planner import plan

DOWN = np.array([0.0, 0.0, -1.0])
CONFIG = PlannerConfig()


def _solid_box(sx=0.030, sy=0.120, sz=0.060, step=0.005):
    axes = [np.arange(step / 2, s, step) - s / 2 for s in (sx, sy, sz)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return grid + [0, 0, sz / 2]


def test_moment_is_zero_at_the_centre_and_grows_off_centre():
    solid = _solid_box()
    offsets = np.array([0.0, 0.002, 0.005, 0.01, 0.03, 0.05])
    p1 = np.column_stack([np.full(6, -0.015), offsets, np.full(6, 0.03)])
    x = np.tile([1.0, 0.0, 0.0], (6, 1))
    moment, f2 = gravity_balance(p1, x, solid, DOWN, CONFIG)
    # within half a voxel of the centre the axis may pass through the centre of mass
    assert moment[:2] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.diff(moment[1:]) > 0)
    # uniform bar of length L, axis e off centre, at best v/2 nearer:
    # M = K · max(0, e − v/2) · L / ((L/2)² + e²)
    e, half = offsets, 0.060
    near = np.maximum(0.0, e - CONFIG.voxel_size / 2)
    assert moment == pytest.approx(10 * near * 2 * half / (half**2 + e**2), rel=0.02, abs=1e-9)
    assert np.all(f2[moment <= CONFIG.moment_threshold] == 1.0)
    over = moment > CONFIG.moment_threshold
    assert over.any() and np.allclose(f2[over], np.exp(moment[over]))


def test_an_axis_beside_the_object_is_infinitely_unbalanced():
    solid = _solid_box()
    p1 = np.array([[-0.015, 0.070, 0.03]])  # beyond the end of the 120 mm bar
    moment, f2 = gravity_balance(p1, np.array([[1.0, 0, 0]]), solid, DOWN, CONFIG)
    assert f2[0] == math.inf


def test_an_axis_along_gravity_feels_no_torque():
    solid = _solid_box()
    p1 = np.array([[0.005, 0.03, 0.06]])
    tilted = np.array([[math.sin(math.radians(3)), 0.0, -math.cos(math.radians(3))]])
    moment, f2 = gravity_balance(p1, tilted, solid, DOWN, CONFIG)
    assert moment[0] == 0.0 and f2[0] == 1.0


def _plates(far_normal: float, gap=0.028, size=0.040, n=3000, seed=0):
    rng = np.random.default_rng(seed)
    yz = rng.uniform(-size / 2, size / 2, size=(2 * n, 2)) + [0, size / 2 + 0.01]
    x = np.r_[np.zeros(n), np.full(n, gap)]
    normals = np.zeros((2 * n, 3))
    normals[:n, 0] = -1.0
    normals[n:, 0] = far_normal
    return OrientedCloud(np.column_stack([x, yz]), normals)


def test_non_opposed_normals_are_rejected():
    result = plan(_plates(far_normal=-1.0))
    assert result.grasps == ()
    assert result.rejected["not_opposed"] > 0
    assert "not opposed" in result.reason
    control = plan(_plates(far_normal=+1.0))
    assert control.grasps and control.grasps[0].width == pytest.approx(0.028, abs=0.0071)


def test_a_too_wide_object_gives_no_candidate():
    rng = np.random.default_rng(2)
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ball = OrientedCloud(d * 0.05 + [0, 0, 0.05], d)  # Ø 100 mm: wider than the 50 mm hand
    result = plan(ball, table=0.0)
    assert result.grasps == () and result.feasible == 0
    assert result.rejected["too_wide"] > 0.8 * result.candidates
    assert "too wide" in result.reason and "50 mm" in result.reason


def _corner_heights(grasp, hand=CONFIG.hand):
    from grasp.hand import hand_boxes

    z = []
    for box in hand_boxes(hand, grasp.width):
        lo, hi = box.lo[0], box.hi[0]
        for c in np.array(np.meshgrid(*zip(lo, hi, strict=True))).T.reshape(-1, 3):
            z.append((grasp.pose @ np.r_[c, 1.0])[2])
    return np.array(z)


def test_a_grasp_crossing_the_table_is_rejected(box_cloud):
    free = plan(box_cloud, top=200, exhaustive=True)
    crossing = [g for g in free.grasps if _corner_heights(g).min() < -1e-9]
    assert crossing, "without a table some grasps reach below z = 0 (from underneath)"
    held = plan(box_cloud, table=0.0, top=200, exhaustive=True)
    assert held.grasps and held.rejected["hand_collides"] > free.rejected["hand_collides"]
    for g in held.grasps:
        assert _corner_heights(g).min() >= -1e-9
    raised = plan(box_cloud, table=0.045)  # a table above the pads' lowest reach
    assert all(_corner_heights(g).min() >= 0.045 - 1e-9 for g in raised.grasps)


def test_scores_follow_their_definitions(box_plan):
    s0 = CONFIG.s0
    assert s0 == pytest.approx(0.3 * 2 * 0.06 * 0.03 / 0.007**2)
    for g in box_plan.grasps:
        expected_f1 = 1.0 if g.contacts >= s0 else math.exp(s0 / g.contacts)
        assert g.f1 == pytest.approx(expected_f1)
        assert g.score == pytest.approx(g.f1 + g.f2)
        assert g.f3 is None
        assert 2 * CONFIG.contact_threshold < g.width <= CONFIG.hand.max_opening


def test_poses_follow_the_grasp_frame_convention(box_plan):
    for g in box_plan.grasps:
        r = g.pose[:3, :3]
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-9)
        assert np.linalg.det(r) == pytest.approx(1.0)
        assert np.allclose(r[:, 1], np.cross(r[:, 2], r[:, 0]))
        assert np.allclose(g.pose[3], [0, 0, 0, 1])
        # origin midway between the pads: P1 + width/2 along the closing axis
        assert np.allclose(g.pose[:3, 3], g.contact_point + 0.5 * g.width * r[:, 0])


def test_ranking_is_sorted_and_free_of_finger_swapped_duplicates(box_cloud):
    result = plan(box_cloud, table=0.0, top=60)
    keys = [(g.score, -g.contacts, g.moment) for g in result.grasps]
    assert keys == sorted(keys)
    cos15 = math.cos(math.radians(15)) + 1e-9  # strictly within 15°
    for i, a in enumerate(result.grasps):
        for b in result.grasps[:i]:
            same = (np.linalg.norm(a.pose[:3, 3] - b.pose[:3, 3]) <= 0.007
                    and abs(a.pose[:3, 0] @ b.pose[:3, 0]) > cos15
                    and a.pose[:3, 2] @ b.pose[:3, 2] > cos15)
            assert not same
    # the planner does see each grasp from both pads: without the filter they would pair up
    full = plan(box_cloud, table=0.0, top=100_000, exhaustive=True)
    assert full.feasible > 1.5 * len(full.grasps)


def test_best_first_search_finds_what_the_exhaustive_one_finds(box_cloud):
    for table in (None, 0.0):
        lazy = plan(box_cloud, table=table, top=15)
        full = plan(box_cloud, table=table, top=15, exhaustive=True)
        assert lazy.evaluated < full.evaluated
        assert [g.score for g in lazy.grasps] == [g.score for g in full.grasps]
        pairs = zip(lazy.grasps, full.grasps, strict=True)
        assert all(np.array_equal(a.pose, b.pose) for a, b in pairs)


def test_planning_is_deterministic(box_cloud):
    a, b = plan(box_cloud, table=0.0), plan(box_cloud, table=0.0)
    assert [g.to_json() for g in a.grasps] == [g.to_json() for g in b.grasps]


def test_turning_the_world_turns_the_grasps(box_cloud, box_plan):
    """Cloud and gravity turned by 90° about y: the same grasps, turned (frame handling)."""
    turn = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    turned = OrientedCloud(box_cloud.points @ turn.T, box_cloud.normals @ turn.T)
    result = plan(turned, gravity=turn @ DOWN, top=len(box_plan.grasps))
    reference = plan(box_cloud, top=len(box_plan.grasps))
    assert [g.score for g in result.grasps] == pytest.approx([g.score for g in reference.grasps])
    best = reference.grasps[0]
    expected = turn @ best.pose[:3, 3]
    same_score = [g for g in result.grasps if g.score == pytest.approx(best.score)]
    assert any(np.allclose(g.pose[:3, 3], expected, atol=1e-9)
               and np.allclose(g.pose[:3, 2], turn @ best.pose[:3, 2], atol=1e-9)
               for g in same_score)


def test_table_test_matches_the_corners_of_every_hand_box():
    from scipy.spatial.transform import Rotation

    from grasp.collision import below_table

    rng = np.random.default_rng(3)
    n = 400
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = Rotation.random(n, random_state=4).as_matrix()
    poses[:, :3, 3] = rng.uniform(-0.05, 0.15, size=(n, 3))
    width = rng.uniform(0.01, 0.05, size=n)
    hand = CONFIG.hand
    t, hw, hl, reach = hand.finger_thickness, hand.pad_width / 2, hand.pad_length / 2, 0.05
    lowest = np.empty(n)
    for i in range(n):
        w, o = width[i] / 2, hand.max_opening / 2
        boxes = [((-w - t, -w), (-hl, hl)), ((w, w + t), (-hl, hl)),
                 ((-o - t, -o), (-hl - reach, hl)), ((o, o + t), (-hl - reach, hl)),
                 ((-hand.palm_width / 2, hand.palm_width / 2),
                  (-hl - hand.palm_depth - reach, -hl))]
        zs = [(poses[i] @ [x, y, z, 1.0])[2] for (xs, zr) in boxes for x in xs
              for y in (-hw, hw) for z in zr]
        lowest[i] = min(zs)
    for table in (0.0, 0.05):
        assert np.array_equal(below_table(poses, width, table, CONFIG), lowest < table - 1e-12)
