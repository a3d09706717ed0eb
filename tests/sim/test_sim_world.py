"""The world on its own and with the base: it builds and renders headless, the wrist
camera sits at its calibrated pose on the hand and renders from the arm's true pose, the
base follows the base emulator's true pose, and the world is deterministic for a seed."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sim_stubs.base import PioneerEmulator
from sim_stubs.katana import KatanaFirmware
from sim_stubs.world.config import TableSpec, WorldConfig
from sim_stubs.world.coupling import Coupling
from sim_stubs.world.physics import World
from sim_stubs.world.render import WorldRenderer

from .conftest import SMALL_TEXTURES, run_until
from .test_sim_arm import ABOVE, DESCENT, DOWN, _table_under


def test_the_world_builds_and_renders_headless():
    world = World(WorldConfig(texture_size=SMALL_TEXTURES))
    renderer = WorldRenderer(world)
    try:
        renderer.sync()
        image = renderer.wrist_image()
        k = world.config.intrinsics
        assert image.shape == (k.height, k.width, 3) and image.dtype == np.uint8
        assert image.std() > 3.0
        before = renderer.overview((320, 240))
        world.teleport(DOWN, (0.3, 0.1, 0.5))
        renderer.sync()
        after = renderer.overview((320, 240))
        assert before.shape == (240, 320, 3)
        assert np.abs(before.astype(int) - after).mean() > 1.0  # the robot moved
    finally:
        renderer.close()
    position, orientation = world.object_pose()
    assert position[2] == np.float64(position[2]) and abs(position[2] - 0.40) < 1e-3
    assert abs(np.linalg.norm(orientation) - 1.0) < 1e-9


@pytest.mark.parametrize("name", ["can-46", "banana", "wedge", "mug"])
def test_objects_of_the_physics_set_stand_on_the_table(name):
    world = World(WorldConfig(obj=name, seed=1, texture_size=SMALL_TEXTURES), settle=0.5)
    position, orientation = world.object_pose()
    table = world.config.table
    assert abs(position[2] - table.center[2]) < 0.005  # resting on the top, not fallen through
    assert abs(position[0] - table.center[0]) < table.size[0] / 2
    assert world.true_state(0.0)["objects"][0]["name"] == name


def test_the_wrist_camera_sees_from_the_hand_at_its_calibrated_pose():
    config = WorldConfig(table=TableSpec((0.64, 0.0, 0.10), (0.5, 0.8)),
                         object_pose=(0.8, 0.3, 0.0), texture_size=SMALL_TEXTURES)
    world = World(config)
    world.teleport(DOWN, (0.0, 0.0, 0.0))
    camera = world.camera_pose()
    np.testing.assert_allclose(camera, world.tool_pose() @ config.tool_from_camera, atol=1e-9)
    wrong = replace(config, mount_error=(0.003, -0.002, 0.001, 0.01),
                    camera_error=(0.002, 0.0, 0.0, 0.0, 0.01, 0.0))
    off = World(wrong, settle=0.0)
    off.teleport(DOWN, (0.0, 0.0, 0.0))
    moved = np.linalg.inv(world.arm_frame_pose()) @ off.arm_frame_pose()
    np.testing.assert_allclose(moved[:3, 3], (0.003, -0.002, 0.001), atol=1e-9)
    assert np.arctan2(moved[1, 0], moved[0, 0]) == pytest.approx(0.01)
    tool_from_camera = np.linalg.inv(off.tool_pose()) @ off.camera_pose()
    np.testing.assert_allclose(tool_from_camera, wrong.true_tool_from_camera(), atol=1e-9)
    assert not np.allclose(tool_from_camera, config.tool_from_camera, atol=1e-3)
    renderer = WorldRenderer(world)
    try:
        renderer.sync()
        depth = renderer.wrist_depth()
    finally:
        renderer.close()
    k = config.intrinsics
    # the rays through these pixels meet the table top z = 0.10 at depth t along the
    # optical axis: c + t · R · K⁻¹ (u, v, 1)
    for u, v in ((k.cx, k.cy), (k.cx - 150, k.cy - 100), (k.cx - 250, k.cy - 180),
                 (k.cx, k.cy - 200)):
        ray = camera[:3, :3] @ np.linalg.solve(k.matrix, [u, v, 1.0])
        expected = (0.10 - camera[2, 3]) / ray[2]
        assert abs(float(depth[round(v), round(u)]) - expected) < 1e-3


def test_the_base_follows_the_emulators_true_pose(rig):
    _, _, world, coupling = rig()
    base = PioneerEmulator(seed=4, realtime=False)
    base.set_true_pose(0.2, -0.1, 0.3)
    try:
        coupling.attach_base(base)
        base.set_velocity(0.3, 0.4)
        start = base.now()
        run_until(coupling, lambda: base.now() > start + 2.0)
        base.set_velocity(0.0, 0.0)
        run_until(coupling, lambda: base.velocity() == (0.0, 0.0))
        coupling.sync()
        x, y, theta = base.true_pose()
        assert np.hypot(x - 0.2, y + 0.1) > 0.1  # it drove
        np.testing.assert_allclose(world.base_pose(), (x, y, theta), atol=1e-9)
        frame = world.arm_frame_pose()
        np.testing.assert_allclose(frame[:2, 3], [x + 0.1 * np.cos(theta), y + 0.1 * np.sin(theta)],
                                   atol=1e-9)
        state = world.true_state(0.0)
        assert state["base"] == {"x": x, "y": y, "theta": theta}
    finally:
        base.close()


def test_the_base_bumping_into_the_table_stalls_and_can_back_off(rig):
    config = WorldConfig(base_start=(0.2, 0.0, 0.0), texture_size=SMALL_TEXTURES)
    _, _, world, coupling = rig(config)
    base = PioneerEmulator(seed=1, realtime=False)
    base.set_true_pose(*config.base_start)
    try:
        coupling.attach_base(base)
        base.set_velocity(0.3, 0.0)
        run_until(coupling, lambda: coupling.stats.bumps > 0)
        assert base.stalled()
        assert coupling.stats.crashes == 0  # the base pushed the arm into the table edge
        assert any(c.other_geom.startswith("table") for c in coupling.stats.last_collisions)
        bumped_at = base.true_pose()[0]
        assert 0.4 < bumped_at < 0.7  # the arm's column meets the table's edge at x = 0.7
        for _ in range(100):  # 2 s against the edge: stall pulses, never an arm crash
            coupling.sync()
        assert coupling.stats.crashes == 0 and base.true_pose()[0] < bumped_at + 0.02
        base.set_velocity(-0.2, 0.0)
        run_until(coupling, lambda: base.true_pose()[0] < bumped_at - 0.05)
        assert not base.stalled()
    finally:
        base.close()


def _scripted_grasp(seed: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """The real driver moves the arm over the object, down around it and closes the
    gripper, on a firmware whose clock the test advances in fixed steps; the world's
    positions (qpos), the wrist image and whether the hand holds the object at the end."""
    clock = [0.0]
    firmware = KatanaFirmware(calibrated=True, clock=lambda: clock[0])
    from hardware.katana.arm import Katana

    driver = Katana.open(firmware.serve_pty())
    config = _table_under(DOWN)
    world = World(WorldConfig(table=config.table, object_pose=config.object_pose, seed=seed,
                              texture_size=SMALL_TEXTURES))
    coupling = Coupling(world, firmware)
    renderer = WorldRenderer(world)
    try:
        for command in (lambda: driver.move_joints(ABOVE, wait=False),
                        lambda: driver.follow_trajectory(np.linspace(0, 4, len(DESCENT)), DESCENT,
                                                         wait=False),
                        lambda: driver.gripper(close=True, wait=False)):
            command()
            for _ in range(250):
                clock[0] += 0.02
                coupling.sync()
        renderer.sync()
        return world.data.qpos.copy(), renderer.wrist_image(), world.held()
    finally:
        renderer.close()
        driver.close()
        firmware.close()


def test_the_world_is_deterministic_for_a_seed():
    first, image1, held = _scripted_grasp(seed=3)
    second, image2, _ = _scripted_grasp(seed=3)
    assert np.array_equal(first, second)
    assert np.array_equal(image1, image2)
    _, image3, _ = _scripted_grasp(seed=4)
    assert not np.array_equal(image1, image3)  # another seed, other textures
    placed = [WorldConfig(seed=s).placement() for s in (3, 3, 4)]
    assert placed[0] == placed[1] != placed[2]
    assert held
