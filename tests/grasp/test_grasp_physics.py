"""The physics lift test on two objects (real MuJoCo): the planner's top grasp lifts them.

One short run: the seed paper's box and a lying rod near 10 mm, each settled on the table,
seen as the robot sees it, planned, lifted 10 cm and shaken.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from grasp.planner import plan  # noqa: E402
from sim_stubs.physics import OBJECTS, hand_mjcf, object_mjcf, sample_surface  # noqa: E402
from sim_stubs.physics.lift import LiftScene  # noqa: E402
from sim_stubs.physics.view import robot_cloud  # noqa: E402


def test_object_set_covers_the_classes():
    assert len(OBJECTS) >= 24
    categories = {o.category for o in OBJECTS.values()}
    assert {"low", "near-opening", "near-10mm", "curved", "handle", "heavy-head", "tool",
            "lying-cylinder", "wedge", "tall-narrow", "thin-plate", "box", "L/T"} <= categories
    for obj in OBJECTS.values():
        assert 0.01 < obj.mass() < 1.0, obj.name


def test_surface_samples_lie_on_the_outside_and_the_mjcf_compiles():
    import mujoco

    cloud = sample_surface(OBJECTS["notched-box"], 4000, seed=1)
    # no sample inside the notch (|y| < 10 mm, z > 35 mm) or inside the union
    p = cloud.points
    assert not ((np.abs(p[:, 1]) < 0.0099) & (p[:, 2] > 0.0351)).any()
    assert p[:, 2].min() >= -1e-9 and p[:, 2].max() <= 0.060 + 1e-9
    from sim_stubs.physics.mjcf import scene_xml

    model = mujoco.MjModel.from_xml_string(
        scene_xml(object_mjcf(OBJECTS["mug"]), hand_mjcf(squeeze=10.0)))
    assert model.nu == 2 and model.nmocap == 1


@pytest.mark.parametrize("name", ["paper-box", "cylinder-lying"])
def test_planned_grasp_lifts_the_object(name):
    obj = OBJECTS[name]
    scene = LiftScene(obj, yaw=0.4, squeeze=25.0, friction=0.8)
    pose = scene.settle()
    cloud = robot_cloud(obj, pose, seed=3)
    assert cloud.points[:, 2].min() >= 0.004  # the table cut; no bottom seen
    result = plan(cloud, table=0.0, top=1)
    assert result.grasps, result.reason
    outcome = scene.lift(result.grasps[0].pose, result.grasps[0].width)
    assert outcome.held, outcome
    assert outcome.height > 0.07
