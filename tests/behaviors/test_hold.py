"""How far off its centre of mass a planned grasp holds the object (behaviors.work
hold_torques, docs/app.md "Plan"): the planner's own grasps on a constructed box."""

from __future__ import annotations

import numpy as np

from behaviors.work import ASSUMED_DENSITY, MAX_HOLD_TORQUE, PICK_PLANNER, hold_torques
from grasp import OrientedCloud, make_shape, plan


def test_the_hold_torque_is_the_solid_s_weight_times_its_lever_about_the_pads_line():
    c = make_shape("box")
    result = plan(OrientedCloud(np.asarray(c.points), np.asarray(c.normals)), PICK_PLANNER,
                  table=float(np.min(np.asarray(c.points)[:, 2])), top=200)
    torques = hold_torques(result)
    assert len(torques) == len(result.grasps) and (torques >= 0).all()
    solid = result.model.solid_centres
    mass = ASSUMED_DENSITY * len(solid) * result.model.voxel_size ** 3
    for g, t in zip(result.grasps, torques, strict=True):
        lever = solid.mean(axis=0) - g.contact_point
        x = g.pose[:3, 0]
        # the lever's part across the pads' line, horizontal, times the weight
        across = lever - (lever @ x) * x
        expected = mass * 9.81 * abs(np.cross(across, [0.0, 0.0, -1.0]) @ x)
        assert abs(t - expected) < 1e-9
    # a box held through its middle and one held by its end are told apart
    assert torques.min() < MAX_HOLD_TORQUE < torques.max()
