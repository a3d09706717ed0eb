"""The base pose EKF (hardware.base.ekf): algebra, bad input, the future-pose covariance,
and consistency on drives of the emulator (seeded drift; seeds disjoint from the ones
the noise was identified on)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hardware.base.bench import EVAL_SEED, consistency, identify, simulate
from hardware.base.ekf import (
    BasePoseEKF,
    MotionNoise,
    planned_poses,
    predict_covariance,
    propagate_covariance,
)
from hardware.base.geometry import compose, relative

TINY = np.eye(3) * 1e-12


def test_predict_composes_increments_and_grows_covariance() -> None:
    ekf = BasePoseEKF((1.0, 2.0, math.pi / 2), TINY)
    ekf.predict((0.5, 0.0, 0.0))
    assert np.allclose(ekf.mean, (1.0, 2.5, math.pi / 2))
    P = ekf.covariance
    n = MotionNoise()
    # along-track of a base facing +y is map y; heading noise of a pure translation
    assert P[1, 1] == pytest.approx(n.along_per_m * 0.5, rel=1e-6)
    assert P[2, 2] == pytest.approx(n.heading_per_m * 0.5, rel=1e-6)
    assert np.allclose(P, P.T) and np.linalg.eigvalsh(P).min() >= -1e-15


def test_relative_inverts_compose() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        a = rng.uniform(-3, 3, 3)
        d = rng.uniform(-1, 1, 3)
        assert np.allclose(relative(a, compose(a, d)), d)


def test_landmark_update_pulls_to_truth() -> None:
    truth = (2.0, 0.3, 0.2)
    ekf = BasePoseEKF((1.95, 0.35, 0.18), np.diag([0.01, 0.01, 0.01]))
    landmark = (2.6, 0.4, 1.0)
    ekf.update_landmark(relative(truth, landmark), landmark, np.eye(3) * 1e-10)
    assert np.allclose(ekf.mean, truth, atol=2e-3)  # one linearisation off by 0.02 rad
    assert np.all(np.diag(ekf.covariance) < 1e-8)
    assert ekf.last_nis is not None and ekf.last_nis > 0


def test_landmark_gate_rejects_an_outlier() -> None:
    ekf = BasePoseEKF((1.0, 0.0, 0.0), np.diag([1e-4, 1e-4, 1e-4]))
    landmark = (1.6, 0.0, 0.0)
    wrong = relative((1.3, 0.2, 0.0), landmark)  # a registration 36 cm off
    assert ekf.update_landmark(wrong, landmark, np.eye(3) * 1e-6, gate=16.27) is False
    assert np.allclose(ekf.mean, (1.0, 0.0, 0.0)) and ekf.last_nis > 16.27
    right = relative((1.005, 0.0, 0.0), landmark)
    assert ekf.update_landmark(right, landmark, np.eye(3) * 1e-6, gate=16.27) is True


def test_a_pose_measurement_weighs_by_the_two_covariances() -> None:
    ekf = BasePoseEKF((1.0, 0.0, 0.0), np.diag([4e-4, 4e-4, 1e-4]))
    assert ekf.update_pose((1.04, -0.02, 0.01), np.diag([4e-4, 4e-4, 1e-4]), gate=16.27)
    # equal covariances: half way, and the covariance halves
    assert np.allclose(ekf.mean, (1.02, -0.01, 0.005))
    assert np.allclose(np.diag(ekf.covariance), (2e-4, 2e-4, 5e-5))


def test_a_pose_measurement_beyond_the_gate_is_refused_and_the_heading_wraps() -> None:
    ekf = BasePoseEKF((1.0, 0.0, math.pi - 0.01), np.diag([1e-4, 1e-4, 1e-4]))
    assert ekf.update_pose((1.3, 0.0, math.pi - 0.01), np.eye(3) * 1e-4, gate=16.27) is False
    assert np.allclose(ekf.mean, (1.0, 0.0, math.pi - 0.01)) and ekf.last_nis > 16.27
    # -π + 0.01 is 0.02 rad from π - 0.01, not 2π - 0.02
    assert ekf.update_pose((1.0, 0.0, -math.pi + 0.01), np.eye(3) * 1e-4, gate=16.27)
    assert abs(math.remainder(ekf.mean[2] - math.pi, 2 * math.pi)) < 1e-9


def test_landmark_heading_residual_wraps() -> None:
    truth = (0.0, 0.0, math.pi - 0.01)
    ekf = BasePoseEKF((0.0, 0.0, -math.pi + 0.01), np.diag([1e-4, 1e-4, 1e-2]))
    landmark = (1.0, 0.0, 0.0)
    ekf.update_landmark(relative(truth, landmark), landmark, np.eye(3) * 1e-8)
    err = (ekf.mean[2] - truth[2] + math.pi) % (2 * math.pi) - math.pi
    assert abs(err) < 1e-3


@pytest.mark.parametrize(
    ("call", "word"),
    [
        (lambda: BasePoseEKF((0, 0), TINY), "x0"),
        (lambda: BasePoseEKF((0, 0, float("nan")), TINY), "x0"),
        (lambda: BasePoseEKF((0, 0, 0), -np.eye(3)), "P0"),
        (lambda: BasePoseEKF((0, 0, 0), TINY).predict((0.1, 0.0)), "odom_delta"),
        (lambda: BasePoseEKF((0, 0, 0), TINY).predict((0.1, math.inf, 0)), "odom_delta"),
        (
            lambda: BasePoseEKF((0, 0, 0), TINY).update_landmark((1, 0, 0), (1, 0, 0), np.ones(3)),
            "R",
        ),
        (lambda: MotionNoise(along_per_m=-1.0), "along_per_m"),
        (lambda: MotionNoise.from_mapping({"speed": 1.0}), "speed"),
        (lambda: predict_covariance(TINY, (0, 0, 0), (1, 0)), "goal"),
    ],
)
def test_bad_input_is_named(call, word: str) -> None:
    with pytest.raises(ValueError, match=word):
        call()


def test_predict_covariance_matches_the_filter_along_the_plan() -> None:
    start, goal = (0.0, 0.0, 0.0), (1.5, 1.0, -0.5)
    path = planned_poses(start, goal)
    assert np.allclose(path[0], start) and np.allclose(path[-1], goal)
    ekf = BasePoseEKF(start, TINY)
    for a, b in zip(path[:-1], path[1:], strict=True):
        ekf.predict(relative(a, b))
    P = predict_covariance(TINY, start, goal)
    assert np.allclose(P, ekf.covariance, rtol=1e-9, atol=1e-15)
    assert np.allclose(ekf.mean, goal, atol=1e-9)
    assert np.allclose(P, propagate_covariance(TINY, path, MotionNoise()))


def test_predict_covariance_grows_with_distance_and_rotates_with_the_drive() -> None:
    sizes = [np.trace(predict_covariance(TINY, (0, 0, 0), (d, 0, 0))[:2, :2]) for d in (1, 2, 5)]
    assert sizes[0] < sizes[1] < sizes[2]
    a = predict_covariance(TINY, (0, 0, 0), (2, 0, 0))
    b = predict_covariance(TINY, (0, 0, math.pi / 2), (0, 2, math.pi / 2))
    rot = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    assert np.allclose(rot @ a @ rot.T, b, atol=1e-12)


@pytest.mark.parametrize(("profile", "distance"), [("straight", 2.0), ("turn", 1.0), ("arc", 2.0)])
def test_nees_within_chi2_bounds_and_ellipse_coverage(profile: str, distance: float) -> None:
    runs = [simulate(s, distance, profile) for s in range(EVAL_SEED, EVAL_SEED + 300)]
    c = consistency(runs)
    assert c["anees_low"] <= c["anees"] <= c["anees_high"], c
    assert c["ellipse95_coverage"] >= 0.9, c


def test_one_reobservation_after_two_metres_below_one_centimetre() -> None:
    for seed in range(EVAL_SEED, EVAL_SEED + 40):
        run = simulate(seed, 2.0, reobserve=True)
        assert np.hypot(*run.error()[:2]) < 0.01, seed
        odometry_only = np.hypot(*run.error("odometry")[:2])
        assert np.trace(run.covariance[:2, :2]) < 0.01**2, (seed, odometry_only)


def test_identification_reproduces_the_packaged_noise() -> None:
    found = identify(40)
    ref = MotionNoise.load()
    for name in ("along_per_m", "heading_per_m", "heading_per_rad"):
        assert getattr(found, name) == pytest.approx(getattr(ref, name), rel=0.5), name
