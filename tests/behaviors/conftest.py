"""Fixtures of the behaviour tests: a Zenoh session listening on a free loopback port,
the Katana emulator with the real driver node connected to it, and the daemon's
RobotIO over that session (the real gate, range checks and clients)."""

from __future__ import annotations

import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import py_trees
import pytest
import zenoh

from app.gate import Gate
from app.harness import ARM_MOUNT, EmulatedArm, free_endpoint, wait_arm, wait_until
from app.robot_io import RobotIO
from behaviors.geometry import xyz_yaw
from behaviors.settings import PickSettings
from behaviors.stage import Context
from hardware.nodekit.zenoh_config import loopback_config

# Worker processes are spawned: they import the test module's job functions by name.
_ROOT = str(Path(__file__).resolve().parents[2])
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)


@pytest.fixture(scope="module")
def hub() -> Iterator[tuple[zenoh.Session, str]]:
    endpoint = free_endpoint()
    session = zenoh.open(loopback_config(listen=(endpoint,)))
    yield session, endpoint
    session.close()


@pytest.fixture(scope="module")
def arm(hub) -> Iterator[EmulatedArm]:
    session, endpoint = hub
    robot = f"b{uuid.uuid4().hex[:6]}"
    emulated = EmulatedArm(robot, endpoint, time_scale=6.0)
    wait_arm(session, robot)
    yield emulated
    emulated.close()


@pytest.fixture
def io(hub, arm) -> Iterator[RobotIO]:
    gate = Gate(("arm",))
    gate.set_health("arm", True)
    robot_io = RobotIO(hub[0], arm.robot, PickSettings().arm_model, gate, base=False,
                       camera=False)
    wait_until(lambda: robot_io.arm_state() is not None, 10.0, "arm state")
    yield robot_io
    robot_io.arm.stop()
    robot_io.close()


@pytest.fixture
def settings() -> PickSettings:
    return PickSettings(base_from_plate=xyz_yaw(ARM_MOUNT), move_timeout=20.0)


@pytest.fixture
def ctx(io, settings) -> Iterator[Context]:
    context = Context(io, settings, f"/test_{uuid.uuid4().hex[:8]}")
    yield context
    storage = py_trees.blackboard.Blackboard.storage
    for key in [k for k in storage if k.startswith(context.ns + "/")]:
        py_trees.blackboard.Blackboard.unset(key)


@pytest.fixture
def tick():
    """tick(behaviour, timeout=30): tick it like the daemon does until it is done."""
    return tick_until_done


def tick_until_done(behaviour: py_trees.behaviour.Behaviour, timeout: float = 30.0,
                    period: float = 0.02) -> py_trees.common.Status:
    """Tick like the daemon does until the behaviour is no longer RUNNING."""
    import time

    deadline = time.monotonic() + timeout
    while True:
        behaviour.tick_once()
        if behaviour.status != py_trees.common.Status.RUNNING:
            return behaviour.status
        if time.monotonic() > deadline:
            raise TimeoutError(f"{behaviour.name} still running after {timeout} s")
        time.sleep(period)
