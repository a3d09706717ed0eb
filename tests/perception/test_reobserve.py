"""The re-observation cloud from wrist RGB views (perception.reobserve), registered to the
model as the Correct stage does: rendered views (real MuJoCo, real pycolmap, real SGBM) of
the benchmark's set-up with a known base error."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from grasp.uncertainty import planar_pose  # noqa: E402
from hardware.katana import f3_bench as bench  # noqa: E402
from perception.cloud import Roi  # noqa: E402
from perception.geometry import CameraIntrinsics, InputError  # noqa: E402
from perception.register import corrected_base, register  # noqa: E402
from perception.reobserve import ReobserveError, partial_cloud  # noqa: E402
from sim_stubs.scene import Scene, SceneConfig  # noqa: E402

CAMERA = CameraIntrinsics.default(640, 480)


@pytest.fixture(scope="module")
def setup():
    """The benchmark's box on its table (map), the model, the nominal stance, 6 views."""
    mesh, model = bench._scene_objects("box")
    home = bench.home_stance()
    centre = model.points.mean(axis=0)
    return mesh, model, home, centre, bench.wrist_views(home, centre, 6)


def views_of(scene: Scene, cams: np.ndarray, error: np.ndarray, eta: np.ndarray) -> list:
    """RGB views from the true cameras while the robot believes they are at ``cams``."""
    moved = planar_pose(*(eta + error)) @ np.linalg.inv(planar_pose(*eta))
    lower = np.eye(4)
    lower[2, 3] = -bench.TABLE_HEIGHT
    return [scene.render(lower @ moved @ cam) for cam in cams]


@pytest.fixture(scope="module")
def textured(setup):
    with Scene(SceneConfig(setup[0], texture_size=2048), CAMERA) as scene:
        yield scene


@pytest.mark.parametrize("direction_deg, yaw_sign", [(200.0, -1.0), (60.0, 1.0)])
def test_rgb_cloud_registers_to_the_corrected_pose(setup, textured, direction_deg, yaw_sign):
    _, model, home, centre, cams = setup
    d = math.radians(direction_deg)
    error = np.array([0.03 * math.cos(d), 0.03 * math.sin(d), yaw_sign * math.radians(3.0)])
    images = views_of(textured, cams, error, home.eta)
    seen = partial_cloud(images, CAMERA, cams, Roi(tuple(centre), 0.15), bench.TABLE_HEIGHT)
    assert len(seen.cloud) >= 300 and 0.0 < seen.coverage <= 1.0
    # where the object was seen, in the believed map: its true place moved by the error
    moved = planar_pose(*home.eta) @ np.linalg.inv(planar_pose(*(home.eta + error)))
    believed = moved[:3, :3] @ centre + moved[:3, 3]
    assert np.linalg.norm(seen.object_centre[:2] - believed[:2]) < 0.05
    reg = register(seen.cloud.points, model)
    assert reg.ok, reg.message
    eta_true = home.eta + error
    fixed = corrected_base(reg, home.eta)
    # where the corrected pose puts the object vs where it is: what the hand would miss
    miss = planar_pose(*fixed) @ np.linalg.inv(planar_pose(*eta_true))
    assert np.linalg.norm(miss[:3, :3] @ centre + miss[:3, 3] - centre) < 0.005
    assert abs(fixed[2] - eta_true[2]) < math.radians(2.0)


def test_textureless_object_is_refused(setup):
    mesh, _, home, centre, cams = setup
    with Scene(SceneConfig(mesh, texture="none", texture_size=1024), CAMERA) as scene:
        images = views_of(scene, cams, np.array([0.01, -0.01, math.radians(1.0)]), home.eta)
    with pytest.raises(ReobserveError, match="too little texture") as caught:
        partial_cloud(images, CAMERA, cams, Roi(tuple(centre), 0.15), bench.TABLE_HEIGHT)
    assert caught.value.reason == "textureless"


def test_views_looking_elsewhere_are_not_covered(setup):
    _, _, _, centre, cams = setup
    images = [np.zeros((480, 640, 3), np.uint8)] * len(cams)
    away = Roi(tuple(centre + [0.0, 0.0, 1.0]), 0.1)  # a metre above the views' target
    with pytest.raises(ReobserveError, match="object not covered") as caught:
        partial_cloud(images, CAMERA, cams, away, bench.TABLE_HEIGHT)
    assert caught.value.reason == "not-covered"


def test_two_views_are_named_too_few(setup):
    _, _, _, centre, cams = setup
    images = [np.zeros((480, 640, 3), np.uint8)] * 2
    with pytest.raises(ReobserveError, match="too few views") as caught:
        partial_cloud(images, CAMERA, cams[:2], Roi(tuple(centre), 0.15), bench.TABLE_HEIGHT)
    assert caught.value.reason == "too-few-views"


@pytest.mark.parametrize("case, message", [
    ("one view", "2–6 views"),
    ("seven views", "2–6 views"),
    ("mismatched", "4 images but 3 poses"),
    ("nan pose", "pose of view 1 must be a finite"),
    ("not rigid", "pose of view 0 is not a rigid"),
    ("shape", "poses must be"),
    ("image size", "view 2 is"),
    ("table", "table_z must be a finite"),
    ("roi", "roi must be"),
])
def test_bad_input_is_named(setup, case, message):
    _, _, _, centre, cams = setup
    images = [np.zeros((480, 640, 3), np.uint8)] * 4
    poses = np.array(cams[:4])
    roi, table = Roi(tuple(centre), 0.15), bench.TABLE_HEIGHT
    if case == "one view":
        images, poses = images[:1], poses[:1]
    elif case == "seven views":
        images, poses = [images[0]] * 7, np.concatenate([poses, poses[:3]])
    elif case == "mismatched":
        poses = poses[:3]
    elif case == "nan pose":
        poses[1, 0, 3] = np.nan
    elif case == "not rigid":
        poses[0, :3, :3] *= 2.0
    elif case == "shape":
        poses = poses[:, :3, :]
    elif case == "image size":
        images = images[:2] + [np.zeros((240, 320, 3), np.uint8)] + images[3:]
    elif case == "table":
        table = float("nan")
    elif case == "roi":
        roi = (tuple(centre), 0.15)
    with pytest.raises(InputError, match=message):
        partial_cloud(images, CAMERA, poses, roi, table)
