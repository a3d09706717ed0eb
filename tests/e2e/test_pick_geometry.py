"""The pick geometry the world taught (docs/sim.md "What a pick must keep clear of"): the
Katana's move path, the hand's clearance of the object in the orbit views, straight drives
around the table."""

from __future__ import annotations

import numpy as np

from behaviors import geometry as geo
from behaviors.settings import PickSettings
from behaviors.work import TableSpec, drive_clear, drive_route

TABLE = TableSpec((1.0, 0.0, 0.40), (0.6, 0.8))


def test_a_katana_move_runs_each_motor_at_its_own_speed() -> None:
    model = PickSettings().arm_model
    start, goal = np.zeros(5), np.array([[0.2, 1.0, 0.0, 0.0, 0.0]])
    half = geo.move_at(start, goal, model, 0.5)[0]
    v = np.asarray(model.joint_velocity_limit)
    t_end = max(0.2 / v[0], 1.0 / v[1])
    assert half[1] == np.float64(min(1.0, 0.5 * t_end * v[1]))
    assert half[0] == min(0.2, 0.5 * t_end * v[0])  # joint 1 done early: not the straight line
    np.testing.assert_allclose(geo.move_at(start, goal, model, 1.0)[0], goal[0])


def test_orbit_views_keep_the_fingertips_clear_of_the_target() -> None:
    s = PickSettings(base_from_plate=geo.xyz_yaw((0.10, 0.0, 0.237, 0.0)))
    target = np.array([0.87, -0.115, 0.43])
    arm = geo.map_from_arm((0.40, -0.115, 0.0), s.base_from_plate, s.arm_model)
    views = geo.views_in_reach(target, arm, s.tool_from_camera, s.arm_model, 8, (0.12, 0.30),
                               floor=float(target[2]) + 0.03, path_from=s.home)
    assert views
    from hardware.katana.kinematics import forward

    for v in views:
        tool = arm @ forward(np.asarray(v.joints), s.arm_model)
        hand = geo.hand_points(tool[None])[0]
        assert np.linalg.norm(hand - target, axis=1).min() >= 0.11 - 1e-9


def test_drives_go_around_the_table() -> None:
    start, goal = (0.37, -0.115, 0.0), (1.0, -0.73, 1.57)
    assert not drive_clear(start, goal, TABLE)  # the straight line passes the corner leg
    route = drive_route(start, goal, TABLE)
    assert len(route) == 2 and route[-1] == goal
    assert drive_clear(start, route[0], TABLE) and drive_clear(route[0], goal, TABLE)
    assert drive_route((0.0, 0.0, 0.0), (0.37, -0.115, 0.0), TABLE) == [(0.37, -0.115, 0.0)]
