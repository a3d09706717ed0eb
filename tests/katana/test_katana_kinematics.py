"""Kinematics: FK against hand-computed poses and KNI's formula, FK∘IK round trips on
thousands of random poses, the 5-DOF constraint, the workspace boundary, the closest
candidate, batch = single, the Jacobian against finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hardware.katana import kinematics as k
from hardware.katana.model import default_model, load_model

MODEL = default_model()
L1, L2 = MODEL.segment_lengths[:2]
LT = MODEL.tool_length
RNG = np.random.default_rng(7)


def random_joints(n: int) -> np.ndarray:
    return RNG.uniform(MODEL.lower, MODEL.upper, size=(n, 5))


def kni_forward_position(q: np.ndarray) -> np.ndarray:
    """docs/katana.md's KNI formula from KNI angles t1..t5 (t = ROS + π except motor 2)."""
    t1, t2, t3, t4 = q[0] + np.pi, q[1], q[2] + np.pi, q[3] + np.pi
    t2, t3, t4 = t2 - np.pi / 2, t3 - np.pi, np.pi - t4
    a2, a23, a234 = t2, t2 + t3, t2 + t3 + t4
    r = L1 * np.sin(a2) + L2 * np.sin(a23) + LT * np.sin(a234)
    return np.array(
        [r * np.cos(t1), r * np.sin(t1), L1 * np.cos(a2) + L2 * np.cos(a23) + LT * np.cos(a234)]
    )


def test_zero_pose_is_stretched_along_x() -> None:
    T = k.forward(np.zeros(5))
    np.testing.assert_allclose(T[:3, 3], [L1 + L2 + LT, 0, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)  # approach
    np.testing.assert_allclose(T[:3, 0], [0, 1, 0], atol=1e-12)  # closing axis, horizontal
    np.testing.assert_allclose(T[:3, 1], [0, 0, 1], atol=1e-12)  # y = z × x


def test_upper_arm_up_hand_down() -> None:
    # shoulder straight up, forearm horizontal, hand pointing down: a top grasp
    q = np.array([np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, 0.0])
    q[0] = 0.3
    T = k.forward(q)
    np.testing.assert_allclose(T[:3, 3], [L2 * np.cos(0.3), L2 * np.sin(0.3), L1 - LT], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)


def test_forward_matches_kni_formula_and_is_a_rotation() -> None:
    q = random_joints(200)
    T = k.forward_batch(q)
    for qi, Ti in zip(q, T, strict=True):
        np.testing.assert_allclose(Ti[:3, 3], kni_forward_position(qi), atol=1e-12)
    R = T[:, :3, :3]
    np.testing.assert_allclose(
        R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    assert np.abs(T[:, 2, 0][np.abs(q[:, 4]) < 1e-9]).max(initial=0) < 1e-12
    # the approach lies in the vertical plane through the base axis and the tool point
    n = k.approach_plane_normal(T[:, :3, 3])
    assert np.abs(np.einsum("ij,ij->i", n, T[:, :3, 2])).max() < 1e-12


def test_round_trip_thousands_of_random_poses() -> None:
    q = random_joints(5000)
    T = k.forward_batch(q)
    sol, ok = k.inverse_batch(T)
    assert ok.all()
    T2 = k.forward_batch(sol)
    assert np.linalg.norm(T2[:, :3, 3] - T[:, :3, 3], axis=1).max() < 1e-6
    assert np.abs(T2[:, :3, :3] - T[:, :3, :3]).max() < 1e-6
    assert np.all((sol >= MODEL.lower) & (sol <= MODEL.upper))


def test_closest_candidate_is_the_current_configuration() -> None:
    q = random_joints(500)
    T = k.forward_batch(q)
    for qi, Ti in zip(q[:100], T[:100], strict=True):
        np.testing.assert_allclose(k.inverse(Ti, qi), qi, atol=1e-9)
    # the elbow-flipped solution is chosen when the current joints are near it
    q0 = np.array([0.2, 0.9, 1.0, 0.3, 0.1])
    T0 = k.forward(q0)
    up = k.inverse(T0, q0)
    cands = k._candidates(T0[None], MODEL)[0]
    good = k._check(cands[None], T0[None], MODEL)[0]
    others = [c for c, g in zip(cands, good, strict=True) if g and not np.allclose(c, q0)]
    assert others, "this pose has a second solution inside the limits"
    down = k.inverse(T0, others[0])
    np.testing.assert_allclose(up, q0, atol=1e-9)
    np.testing.assert_allclose(down, others[0], atol=1e-9)
    np.testing.assert_allclose(k.forward(down), T0, atol=1e-9)


def test_no_solution_outside_the_workspace() -> None:
    T = k.forward(np.zeros(5)).copy()
    T[0, 3] += 0.01  # beyond the stretched arm
    assert k.inverse(T) is None
    far = np.tile(np.eye(4), (100, 1, 1))
    far[:, :3, 3] = RNG.normal(size=(100, 3))
    far[:, :3, 3] *= (L1 + L2 + LT + 0.05) / np.linalg.norm(far[:, :3, 3], axis=1)[:, None]
    q, ok = k.inverse_batch(far)
    assert not ok.any() and np.isnan(q).all()


def test_five_dof_constraint_gives_none_not_another_pose() -> None:
    q = random_joints(300)
    T = k.forward_batch(q)
    # turn each hand about its closing axis x would keep z in the plane only for 0; turn
    # about the vertical axis through the tool point instead: z leaves the plane
    tilt = Rotation.from_euler("z", 0.05).as_matrix()
    bad = T.copy()
    bad[:, :3, :3] = tilt @ T[:, :3, :3]
    _, ok = k.inverse_batch(bad)
    assert not ok.any()
    # a pose whose closing axis is not ⊥ to the approach is not a pose: None
    skew = T[0].copy()
    skew[:3, 0] = (skew[:3, 0] + 0.01 * skew[:3, 2]) / np.linalg.norm(
        skew[:3, 0] + 0.01 * skew[:3, 2]
    )
    assert k.inverse(skew) is None
    nan = T[0].copy()
    nan[0, 3] = np.nan
    assert k.inverse(nan) is None


def test_joint_limits_filter_solutions() -> None:
    # the same hand pose with wrist roll 2.8 rad is reachable, with 3.0 rad (beyond the
    # 2.871 limit) it is not: the other candidates need q1 + π, outside joint 1's limits
    ok_pose = k.forward(np.array([0.0, 1.0, 0.5, 0.2, 2.8]))
    np.testing.assert_allclose(k.inverse(ok_pose), [0.0, 1.0, 0.5, 0.2, 2.8], atol=1e-9)
    assert k.inverse(k.forward(np.array([0.0, 1.0, 0.5, 0.2, 3.0]))) is None


def test_on_the_base_axis() -> None:
    # tool point on the base axis, hand pointing up: q1 follows the closing axis
    q2 = 1.2
    q3 = np.arccos(-L1 * np.cos(q2) / L2) - q2
    q = np.array([0.4, q2, q3, q2 + q3 - np.pi / 2, 0.0])
    T = k.forward(q)
    assert np.hypot(T[0, 3], T[1, 3]) < 1e-12
    sol = k.inverse(T, q)
    assert sol is not None
    np.testing.assert_allclose(k.forward(sol), T, atol=1e-9)
    np.testing.assert_allclose(sol, q, atol=1e-9)


def test_batch_equals_single_and_shapes_are_checked() -> None:
    q = random_joints(20)
    T = k.forward_batch(q)
    for qi, Ti in zip(q, T, strict=True):
        np.testing.assert_allclose(k.forward(qi), Ti)
    np.testing.assert_allclose(k.jacobian_batch(q)[3], k.jacobian(q[3]))
    with pytest.raises(ValueError):
        k.forward(np.zeros(6))
    with pytest.raises(ValueError):
        k.inverse(np.eye(3))
    with pytest.raises(ValueError):
        k.inverse_batch(np.eye(4))


def test_jacobian_matches_finite_differences() -> None:
    eps = 1e-6
    for q in random_joints(30):
        J = k.jacobian(q)
        Jn = np.zeros((6, 5))
        for i in range(5):
            dq = np.zeros(5)
            dq[i] = eps
            A, B = k.forward(q + dq), k.forward(q - dq)
            Jn[:3, i] = (A[:3, 3] - B[:3, 3]) / (2 * eps)
            Jn[3:, i] = Rotation.from_matrix(A[:3, :3] @ B[:3, :3].T).as_rotvec() / (2 * eps)
        np.testing.assert_allclose(J, Jn, atol=1e-7)


def test_model_is_a_parameter(tmp_path) -> None:
    text = (
        __import__("importlib.resources")
        .resources.files("hardware.katana")
        .joinpath("katana_6m180.toml")
        .read_text()
    )
    path = tmp_path / "long_tool.toml"
    path.write_text(text.replace("tool_length = 0.3133", "tool_length = 0.40"))
    longer = load_model(path)
    assert longer.tool_length == 0.40
    assert k.forward(np.zeros(5), longer)[0, 3] == pytest.approx(L1 + L2 + 0.40)
    T = k.forward(np.array([0.1, 1.0, -0.5, 0.4, 0.2]), longer)
    np.testing.assert_allclose(k.forward(k.inverse(T, model=longer), longer), T, atol=1e-9)


def test_mount_pose_lifts_the_base_frame_by_the_base_height() -> None:
    M = k.mount_pose()
    np.testing.assert_allclose(M[:3, :3], np.eye(3))
    assert M[2, 3] == pytest.approx(0.2015)
    tool_on_plate = M @ k.forward(np.zeros(5))
    assert tool_on_plate[2, 3] == pytest.approx(0.2015)
