"""Re-correction after the drive on rendered wrist views (docs/f3.md §3): the fit, its
refusals, the base-pose measurement and the grasp re-check. The ≥ 95 % claim over many
seeded trials is the benchmark's (python -m hardware.katana.f3_bench correct)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grasp.recheck import recheck_grasp
from grasp.uncertainty import Stance
from hardware.katana import f3_bench as bench
from hardware.katana.reach import KatanaReach
from perception.register import (
    REASONS,
    corrected_base,
    ekf_measurement,
    fuse_base_pose,
    register,
)


@pytest.fixture(scope="module")
def box_scene(box_model):
    from perception.geometry import CameraIntrinsics
    from sim_stubs.scene import Scene, SceneConfig

    mesh, _ = box_model
    with Scene(SceneConfig(mesh, textured=False), CameraIntrinsics.default(320, 240)) as s:
        yield s


@pytest.fixture(scope="module")
def planned(box_model, home):
    from grasp.planner import plan

    _, model = box_model
    stance = Stance(home.eta, home.base_from_arm, np.diag([0.01**2, 0.01**2, 1e-4]),
                    bench.MODEL_COVARIANCE)
    result = plan(model, table=bench.TABLE_HEIGHT, reach=KatanaReach.at_stance(stance))
    assert result.grasps, result.reason
    return result.grasps[0]


def _views(scene, model, home, error, rng, count=4, **kw):
    centre = model.points.mean(axis=0)
    cams = bench.wrist_views(home, centre, count, **kw)
    return bench.observe(scene, cams, home.eta + error, home.eta, centre, 0.0003, rng)


@pytest.mark.parametrize("seed, level", [(0, 0.01), (1, 0.03), (2, 0.05)])
def test_a_known_base_error_is_corrected_to_millimetres(box_scene, box_model, home, planned,
                                                        seed, level):
    _, model = box_model
    rng = np.random.default_rng(seed)
    heading = rng.uniform(-math.pi, math.pi)
    error = np.array([level * math.cos(heading), level * math.sin(heading),
                      math.radians(100 * level) * rng.choice([-1, 1])])
    trial = bench.correction_trial(box_scene, model, planned.pose, planned.f3, home, error,
                                   4, 0.0003, rng)
    assert trial.refused is None
    assert trial.before_m > 0.9 * level  # the error was there
    assert trial.after_m < 0.005 and trial.after_rad < math.radians(2.0)


def test_the_fit_becomes_the_base_pose_measurement(box_scene, box_model, home):
    from hardware.base.ekf import BasePoseEKF

    _, model = box_model
    error = np.array([0.004, -0.003, math.radians(0.4)])
    cloud = _views(box_scene, model, home, error, np.random.default_rng(5))
    reg = register(cloud, model)
    assert reg.ok, reg.message
    truth = home.eta + error
    implied = corrected_base(reg, home.eta)
    assert np.abs(implied[:2] - truth[:2]).max() < 0.001
    assert abs(implied[2] - truth[2]) < math.radians(0.1)
    m = ekf_measurement(reg, home.eta, bench.MODEL_COVARIANCE)
    np.testing.assert_allclose(m.pose, implied)
    prior = np.diag([0.01**2, 0.01**2, math.radians(1.0) ** 2])
    mean, cov = fuse_base_pose(home.eta, prior, m)
    assert np.all(np.linalg.eigvalsh(prior - cov) > 0)  # the fit informs every axis
    # the EKF's landmark form agrees for a small prior error
    ekf = BasePoseEKF(home.eta, prior)
    ekf.update_landmark(m.measured_in_base, m.landmark_in_map, m.R)
    assert np.abs(ekf.mean[:2] - mean[:2]).max() < 2e-4
    assert abs(ekf.mean[2] - mean[2]) < 1e-4
    np.testing.assert_allclose(ekf.covariance, cov, rtol=1e-3, atol=2e-10)


def test_fusing_a_pose_measurement_is_exact_in_one_step():
    prior = np.diag([0.05**2, 0.05**2, math.radians(5) ** 2])
    from perception.register import Measurement

    truth = np.array([0.1, 0.73, -1.4])
    m = Measurement(truth, np.eye(3) * 1e-12)
    mean, _ = fuse_base_pose(np.array([0.135, 0.765, -1.4 - math.radians(5)]), prior, m)
    np.testing.assert_allclose(mean, truth, atol=1e-8)


def test_a_body_of_revolution_is_refused_as_ambiguous(home):
    from perception.geometry import CameraIntrinsics
    from sim_stubs.scene import Scene, SceneConfig

    mesh, model = bench._scene_objects("cylinder")
    with Scene(SceneConfig(mesh, textured=False), CameraIntrinsics.default(320, 240)) as scene:
        cloud = _views(scene, model, home, np.array([0.02, -0.03, math.radians(3)]),
                       np.random.default_rng(0), 3)
    reg = register(cloud, model)
    assert not reg.ok and reg.reason == "ambiguous", reg.message
    with pytest.raises(ValueError, match="ambiguous"):
        ekf_measurement(reg, home.eta)


def test_a_half_seen_box_and_a_wrong_model_are_refused(box_scene, box_model, home):
    _, model = box_model
    error = np.array([0.02, -0.03, math.radians(3)])
    end_on = _views(box_scene, model, home, np.zeros(3), np.random.default_rng(1), 2,
                    spread=0.0, elevation=math.radians(5))  # the 30 × 60 mm end face, the top
    reg = register(end_on, model)  # would slide 6 mm along the box if accepted
    assert not reg.ok and reg.reason == "ambiguous", reg.message
    assert reg.reason in REASONS
    _, cylinder = bench._scene_objects("cylinder")
    full = _views(box_scene, model, home, error, np.random.default_rng(2))
    wrong = register(full, cylinder)
    assert not wrong.ok and wrong.reason in ("low_fitness", "high_rmse"), wrong.message
    few = register(full[:50], model)
    assert few.reason == "too_few_points"
    with pytest.raises(ValueError, match="observed cloud"):
        register(np.full((400, 3), np.nan), model)


def test_the_recheck_keeps_a_grasp_that_still_fits_and_replans_one_that_does_not(
        home, planned):
    moved = Stance(home.eta + [0.01, 0.0, math.radians(1.0)], home.base_from_arm,
                   np.eye(3) * 1e-6, bench.MODEL_COVARIANCE)
    keep = recheck_grasp(planned.pose, moved, KatanaReach.at_stance, planned.f3, 5.0)
    assert not keep.replan and keep.f3 < math.inf, keep.reason
    np.testing.assert_allclose(moved.map_from_arm @ keep.in_arm, keep.pose, atol=1e-12)
    assert KatanaReach(moved.map_from_arm).evaluate(keep.pose[None])[0] == 0.0
    away = Stance(home.eta + [0.0, 0.45, 0.0], home.base_from_arm)  # 45 cm further back
    gone = recheck_grasp(planned.pose, away, KatanaReach.at_stance, planned.f3)
    assert gone.replan and gone.reason
    strict = recheck_grasp(planned.pose, moved, KatanaReach.at_stance, 0.0, max_increase=0.0)
    assert strict.replan and "grew" in strict.reason
