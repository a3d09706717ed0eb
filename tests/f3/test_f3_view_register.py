"""Re-correction from the wrist RGB views themselves (perception.view_register, docs/f3.md
§8): views the arm really takes from one stance (±30° of bearing, the object off the
image centre) after a known base error. The ≥ 95 % claim over many seeded trials is the
benchmark's (python -m hardware.katana.f3_bench correct --source views)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hardware.katana import f3_bench as bench
from perception.geometry import InputError
from perception.register import REASONS, ekf_measurement
from perception.view_register import ViewRegistrationOptions, register_views

ERROR = np.array([0.021, -0.021, math.radians(-3.0)])  # 3 cm, 3°


@pytest.fixture(scope="module")
def looked(box_model, home):
    """Six reachable RGB views after the base stopped off by ERROR (believed at home)."""
    from perception.geometry import CameraIntrinsics
    from sim_stubs.scene import Scene, SceneConfig

    mesh, model = box_model
    camera = CameraIntrinsics.default(640, 480)
    cams = bench.reachable_views(home, model.points.mean(axis=0), 6,
                                 np.random.default_rng(4))
    config = SceneConfig(mesh, textured=True, texture_size=1024, seed=0)
    with Scene(config, camera) as scene:
        images = bench.render_views(scene, cams, home.eta + ERROR, home.eta, bench.FK_NOISE,
                                    np.random.default_rng(5))
    return images, camera, cams


def test_the_model_registered_to_reachable_views_gives_the_base_error(looked, box_model,
                                                                       home):
    images, camera, cams = looked
    _, model = box_model
    # the search range cut to what a 3 cm / 3° error needs, to keep the test short
    reg = register_views(images, camera, cams, model, bench.TABLE_HEIGHT,
                         ViewRegistrationOptions(max_shift=0.06))
    assert reg.ok, reg.message
    truth = home.eta + ERROR
    m = ekf_measurement(reg, home.eta, bench.MODEL_COVARIANCE)
    # the hand's error in the arm frame after the correction: within 5 mm / 2°
    after = bench.hand_error(_at_object(model), m.pose, truth, home.base_from_arm)
    before = bench.hand_error(_at_object(model), home.eta, truth, home.base_from_arm)
    assert before[0] > 0.015  # the error was there
    assert after[0] < 0.005 and after[1] < math.radians(2.0), (after, reg.message)
    sigma = np.sqrt(np.diag(reg.covariance))
    assert np.isfinite(sigma).all() and sigma[1:].max() < 0.0015


def test_views_of_another_object_or_bad_input_are_refused(looked):
    images, camera, cams = looked
    _, cylinder = bench._scene_objects("cylinder")
    wrong = register_views(images, camera, cams, cylinder, bench.TABLE_HEIGHT,
                           ViewRegistrationOptions(max_shift=0.05, starts=3))
    assert not wrong.ok and wrong.reason in REASONS, wrong.message
    with pytest.raises(ValueError, match="refused"):
        ekf_measurement(wrong, np.zeros(3))
    with pytest.raises(InputError, match="views"):
        register_views(images[:1], camera, cams[:1], cylinder, bench.TABLE_HEIGHT)
    with pytest.raises(InputError, match="one per view"):
        register_views(images, camera, cams[:3], cylinder, bench.TABLE_HEIGHT)


def _at_object(model) -> np.ndarray:
    """A grasp frame at the model's centre (map): where the hand must go."""
    pose = np.eye(4)
    pose[:3, 3] = model.points.mean(axis=0)
    return pose
