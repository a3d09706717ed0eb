"""The planner's rules beyond the paper (docs/method.md), each on constructed inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grasp.balance import gravity_balance
from grasp.candidates import pad_offset, shift_cap
from grasp.collision import hand_collides
from grasp.config import PlannerConfig
from grasp.contact import finger1_tolerance, width_tolerance
from grasp.planner import plan
from grasp.shapes import make_shape

CONFIG = PlannerConfig()


def test_finger1_tolerance_is_delta_plus_the_lattice_staircase():
    x = np.array([[1.0, 0, 0], [math.sqrt(0.5), math.sqrt(0.5), 0], [1, 1, 1]])
    x[2] /= math.sqrt(3)
    tol = finger1_tolerance(x, CONFIG)
    v, delta = CONFIG.voxel_size, CONFIG.contact_threshold
    assert tol == pytest.approx([delta, delta + v * (math.sqrt(2) - 1),
                                 delta + v * (math.sqrt(3) - 1)])


@pytest.mark.parametrize("height, expected", [
    (0.006, -(0.030 + 1e-4 - 0.006)),  # fingertips just above the table: pad moved up
    (0.002, 0.0),  # would need more than the cap: stays centred (and the table test rejects)
    (0.050, 0.0),  # high enough already
])
def test_pad_offset_lifts_the_fingertips_of_a_top_down_grasp_over_the_table(height, expected):
    # approach straight down (zz = −1), closing horizontally (xz = 0), pad width horizontal
    shift = pad_offset(np.array([height]), np.array([0.0]), np.array([0.0]), np.array([-1.0]),
                       CONFIG)
    assert shift[0] == pytest.approx(expected, abs=1e-12)
    assert abs(shift[0]) <= shift_cap(CONFIG)


def test_pad_offset_never_moves_a_side_approach():
    shift = pad_offset(np.array([0.005]), np.array([0.0]), np.array([1.0]), np.array([0.0]),
                       CONFIG)
    assert shift[0] == 0.0


def test_open_fingers_fit_around_an_object_narrower_than_the_opening():
    pose = np.eye(4)[None]
    width = np.array([0.046])  # voxel centres 46 mm apart, the hand opens to 50 mm
    sides = np.array([[-0.023, 0.0, 0.0], [0.023, 0.0, 0.0], [0.023, 0.0, 0.02]])
    assert not hand_collides(pose, width, sides, CONFIG)[0]
    # a voxel just outside the width, on the approach path behind the pads, is hit
    behind = np.vstack([sides, [[0.0245, 0.0, -0.05]]])
    assert hand_collides(pose, width, behind, CONFIG)[0]
    assert width_tolerance(CONFIG) == CONFIG.voxel_size


def test_balance_takes_the_best_axis_within_half_a_voxel():
    grid = np.stack(np.meshgrid([0.0], np.arange(-0.0595, 0.06, 0.007), [0.0], indexing="ij"),
                    -1).reshape(-1, 3)
    x = np.array([[1.0, 0.0, 0.0]])
    down = np.array([0.0, 0.0, -1.0])
    inside, f2 = gravity_balance(np.array([[0.0, 0.0035, 0.0]]), x, grid, down, CONFIG)
    assert inside[0] == pytest.approx(0.0, abs=1e-12) and f2[0] == 1.0
    outside, _ = gravity_balance(np.array([[0.0, 0.0105, 0.0]]), x, grid, down, CONFIG)
    # net torque N·e less the slack N·v/2, over Σ|τ|
    tau = grid[:, 1] - 0.0105
    expected = 10 * (abs(tau.sum()) - len(grid) * 0.0035) / np.abs(tau).sum()
    assert outside[0] == pytest.approx(expected)


def test_the_clean_box_centred_grasp_scores_two():
    result = plan(make_shape("box"), table=0.0)
    best = result.grasps[0]
    assert best.score == pytest.approx(2.0)
    assert abs(best.pose[1, 3]) <= CONFIG.voxel_size / 2 + 1e-9


def test_a_low_bar_gets_a_fingertip_grasp_from_above():
    """A 20 mm high bar: a centred pad would put the fingertips 20 mm into the table."""
    rng = np.random.default_rng(2)
    n = 6000
    size = np.array([0.030, 0.100, 0.020])
    face = rng.integers(0, 5, n)  # no bottom
    axis = np.array([0, 0, 1, 1, 2])[face]
    sign = np.array([-1, 1, -1, 1, 1])[face]
    p = (rng.random((n, 3)) - 0.5) * size
    p[np.arange(n), axis] = sign * size[axis] / 2
    p[:, 2] += 0.010
    normals = np.zeros((n, 3))
    normals[np.arange(n), axis] = sign
    from grasp.cloud import OrientedCloud

    result = plan(OrientedCloud(p, normals), table=0.0)
    assert result.grasps, result.reason
    best = result.grasps[0]
    assert best.pose[:3, 2] @ [0, 0, -1] > 0.9  # from above
    tips = best.pose[2, 3] - 0.5 * CONFIG.hand.pad_length * abs(best.pose[2, 2])
    assert tips >= -1e-9  # fingertips above the table


def test_no_explicit_candidates_give_an_empty_answer():
    """The arm's explicit evaluation with nothing left to evaluate (all frames rejected)."""
    from grasp.candidates import Frames, Support, _explicit_with_farthest
    from grasp.contact import PairTable

    empty = np.zeros(0, dtype=np.int64)
    pairs = PairTable(empty, empty, empty, np.zeros(0), np.zeros(0), np.zeros(0))
    frames = Frames(empty, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    cand, far = _explicit_with_farthest(pairs, np.zeros((0, 3)), frames, empty, empty,
                                        np.zeros(0), CONFIG, Support(None, None), True)
    assert len(cand.frame) == 0 and far.size == 0
