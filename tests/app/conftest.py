"""Fixtures of the daemon tests: the Katana emulator and the real arm node (child
processes) connected to a daemon ticking in this process, and a task client on its own
Zenoh session. Loopback only, explicit free ports, multicast scouting off."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.client import NoAnswer
from app.harness import RobotUnderTest

_ROOT = str(Path(__file__).resolve().parents[2])
if _ROOT not in sys.path:  # spawned workers import by module name
    sys.path.insert(0, _ROOT)


@pytest.fixture(scope="module")
def robot(tmp_path_factory) -> Iterator[RobotUnderTest]:
    r = RobotUnderTest(tmp_path_factory.mktemp("daemon"))
    yield r
    r.close()


@pytest.fixture
def idle(robot) -> Iterator[RobotUnderTest]:
    """The module's robot, idle and released before and after the test."""
    robot.client.estop(False)
    robot.wait_mode("idle", 30.0)
    yield robot
    robot.client.estop(False)
    try:
        state = robot.state()
        if state["task"]:
            robot.client.cancel(state["task"])
    except NoAnswer:
        pass
