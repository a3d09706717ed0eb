"""Each stage behaviour on its own, ticked like the daemon ticks it, against the real arm
node on the Katana emulator: success, failure, timeout, cancel mid-flight, double cancel."""

from __future__ import annotations

import numpy as np
import py_trees
import pytest
from py_trees.common import Access, Status

from behaviors import stages as st
from behaviors.geometry import map_from_arm
from behaviors.orbit import Orbit
from behaviors.stage import StageTimeout
from behaviors.task import PickTask
from behaviors.work import PlannedGrasp
from grasp import make_shape

AWAY = (0.5, 1.2, -1.0, -0.5, 0.3)  # rad, a pose some way from home


def put(ctx, **values):
    bb = py_trees.blackboard.Client(name="test-writer", namespace=ctx.ns)
    for key, value in values.items():
        bb.register_key(key=key, access=Access.WRITE)
        bb.set(key, value)


def read(ctx, key):
    bb = py_trees.blackboard.Client(name="test-reader", namespace=ctx.ns)
    bb.register_key(key=key, access=Access.READ)
    return bb.get(key)


def move_away(io, tick, ctx):
    out = io.arm_move(AWAY, 20.0)
    from app.harness import wait_until

    wait_until(out.done, 30.0, "move away")
    assert out.outcome().ok, out.outcome()


def test_go_home_succeeds(ctx, io, tick):
    move_away(io, tick, ctx)
    home = st.GoHome(ctx)
    assert tick(home) == Status.SUCCESS
    assert np.allclose(io.arm_state()["joints"], ctx.settings.home, atol=0.02)


def test_timeout_cancels_the_motion_and_names_it(ctx, io, tick):
    move_away(io, tick, ctx)
    home = st.GoHome(ctx)
    timed = StageTimeout(ctx, "home", home, 0.05)
    assert tick(timed) == Status.FAILURE
    assert read(ctx, "failure")["code"] == "timeout"
    assert home.cancels == 1
    assert home.status == Status.INVALID


def test_cancel_mid_flight_and_double_cancel(ctx, io, tick):
    move_away(io, tick, ctx)
    home = st.GoHome(ctx)
    home.tick_once()
    assert home.status == Status.RUNNING
    home.stop(Status.INVALID)
    home.stop(Status.INVALID)  # second cancel: nothing more is sent
    home.cancel()
    assert home.cancels == 1
    from app.harness import wait_until

    wait_until(lambda: not io.arm_state()["moving"], 10.0, "arm still after cancel")
    assert not np.allclose(io.arm_state()["joints"], ctx.settings.home, atol=0.02)


def test_approach_fails_unreachable_without_moving(ctx, io, tick):
    pose = np.eye(4)
    pose[:3, 3] = (3.0, 0.0, 0.2)
    put(ctx, grasp=PlannedGrasp(pose, 0.03, 1.0, (0.0,) * 5), pose=(0.0, 0.0, 0.0),
        excluded=[])
    before = io.arm_state()["seq"]
    approach = st.Approach(ctx)
    assert tick(approach) == Status.FAILURE
    assert read(ctx, "failure")["code"] == "unreachable"
    assert len(read(ctx, "excluded")) == 1
    assert io.arm_state()["seq"] >= before and not io.arm_state()["moving"]


def test_empty_close_is_a_failed_grasp(ctx, io, tick):
    pose = _reachable_grasp_pose(ctx)
    put(ctx, grasp=PlannedGrasp(pose, 0.03, 1.0, (0.0,) * 5), pose=(0.0, 0.0, 0.0),
        excluded=[], holding=False)
    close = st.CloseGripper(ctx)
    assert tick(close, timeout=60.0) == Status.FAILURE
    assert read(ctx, "failure")["code"] == "grasp_empty"
    assert len(read(ctx, "excluded")) == 1


def test_orbit_without_camera_says_so(ctx, tick):
    put(ctx, target=np.array([0.32, 0.0, 0.1]), pose=(0.0, 0.0, 0.0), orbit_round=0)
    orbit = Orbit(ctx)
    assert tick(orbit) == Status.FAILURE
    failure = read(ctx, "failure")
    assert failure["code"] == "camera_absent" and "camera" in failure["message"]


def test_estop_gate_refuses_motion(ctx, io, tick):
    io.gate.engage()
    try:
        home = st.GoHome(ctx)
        assert tick(home) == Status.FAILURE
        assert read(ctx, "failure")["code"] == "estop"
    finally:
        io.gate.release()


def test_range_check_before_sending(io):
    out = io.arm_move((0.0, 3.0, 0.0, 0.0, 0.0), 5.0)
    assert out.done() and out.outcome().code == "out_of_range"
    assert "joint 2" in out.outcome().message
    assert io.arm_move((np.nan,) * 5, 5.0).outcome().code == "out_of_range"


def _box_cloud(offset):
    c = make_shape("box")
    return np.array(c.points) + offset, np.array(c.normals)


def _reachable_grasp_pose(ctx):
    from behaviors.work import plan_grasps

    pts, nrm = _box_cloud([0.32, 0.0, 0.05])
    arm = map_from_arm((0, 0, 0), ctx.settings.base_from_plate, ctx.settings.arm_model)
    return plan_grasps(pts, nrm, 0.05, arm, [], 3, 0.08, 0.1, None, None,
                       lambda f, m: None)[0].pose


def test_plan_grasp_in_a_worker(ctx, tick):
    put(ctx, cloud=_box_cloud([0.32, 0.0, 0.05]), pose=(0.0, 0.0, 0.0),
        target=np.array([0.32, 0.0, 0.08]), excluded=[])
    plan = st.PlanGrasp(ctx)
    assert tick(plan, timeout=120.0) == Status.SUCCESS
    grasp = read(ctx, "grasp")
    assert np.linalg.norm(grasp.pose[:3, 3] - [0.32, 0.0, 0.08]) < 0.05


def test_plan_grasp_out_of_reach_fails(ctx, tick):
    put(ctx, cloud=_box_cloud([1.5, 0.0, 0.05]), pose=(0.0, 0.0, 0.0),
        target=np.array([1.5, 0.0, 0.08]), excluded=[])
    plan = st.PlanGrasp(ctx)
    assert tick(plan, timeout=120.0) == Status.FAILURE
    assert read(ctx, "failure")["code"] == "no_grasp"


def test_plan_cancel_mid_flight_kills_the_worker(ctx):
    put(ctx, cloud=_box_cloud([0.32, 0.0, 0.05]), pose=(0.0, 0.0, 0.0),
        target=np.array([0.32, 0.0, 0.08]), excluded=[])
    plan = st.PlanGrasp(ctx)
    plan.tick_once()
    assert plan.status == Status.RUNNING
    job = plan._pending
    plan.stop(Status.INVALID)
    plan.stop(Status.INVALID)
    assert plan.cancels == 1 and job.outcome().code == "canceled"
    from app.harness import wait_until

    wait_until(lambda: not job._proc.is_alive(), 10.0, "planner process ended")


def test_build_model_fails_on_blank_images(ctx, tick):
    from behaviors.geometry import camera_pose
    from hardware.camera.client import Frame
    from hardware.camera.keys import Intrinsics

    intr = Intrinsics(320, 240, 300.0, 300.0, 159.5, 119.5)
    arm = map_from_arm((0, 0, 0), ctx.settings.base_from_plate, ctx.settings.arm_model)
    images = [(f"v{i}.png", Frame(np.full((240, 320, 3), 128, np.uint8), intr, 0.0),
               camera_pose((0.1 * i, 1.5, -1.0, -0.8, 0.0), arm, ctx.settings.tool_from_camera,
                           ctx.settings.arm_model), 0) for i in range(4)]
    put(ctx, images=images, target=np.array([0.32, 0.0, 0.08]))
    model = st.BuildModel(ctx)
    assert tick(model, timeout=120.0) == Status.FAILURE
    failure = read(ctx, "failure")
    assert failure["code"] == "model_failed" and failure["message"]


@pytest.mark.parametrize("place", [None, (0.30, 0.10, 0.05)])
def test_place_without_and_with_a_place(ctx, io, tick, place):
    pose = _reachable_grasp_pose(ctx)
    task = PickTask("t", "r", np.array([0.32, 0.0, 0.08]),
                    None if place is None else np.array(place))
    put(ctx, task=task, grasp=PlannedGrasp(pose, 0.03, 1.0, (0.0,) * 5), pose=(0, 0, 0),
        target=np.array([0.32, 0.0, 0.08]), holding=True)
    placing = st.Place(ctx)
    status = tick(placing, timeout=60.0)
    if place is None:
        assert status == Status.SUCCESS and read(ctx, "holding") is True
    else:
        assert status == Status.SUCCESS and read(ctx, "holding") is False


def test_stop_pose_chosen_with_the_grasp_around_a_known_table():
    """With the table known, the base's stop pose comes from grasp.stance (docs/f3.md):
    the base disc clear of the table, the grasp reachable from there with F3 at it."""
    from behaviors.geometry import xyz_yaw
    from behaviors.work import MIN_LIFT, TableSpec, plan_with_stance
    from hardware.katana.kinematics import mount_pose
    from hardware.katana.model import default_model

    at = np.array([1.04, -0.115, 0.40])
    pts, nrm = _box_cloud(at)
    base_from_arm = xyz_yaw((0.1, 0.0, 0.237, 0.0)) @ mount_pose(default_model())
    eta, grasps = plan_with_stance(pts, nrm, TableSpec((1.0, 0.0, 0.40), (0.6, 0.8)),
                                   (0.0, 0.0, 0.0), np.diag([1e-4] * 3), base_from_arm, at,
                                   np.eye(3) * 0.003 ** 2, [], 3, 0.08, MIN_LIFT, None,
                                   lambda f, m: None)
    outside_x = abs(eta[0] - 1.0) - 0.3 - 0.30
    outside_y = abs(eta[1] - 0.0) - 0.4 - 0.30
    assert max(outside_x, outside_y) >= 0.0  # the base disc (0.30 m) is off the table
    assert grasps and np.linalg.norm(grasps[0].pose[:3, 3] - at) < 0.1


def test_orbit_flies_views_and_takes_images(hub, arm, settings, tick, tmp_path):
    """The orbit with a real camera node (VideoCapture on an image sequence) on the same
    Zenoh network: each view is flown by the arm node, one image per view, tagged with
    the camera pose of the joints reached."""
    import dataclasses
    import uuid

    import cv2

    from app.gate import Gate
    from app.robot_io import RobotIO
    from behaviors.stage import Context
    from hardware.camera.keys import Intrinsics
    from hardware.camera.node import CameraNode, VideoSource

    for i in range(2):
        cv2.imwrite(str(tmp_path / f"f_{i:03d}.png"), np.full((48, 64, 3), 60 * i, np.uint8))
    camera = CameraNode(VideoSource(str(tmp_path / "f_%03d.png")),
                        Intrinsics(64, 48, 60.0, 60.0, 31.5, 23.5), hub[0], arm.robot)
    camera.start()
    gate = Gate(("arm",))
    gate.set_health("arm", True)
    io = RobotIO(hub[0], arm.robot, settings.arm_model, gate, base=False, camera=True)
    try:
        from app.harness import wait_until

        wait_until(lambda: io.arm_state() is not None, 10.0, "arm state")
        quick = dataclasses.replace(settings, orbit_views_per_stance=3, min_views=3)
        ctx = Context(io, quick, f"/orbit_{uuid.uuid4().hex[:6]}")
        put(ctx, target=np.array([0.32, 0.0, 0.08]), pose=(0.0, 0.0, 0.0), orbit_round=0)
        orbit = Orbit(ctx)
        assert tick(orbit, timeout=120.0) == Status.SUCCESS, read(ctx, "failure")
        images = read(ctx, "images")
        assert len(images) == 3 and read(ctx, "orbit_round") == 1
        for _, frame, cam, stance in images:
            assert stance == 0  # no base: one stance
            assert frame.image.shape == (48, 64, 3)
            look = np.array([0.32, 0.0, 0.08]) - cam[:3, 3]
            assert look @ cam[:3, 2] / np.linalg.norm(look) > np.cos(np.radians(10))
    finally:
        io.close()
        camera.close()
