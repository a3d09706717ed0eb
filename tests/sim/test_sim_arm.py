"""The arm and the hand in the world follow the Katana emulator, driven by the real driver
over a pty: forward kinematics against hand-computed numbers (docs/sim.md, "The arm"),
the gripper stopping at an object's width and closing fully when empty, and a collision
with the table crashing the motor that drives the arm into it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_stubs.world import arm
from sim_stubs.world.config import ARM_MOUNT, TableSpec, WorldConfig

from .conftest import SMALL_TEXTURES, run_until, settled


def _down_at(rho: float, z: float) -> np.ndarray:
    """Joints (rad) that put the tool at (rho, 0, z) in the arm frame, pointing straight
    down with its closing axis along −x (elbow up; two-link inverse kinematics)."""
    wz = z + arm.TOOL_LENGTH
    l1, l2 = arm.UPPER_ARM, arm.FOREARM
    q3 = -math.acos((rho**2 + wz**2 - l1**2 - l2**2) / (2 * l1 * l2))
    q2 = math.atan2(wz, rho) - math.atan2(l2 * math.sin(q3), l1 + l2 * math.cos(q3))
    return np.array([0.0, q2, q3, q2 + q3 + math.pi / 2, math.pi / 2])


DOWN = _down_at(0.3143, -0.2982)
"""The hand straight down 0.314 m in front of the shoulder, 0.298 m below it."""
ABOVE = _down_at(0.3143, -0.2982 + 0.08)
"""The same, 8 cm higher."""
DESCENT = np.array([_down_at(0.3143, -0.2982 + 0.08 * (1 - k / 8)) for k in range(9)])
"""Waypoints from ABOVE straight down to DOWN."""
PAD_CLEARANCE = 0.045
"""m between the table top and the grasp origin in the DOWN pose (fingertips 15 mm above)."""


def _map_tool(q: np.ndarray) -> np.ndarray:
    pose = arm.forward(q)
    pose[:3, 3] += np.array(ARM_MOUNT) + [0.0, 0.0, arm.SHOULDER_HEIGHT]
    return pose


def _table_under(q: np.ndarray, object_offset: float = 0.0) -> WorldConfig:
    """A table whose top is PAD_CLEARANCE below the tool of `q` (base at the origin; the
    table from x = 0.28 m, clear of the base turning on the spot, to 0.475 m beyond the
    tool), the box standing under the tool (shifted by `object_offset` m along map x)."""
    tool = _map_tool(q)[:3, 3]
    top = float(tool[2] - PAD_CLEARANCE)
    near, far = 0.28, float(tool[0]) + 0.475
    return WorldConfig(table=TableSpec(((near + far) / 2, 0.0, top), (far - near, 0.8)),
                       object_pose=(float(tool[0] + object_offset), float(tool[1]), 0.0),
                       texture_size=SMALL_TEXTURES)


@pytest.mark.parametrize(("q", "position", "approach", "closing"), [
    # stretched out along +x: L1 + L2 + L3 + L4 = 0.190 + 0.139 + 0.1473 + 0.166
    ((0, 0, 0, 0, 0), (0.6423, 0, 0), (1, 0, 0), (0, 1, 0)),
    # straight up
    ((0, math.pi / 2, 0, 0, 0), (0, 0, 0.6423), (0, 0, 1), (0, 1, 0)),
    # pan 90°, elevations e1 = 0.5, e2 = −0.5, e3 = −1.0 rad:
    # ρ = 0.329 cos 0.5 + 0.3133 cos 1.0 = 0.458001, z = 0.051 sin 0.5 − 0.3133 sin 1.0
    # = −0.239182; roll 0.3 turns the closing axis (−1, 0, 0) by −0.3 about the approach
    ((math.pi / 2, 0.5, -1.0, 0.5, 0.3), (0, 0.458001, -0.239182), (0, 0.540302, -0.841471),
     (-0.955336, -0.248672, -0.159670)),
])
def test_the_tool_frame_follows_the_commanded_joints(rig, q, position, approach, closing):
    far_table = WorldConfig(table=TableSpec((2.5, 0.0, 0.4)), texture_size=SMALL_TEXTURES)
    driver, firmware, world, coupling = rig(far_table)
    driver.move_joints(q, wait=False)
    run_until(coupling, settled(coupling, firmware))
    tool_in_arm = np.linalg.inv(world.arm_frame_pose()) @ world.tool_pose()
    np.testing.assert_allclose(tool_in_arm[:3, 3], position, atol=3e-4)
    np.testing.assert_allclose(tool_in_arm[:3, 2], approach, atol=1e-3)
    np.testing.assert_allclose(tool_in_arm[:3, 0], closing, atol=1e-3)
    np.testing.assert_allclose(driver.read_joints(), q, atol=1e-3)
    assert coupling.stats.crashes == 0


def test_the_arm_frame_stands_on_the_base_at_its_mount(rig):
    _, _, world, coupling = rig()
    coupling.sync()
    frame = world.arm_frame_pose()
    np.testing.assert_allclose(frame[:3, 3], [ARM_MOUNT[0], 0.0, ARM_MOUNT[2] + 0.2015],
                               atol=1e-9)
    np.testing.assert_allclose(frame[:3, :3], np.eye(3), atol=1e-9)


def _close_gripper(rig, config: WorldConfig):
    driver, firmware, world, coupling = rig(config)
    driver.move_joints(ABOVE, wait=False)  # over the object, then straight down around it
    run_until(coupling, settled(coupling, firmware))
    driver.follow_trajectory(np.linspace(0.0, 4.0, len(DESCENT)), DESCENT, wait=False)
    run_until(coupling, settled(coupling, firmware))
    assert coupling.stats.crashes == 0
    driver.gripper(close=True, wait=False)
    run_until(coupling, settled(coupling, firmware, rounds=30))
    return driver, firmware, world, coupling


def test_the_gripper_stops_at_the_object_and_its_encoder_says_so(rig):
    driver, firmware, world, coupling = _close_gripper(rig, _table_under(DOWN))
    opening = world.opening()
    assert 0.027 < opening <= 0.0301  # the 30 mm box, pads squeezed less than 1.5 mm each
    encoder = driver.read_encoders()[5]
    assert abs(encoder - arm.encoder_from_opening(opening)) < 300  # ≈ 0.3 mm
    assert world.held()
    assert coupling.stats.blocks >= 1 and coupling.stats.crashes == 0
    driver.gripper(close=False, wait=False)
    run_until(coupling, settled(coupling, firmware, rounds=30))
    assert driver.read_encoders()[5] == arm.GRIPPER_OPEN_ENCODER
    assert world.opening() > 0.049 and not world.held()


def test_an_empty_gripper_closes_fully(rig):
    driver, firmware, world, coupling = _close_gripper(rig, _table_under(DOWN, 0.20))
    assert driver.read_encoders()[5] == arm.GRIPPER_CLOSED_ENCODER
    assert world.opening() < 0.0005
    assert coupling.stats.blocks == 0


def test_driving_the_hand_into_the_table_crashes_the_shoulder(rig):
    driver, firmware, world, coupling = rig(_table_under(DOWN, 0.20))
    driver.move_joints(DOWN, wait=False)
    run_until(coupling, settled(coupling, firmware))
    assert coupling.stats.crashes == 0
    lower = DOWN.copy()
    lower[1] = 0.0  # the shoulder down: the fingertips would end 6 cm inside the table
    driver.move_joints(lower, wait=False)
    run_until(coupling, lambda: coupling.stats.crashes > 0, deadline=20.0)
    run_until(coupling, lambda: driver.read_flags()[1] == 40, deadline=5.0)
    assert {c.motor for c in coupling.stats.last_collisions} == {1}
    assert any(c.other_geom.startswith("table") for c in coupling.stats.last_collisions)
    stopped_at = driver.read_joints()[1]
    assert stopped_at > lower[1] + 0.05  # it stopped on contact, far from its target
    run_until(coupling, settled(coupling, firmware))
    assert driver.read_joints()[1] == pytest.approx(stopped_at, abs=1e-4)


@pytest.mark.parametrize("squeeze", [10.0, 0.02])
def test_a_lifted_object_is_carried_or_slips_by_the_physics(rig, squeeze):
    driver, firmware, world, coupling = _close_gripper(rig, _table_under(DOWN))
    closed_on = driver.read_encoders()[5]
    z0 = world.object_pose()[0][2]
    with world.lock:
        world.set_squeeze(squeeze)
    driver.follow_trajectory(np.linspace(0.0, 4.0, len(DESCENT)), DESCENT[::-1], wait=False)
    run_until(coupling, settled(coupling, firmware, rounds=40))
    lifted = world.object_pose()[0][2] - z0
    if squeeze > 1.0:
        assert lifted == pytest.approx(0.08, abs=0.01) and world.held()
        assert abs(driver.read_encoders()[5] - closed_on) < 400
        # the encoder reads where the fingers really are
        assert abs(driver.read_encoders()[5] - arm.encoder_from_opening(world.opening())) < 400
    else:  # too weak: the box stays on the table, the hand holds nothing …
        assert abs(lifted) < 0.005 and not world.held()
        # … and the gripper's motor closes on once the box has left both pads, so the
        # encoder the driver reads says the hand is empty (the fingers do not stay
        # blocked at the box's width)
        run_until(coupling, settled(coupling, firmware, rounds=40))
        assert driver.read_encoders()[5] < closed_on - 5000
        assert coupling.stats.last_block is None
    assert coupling.stats.crashes == 0


def test_a_finger_landing_on_the_object_crashes_the_arm(rig):
    driver, firmware, world, coupling = rig(_table_under(DOWN, 0.022))  # box under a finger
    driver.move_joints(ABOVE, wait=False)
    run_until(coupling, settled(coupling, firmware))
    assert coupling.stats.crashes == 0
    driver.follow_trajectory(np.linspace(0.0, 4.0, len(DESCENT)), DESCENT, wait=False)
    run_until(coupling, lambda: coupling.stats.crashes > 0)
    run_until(coupling, lambda: 40 in driver.read_flags())
    assert any(c.other_geom.startswith("object") for c in coupling.stats.last_collisions)
    assert not world.held()


def test_a_held_object_is_carried_by_the_base_and_placed(rig):
    from sim_stubs.base import PioneerEmulator

    driver, firmware, world, coupling = _close_gripper(rig, _table_under(DOWN))
    base = PioneerEmulator(seed=0, realtime=False)
    try:
        coupling.attach_base(base)
        lift = (np.linspace(0.0, 4.0, len(DESCENT)), DESCENT[::-1])
        driver.follow_trajectory(*lift, wait=False)
        run_until(coupling, settled(coupling, firmware, rounds=30))
        base.set_velocity(0.0, 0.3)  # type: ignore[attr-defined]  # turn on the spot
        run_until(coupling, lambda: base.true_pose()[2] > 0.3)
        base.set_velocity(0.0, 0.0)  # type: ignore[attr-defined]
        run_until(coupling, lambda: base.velocity() == (0.0, 0.0))  # type: ignore[attr-defined]
        assert world.held()
        driver.follow_trajectory(np.linspace(0.0, 4.0, len(DESCENT)), DESCENT, wait=False)
        run_until(coupling, settled(coupling, firmware, rounds=30))
        driver.gripper(close=False, wait=False)
        run_until(coupling, settled(coupling, firmware, rounds=30))
        driver.follow_trajectory(*lift, wait=False)
        run_until(coupling, settled(coupling, firmware, rounds=30))
        theta = base.true_pose()[2]
        tool = _map_tool(DOWN)[:3, 3]  # where the hand put it down: the grasp point turned
        target = (tool[0] * np.cos(theta), tool[0] * np.sin(theta))
        position = world.object_pose()[0]
        assert not world.held() and abs(position[2] - world.config.table.center[2]) < 0.003
        assert np.hypot(*(position[:2] - target)) < 0.01
        assert coupling.stats.crashes == 0
    finally:
        base.close()


def test_the_drivers_kinematics_agree_with_the_world_without_injected_errors():
    """What the robot believes (the driver's forward kinematics of its joints) is the
    world's truth when no mount or calibration error is injected."""
    from hardware.katana.kinematics import forward as driver_forward
    from sim_stubs.world.physics import World

    world = World(WorldConfig(table=TableSpec((2.5, 0.0, 0.4)), texture_size=SMALL_TEXTURES),
                  settle=0.0)
    rng = np.random.default_rng(7)
    for q in rng.uniform(arm.JOINT_LOWER, arm.JOINT_UPPER, (20, 5)):
        world.teleport(q, (0.3, -0.2, 0.7))
        tool_in_arm = np.linalg.inv(world.arm_frame_pose()) @ world.tool_pose()
        np.testing.assert_allclose(tool_in_arm, driver_forward(q), atol=1e-9)
