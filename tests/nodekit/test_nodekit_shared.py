"""The pieces the arm and base share through hardware.nodekit: one robot-name rule for
every key family, the keys every node has, and the cmd_vel timeout built on nodekit's
watchdog."""

from __future__ import annotations

import threading

import pytest

from app.keys import TaskKeys
from hardware.base.keys import BaseKeys
from hardware.base.node.watchdog import CmdVelTimeout
from hardware.camera.keys import CameraKeys
from hardware.katana.keys import ArmKeys
from hardware.nodekit.keys import check_robot

pytestmark = pytest.mark.timeout(60)

KEY_FAMILIES = (ArmKeys, BaseKeys, CameraKeys, TaskKeys)


@pytest.mark.parametrize("name", ["", "a/b", "a b", "x" * 65, "a*", "a#", "tab\there", None])
def test_every_key_family_refuses_the_same_robot_names(name: object) -> None:
    with pytest.raises(ValueError, match="robot name"):
        check_robot(name)
    for family in KEY_FAMILIES:
        with pytest.raises(ValueError, match="must be one key chunk of 1–64"):
            family(name)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["r1", "x" * 64, "robot-7_a.b"])
def test_every_key_family_accepts_the_same_robot_names(name: str) -> None:
    assert check_robot(name) == name
    for family in KEY_FAMILIES:
        assert family(name).robot == name


def test_node_keys_of_the_arm_and_the_base() -> None:
    arm, base = ArmKeys("r1"), BaseKeys("r1")
    assert (arm.prefix, arm.state, arm.heartbeat, arm.alive) == (
        "robot/r1/arm",
        "robot/r1/arm/state",
        "robot/r1/arm/heartbeat",
        "robot/r1/arm/alive",
    )
    assert arm.cmd("move") == "robot/r1/arm/cmd/move"
    assert (base.event, base.info, base.cmd_vel, base.odom, base.cmd("goto")) == (
        "robot/r1/base/event",
        "robot/r1/base/info",
        "robot/r1/base/cmd_vel",
        "robot/r1/base/odom",
        "robot/r1/base/cmd/goto",
    )
    with pytest.raises(ValueError, match="unknown arm command 'goto'"):
        arm.cmd("goto")
    with pytest.raises(ValueError, match="unknown base command 'move'"):
        base.cmd("move")
    assert arm != base and ArmKeys("r1") == arm and hash(ArmKeys("r1")) == hash(arm)


def test_cmd_vel_timeout_fires_once_per_stream_and_not_after_cancel() -> None:
    fired: list[float] = []
    went = threading.Event()

    def on_timeout(silent_for: float) -> None:
        fired.append(silent_for)
        went.set()

    dog = CmdVelTimeout(0.3, on_timeout)
    dog.start()
    try:
        assert not dog.active
        dog.fed()
        assert dog.active
        assert went.wait(10), "the timeout never fired"
        assert not dog.active and len(fired) == 1 and fired[0] > 0.3
        went.clear()
        dog.fed()
        dog.cancel()  # a stop: no timeout for this stream
        assert not dog.active
        dog.fed()  # a new stream times out again, once
        assert went.wait(10), "the second stream's timeout never fired"
        assert len(fired) == 2
    finally:
        dog.close()
