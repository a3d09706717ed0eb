"""Fixtures of the end-to-end tests: the whole simulated robot as a user runs it.

`sim_robot(object, seed, time_scale)` starts `python -m app run --sim` in its own process
(the MuJoCo world, the Katana and base emulators, the real driver nodes as its children,
the daemon) through `app.demo.SimulatedRobot`, waits until both drivers are up, and gives
an `E2E` handle: the task client on a session connected to it, the world's true state
(`sim/world`), the world's faults (`sim/fault`), the daemon's driver processes. Every wait
has its own deadline; everything is stopped at the end of the test.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import psutil
import pytest

from app.client import TaskClient
from app.demo import SimulatedRobot, targets

FINAL = ("succeeded", "aborted", "canceled")


class E2E:
    """One running simulated robot and a client of it."""

    def __init__(self, sim: SimulatedRobot) -> None:
        self.sim = sim
        self.client = TaskClient(sim.session, sim.robot)
        self.statuses: list[dict[str, Any]] = []
        self._sub = sim.session.declare_subscriber(
            f"robot/{sim.robot}/task/status/*",
            lambda s: self.statuses.append(json.loads(s.payload.to_bytes())))

    def world(self) -> dict[str, Any]:
        return self.sim.world()

    def fault(self, **request: Any) -> dict[str, Any]:
        return json.loads(self.sim.query("sim/fault", request)[0])

    def ready(self, deadline: float = 120.0) -> None:
        until(lambda: _ready(self.client), deadline, "both drivers up, the daemon idle")

    def targets(self) -> tuple[list[float], list[float]]:
        return targets(self.world())

    def model(self) -> dict[str, Any]:
        """The object's true surface as an oriented cloud in map (the task's model
        extension): for the tests aimed past the orbit, so they reach the grasp fast."""
        from sim_stubs.physics.view import robot_cloud
        from sim_stubs.world.objects import world_object

        w = self.world()
        obj = w["objects"][0]
        pose = np.eye(4)
        qw, qx, qy, qz = obj["orientation"]
        pose[:3, :3] = _rotation(qw, qx, qy, qz)
        pose[:3, 3] = obj["position"]
        cloud = robot_cloud(world_object(obj["name"]).phys, pose, seed=1, noise=False)
        keep = np.arange(0, len(cloud.points), max(1, len(cloud.points) // 6000))
        return {"points": cloud.points[keep].round(5).tolist(),
                "normals": cloud.normals[keep].round(5).tolist()}

    def pick(self, model: bool = True, place: bool = True) -> str:
        target, where = self.targets()
        ok, reply = self.client.pick(target, where if place else None,
                                     self.model() if model else None, timeout=20.0)
        assert ok, reply
        return reply["task"]

    def status(self, task: str) -> dict[str, Any]:
        ok, msg = self.client.status(task, timeout=5.0)
        assert ok, msg
        return msg

    def wait_stage(self, task: str, stage: str, deadline: float, progress: float = 0.0
                   ) -> dict[str, Any]:
        """The first status of `task` in `stage` (with at least `progress`); fails if the
        task ends first or the deadline passes."""
        got: list[dict[str, Any]] = []

        def seen() -> bool:
            for m in list(self.statuses):
                if m.get("task") != task:
                    continue
                if m.get("stage") == stage and float(m.get("progress") or 0) >= progress:
                    got.append(m)
                    return True
                if m.get("state") in FINAL:
                    raise AssertionError(f"task ended before stage {stage}: {m}")
            return False

        until(seen, deadline, f"stage {stage} of task {task}")
        return got[0]

    def wait_final(self, task: str, deadline: float) -> dict[str, Any]:
        end = time.monotonic() + deadline
        while time.monotonic() < end:
            msg = self.status(task)
            if msg.get("state") in FINAL:
                return msg
            time.sleep(0.5)
        raise AssertionError(f"task {task} not ended within {deadline} s: {self.status(task)}")

    def stages_seen(self, task: str) -> list[str]:
        out: list[str] = []
        for m in list(self.statuses):
            if m.get("task") == task and m.get("stage") and (not out or out[-1] != m["stage"]):
                out.append(m["stage"])
        return out

    def driver(self, module: str) -> psutil.Process:
        """The daemon's child process running `module` (hardware.katana.node, …)."""
        for p in psutil.Process(self.sim.proc.pid).children(recursive=True):
            try:
                if module in " ".join(p.cmdline()):
                    return p
            except psutil.NoSuchProcess:
                continue
        raise AssertionError(f"no {module} process under the daemon")

    def close(self) -> None:
        try:
            self._sub.undeclare()
        finally:
            self.sim.close()


def _rotation(w: float, x: float, y: float, z: float) -> np.ndarray:
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _ready(client: TaskClient) -> bool:
    try:
        st = client.state(timeout=2.0)
    except Exception:  # noqa: BLE001 - not publishing yet
        return False
    return st.get("mode") == "idle" and all((st.get("drivers") or {}).values())


def until(done: Callable[[], bool], deadline: float, what: str, period: float = 0.05) -> None:
    end = time.monotonic() + deadline
    while not done():
        if time.monotonic() > end:
            raise AssertionError(f"not within {deadline} s: {what}")
        time.sleep(period)


def pose_of(w: dict[str, Any]) -> np.ndarray:
    """(base x, y, θ, arm joints ×5, gripper opening) of a sim/world payload."""
    b = w["base"]
    return np.array([b["x"], b["y"], b["theta"], *w["arm"]["joints"],
                     w["arm"]["gripper_opening"]])


def still_after(e2e: E2E, window: float = 1.0) -> float:
    """Largest change (m or rad) of the base pose, arm joints and gripper over `window` s."""
    a = pose_of(e2e.world())
    time.sleep(window)
    b = pose_of(e2e.world())
    d = np.abs(b - a)
    d[2] = abs(math.remainder(b[2] - a[2], 2 * math.pi))
    return float(d.max())


@pytest.fixture
def sim_robot(tmp_path) -> Iterator[Callable[..., E2E]]:
    made: list[E2E] = []

    def make(obj: str = "box", seed: int = 0, time_scale: float = 5.0, name: str = "e2e"
             ) -> E2E:
        sim = SimulatedRobot(name, obj, seed, time_scale, tmp_path / f"{name}-{obj}.log")
        e = E2E(sim)
        made.append(e)
        e.ready()
        return e

    yield make
    for e in made:
        e.close()
