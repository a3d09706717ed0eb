"""The pick geometry the world taught (docs/sim.md "What a pick must keep clear of"): the
Katana's move path, the hand's clearance of the object in the orbit views, straight drives
around the table."""

from __future__ import annotations

import math

import numpy as np
import pytest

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


def test_an_uncertain_base_pose_widens_the_route_but_not_its_goal() -> None:
    start, goal = (0.37, -0.115, 0.0), (1.0, -0.73, 1.57)  # round the corner leg
    sure = drive_route(start, goal, TABLE)
    unsure = drive_route(start, goal, TABLE, uncertainty=0.06)
    assert len(sure) == 2 and len(unsure) == 3 and unsure[-1] == sure[-1] == goal
    # the corner 6 cm farther out on both axes …
    assert abs(unsure[0][0] - sure[0][0]) == pytest.approx(0.06)
    assert abs(unsure[0][1]) - abs(sure[0][1]) == pytest.approx(0.06)
    # … and the goal, 33 cm from the table where the body turning sweeps 30 cm, reached
    # straight in along its heading from 15 cm before it, turned there
    pre = unsure[1]
    assert pre[2] == goal[2]
    assert math.dist(pre[:2], goal[:2]) == pytest.approx(0.15)
    assert math.atan2(goal[1] - pre[1], goal[0] - pre[0]) == pytest.approx(goal[2], abs=1e-6)
    for a, b in zip([start, *unsure[:-1]], unsure, strict=True):
        assert drive_clear(a, b, TABLE)


def test_a_move_with_motors_started_one_after_another() -> None:
    """The driver sends the five targets one by one: with a lag between motor starts
    the move is still a polyline that ends at the goal, and a later motor has not yet
    moved when the first one already has."""
    model = PickSettings().arm_model
    start, goal = np.zeros(5), np.array([[0.2, 0.2, 0.2, 0.2, 0.2]])
    early = geo.move_at(start, goal, model, 0.05, lag=0.05)[0]
    assert early[0] > 0.0 and early[4] == 0.0
    np.testing.assert_allclose(geo.move_at(start, goal, model, 1.0, lag=0.05)[0], goal[0])


def test_the_hand_points_cover_the_fingers_and_the_palm() -> None:
    """Fingertips, finger roots and the palm's back corners (not the tool point only)."""
    pts = geo.hand_points(np.eye(4)[None])[0]
    assert pts[:, 2].max() == geo.HAND_REACH and pts[:, 2].min() == -geo.PALM_BACK
    assert np.abs(pts[:, 0]).max() == geo.HAND_SPAN and np.abs(pts[:, 1]).max() == geo.HAND_WIDTH


def test_orbit_views_keep_the_hand_above_the_table_along_every_checked_path() -> None:
    s = PickSettings(base_from_plate=geo.xyz_yaw((0.10, 0.0, 0.237, 0.0)))
    table = TableSpec((1.0, 0.0, 0.43), (0.6, 0.8))
    target = np.array([0.9, 0.1, 0.45])
    from behaviors.stances import stance_around

    stance = stance_around(target, (0.0, 0.0, 0.0), s.standoff, 0.6, table)
    arm = geo.map_from_arm(stance, s.base_from_plate, s.arm_model)
    views = geo.views_in_reach(target, arm, s.tool_from_camera, s.arm_model, 8,
                               (s.orbit_min_distance, s.orbit_distance),
                               floor=float(target[2]) + s.orbit_floor, table=table,
                               path_from=s.home)
    assert views
    from hardware.katana.kinematics import forward_batch

    for v in views:
        for f, back, lag in geo.PATHS:
            q = (geo.move_at(np.asarray(v.joints)[None], s.home, s.arm_model, f, lag) if back
                 else geo.move_at(s.home, np.asarray(v.joints)[None], s.arm_model, f, lag))
            assert geo._clear_of(table, geo.hand_points(arm @ forward_batch(q, s.arm_model)),
                                 geo.HAND_MARGIN).all()
