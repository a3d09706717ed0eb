"""The orbit's stance choice (behaviors/orbit_plan.py): pure geometry, no robot."""

from __future__ import annotations

import math

import numpy as np

from behaviors.geometry import xyz_yaw
from behaviors.orbit_plan import BASE_CLEARANCE, facing_stance, plan_orbit
from behaviors.settings import PickSettings
from behaviors.work import TableSpec

TABLE = TableSpec((1.0, 0.0, 0.40), (0.6, 0.8))
MOUNT = (0.10, 0.0, 0.237, 0.0)  # the simulated robot's plate in base_link (m, rad)


def _gap(xy: tuple[float, float], table: TableSpec) -> float:
    out = np.maximum(np.abs(np.asarray(xy) - table.center[:2]) - np.asarray(table.size) / 2, 0)
    return float(np.linalg.norm(out))


def test_a_facing_stance_is_the_nearest_pose_clear_of_the_table_and_faces_the_target():
    target = np.array([0.85, -0.1, 0.43])
    pose = facing_stance(target, math.pi, TABLE)
    assert pose is not None
    assert _gap(pose[:2], TABLE) >= BASE_CLEARANCE - 1e-9
    assert _gap((pose[0] + 0.02, pose[1]), TABLE) < BASE_CLEARANCE  # no farther than needed
    assert math.isclose(pose[1], -0.1, abs_tol=1e-9)
    assert math.isclose(abs(pose[2]), 0.0, abs_tol=1e-9)  # facing +x, towards the target
    assert facing_stance(target, math.pi, TableSpec((1.0, 0.0, 0.4), (9.0, 9.0))) is None


def _plan(target, table=TABLE, start=(0.0, 0.0, 0.0)):
    s = PickSettings(base_from_plate=xyz_yaw(MOUNT))
    return plan_orbit(np.asarray(target), start, table, s.base_from_plate, s.tool_from_camera,
                      s.arm_model, (s.orbit_min_distance, s.orbit_distance),
                      target[2] + s.orbit_floor, s.home, 4)


def test_the_orbit_stances_see_the_target_from_more_than_half_around():
    target = (0.85, -0.12, 0.43)  # near the edge the robot starts at, right of centre
    plan = _plan(target)
    assert 2 <= len(plan) <= 4
    for stance in plan:
        assert _gap(stance.pose[:2], TABLE) >= BASE_CLEARANCE - 1e-9
        assert math.hypot(stance.pose[0] - target[0], stance.pose[1] - target[1]) <= 0.85
    azimuths = np.concatenate([st.azimuths for st in plan])
    bins = np.unique(np.floor(np.mod(azimuths, 2 * math.pi) / math.radians(45.0)))
    assert len(bins) >= 5  # the sides a two-finger grasp closes on, not only the front
    first = plan[0].pose
    assert all(math.dist(first[:2], (0, 0)) <= math.dist(st.pose[:2], (0, 0)) + 1e-9
               for st in plan)


def test_a_target_out_of_reach_from_every_side_gets_no_stance():
    table = TableSpec((2.0, 0.0, 0.40), (2.0, 2.0))
    assert _plan((2.0, 0.0, 0.43), table) == []
