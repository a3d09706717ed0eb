"""Fixtures of the daemon tests: the Katana emulator and the real arm node (child
processes) connected to a daemon ticking in this process, and a task client on its own
Zenoh session. Loopback only, explicit free ports, multicast scouting off."""

from __future__ import annotations

import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from app.client import NoAnswer, TaskClient
from app.harness import (
    DaemonThread,
    EmulatedArm,
    client_session,
    daemon_config,
    free_endpoint,
    wait_until,
)
from grasp import make_shape

_ROOT = str(Path(__file__).resolve().parents[2])
if _ROOT not in sys.path:  # spawned workers import by module name
    sys.path.insert(0, _ROOT)

BOX_AT = (0.32, 0.0, 0.05)  # where the supplied box model stands (map, m): within reach
TARGET = (0.32, 0.0, 0.08)


class Robot:
    """A daemon, its emulated arm and a client, with the helpers the tests share."""

    def __init__(self, tmp: Path, time_scale: float = 3.0) -> None:
        self.name = f"r{uuid.uuid4().hex[:6]}"
        self.endpoint = free_endpoint()
        self.config = daemon_config(self.name, self.endpoint, tmp / "journal.sqlite")
        self.daemon = DaemonThread(self.config)
        self.arm = EmulatedArm(self.name, self.endpoint, time_scale)
        self.session = client_session(self.endpoint)
        self.client = TaskClient(self.session, self.name)
        self.wait_mode("idle", 40.0)

    def close(self) -> None:
        self.session.close()
        self.daemon.close()
        self.arm.close()

    def state(self) -> dict:
        return self.client.state(timeout=3.0)

    def wait_mode(self, mode: str, timeout: float = 20.0) -> dict:
        return wait_until(lambda: (s := self.state())["mode"] == mode and s, timeout,
                          f"mode {mode}")

    def model(self) -> dict:
        c = make_shape("box")
        return {"points": (np.array(c.points) + BOX_AT).round(5).tolist(),
                "normals": np.array(c.normals).round(5).tolist()}

    def pick(self, rid: str | None = None, **kw) -> tuple[bool, dict]:
        kw.setdefault("model", self.model())
        return self.client.pick(TARGET, kw.pop("place", None), rid=rid, **kw)

    def status(self, task: str) -> dict:
        ok, msg = self.client.status(task)
        assert ok, msg
        return msg

    def wait_stage(self, task: str, stage: str, timeout: float = 60.0) -> dict:
        def seen():
            msg = self.status(task)
            if msg["state"] in ("succeeded", "aborted", "canceled"):
                raise AssertionError(f"task ended before stage {stage}: {msg}")
            return msg["stage"] == stage and msg

        return wait_until(seen, timeout, f"stage {stage}", period=0.01)

    def wait_final(self, task: str, timeout: float = 60.0) -> dict:
        return wait_until(lambda: (m := self.status(task))["state"] in
                          ("succeeded", "aborted", "canceled") and m, timeout, "final state")

    def arm_still(self, timeout: float = 10.0) -> None:
        """Until the arm node reports, to the daemon, two samples 0.1 s apart with the
        same encoders and not moving (the test's own session is a peer of the daemon
        only, as the tablet would be: it does not see the arm's keys)."""
        io = self.daemon.daemon.io

        def still():
            a = io.arm_state()
            time.sleep(0.1)
            b = io.arm_state()
            return a and b and a["encoders"] == b["encoders"] and not b["moving"]

        wait_until(still, timeout, "arm still")


@pytest.fixture(scope="module")
def robot(tmp_path_factory) -> Iterator[Robot]:
    r = Robot(tmp_path_factory.mktemp("daemon"))
    yield r
    r.close()


@pytest.fixture
def idle(robot) -> Iterator[Robot]:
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
