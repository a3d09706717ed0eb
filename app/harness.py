"""An emulated arm with its real driver node, and an in-process daemon: what the tests
and the benchmark (app.bench) run against. Everything on loopback with explicit free
ports and multicast scouting off; every wait has its own deadline."""

from __future__ import annotations

import dataclasses
import socket
import subprocess
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from behaviors.geometry import xyz_yaw
from behaviors.settings import PickSettings
from hardware.katana.client import KatanaClient
from hardware.nodekit.zenoh_config import loopback_config

from . import procs
from .config import DaemonConfig
from .daemon import Daemon
from .sim import arm_node, katana_emulator

ARM_MOUNT = (0.10, 0.0, 0.237, 0.0)  # the simulated robot's plate in base_link (m, rad)


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def wait_until(check: Callable[[], Any], timeout: float, what: str, period: float = 0.02
               ) -> Any:
    """Poll `check()` until truthy (returned) or raise TimeoutError naming `what`."""
    deadline = time.monotonic() + timeout
    while True:
        value = check()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} not within {timeout:g} s")
        time.sleep(period)


class _Emulated:
    """An emulator child process and the real driver node on its port (child process);
    `kill_node()` / `start_node()` for fault tests."""

    node: subprocess.Popen[str] | None = None
    emulator: subprocess.Popen[str]

    def start_node(self) -> None:
        raise NotImplementedError

    def kill_node(self) -> None:
        if self.node is not None:
            self.node.kill()
            self.node.wait(5.0)
            procs.stop(self.node)
            self.node = None

    def close(self) -> None:
        if self.node is not None:
            procs.stop(self.node)
        procs.stop(self.emulator)


class EmulatedArm(_Emulated):
    """The Katana emulator (pty) and the real arm node, connected to `endpoint`."""

    def __init__(self, robot: str, endpoint: str, time_scale: float = 4.0,
                 faults: tuple[str, ...] = ()) -> None:
        self.robot, self.endpoint = robot, endpoint
        self.emulator, self.port = katana_emulator(time_scale, faults)
        self.start_node()

    def start_node(self) -> None:
        self.node = arm_node(self.port, self.robot, self.endpoint)


def wait_arm(session: zenoh.Session, robot: str, timeout: float = 30.0) -> None:
    """Until the arm node publishes its state."""
    client = KatanaClient(session, robot, heartbeat=False)
    try:
        wait_until(lambda: client.state(timeout=0.2) is not None, timeout, "arm node state")
    finally:
        client.close()


def daemon_config(robot: str, endpoint: str, journal: Path, **changes: Any) -> DaemonConfig:
    """A daemon configuration for the emulated arm (no base, no camera)."""
    from hardware.nodekit.zenoh_config import SessionOptions

    settings = PickSettings(base_from_plate=xyz_yaw(ARM_MOUNT), move_timeout=20.0)
    settings = dataclasses.replace(settings, **changes.pop("settings", {}))
    return DaemonConfig(robot=robot, zenoh=SessionOptions(listen=(endpoint,)), journal=journal,
                        settings=settings, **changes)


class DaemonThread:
    """A Daemon ticking in a thread of this process (its own session, listening)."""

    def __init__(self, config: DaemonConfig) -> None:
        self.config = config
        self.daemon = Daemon(config)
        self.daemon.start()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.daemon.run, args=(self._stop,),
                                        daemon=True, name="daemon-tick")
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(10.0)
        self.daemon.close()


def client_session(endpoint: str) -> zenoh.Session:
    return zenoh.open(loopback_config(connect=(endpoint,)))


BOX_AT = (0.32, 0.0, 0.05)  # where the supplied box model stands (map, m): within reach
TARGET = (0.32, 0.0, 0.08)


def box_model(at: tuple[float, float, float] = BOX_AT) -> dict:
    """The paper's box as an oriented cloud standing at `at` (map): a pick's model."""
    from grasp import make_shape

    c = make_shape("box")
    return {"points": (np.array(c.points) + at).round(5).tolist(),
            "normals": np.array(c.normals).round(5).tolist()}


class EmulatedBase(_Emulated):
    """The base emulator (pty) and the real base node, connected to `endpoint`.
    `in_process=True`: the emulator runs in this process (`self.model`, a
    sim_stubs.base.PioneerEmulator, gives its true velocity), the node still apart."""

    def __init__(self, robot: str, endpoint: str, time_scale: float = 1.0,
                 in_process: bool = False) -> None:
        self.robot, self.endpoint = robot, endpoint
        self.model = None
        if in_process:
            from sim_stubs.base import PioneerEmulator

            self.model = PioneerEmulator(time_scale=time_scale)
            self.port = self.model.serve_pty()
        else:
            self.emulator = procs.spawn("sim_stubs.base", ["--pty", "--time-scale",
                                                           str(time_scale)])
            self.port = procs.first_line(self.emulator, "base emulator")
        self.start_node()

    def close(self) -> None:
        if self.model is None:
            super().close()
            return
        if self.node is not None:
            procs.stop(self.node)
        self.model.close()

    def start_node(self) -> None:
        self.node = procs.spawn("hardware.base.node", ["--port", self.port, "--robot",
                                                       self.robot, "--connect", self.endpoint])


class RobotUnderTest:
    """A daemon, its emulated arm (and base, `base=True`) and a client, with the helpers
    the tests and the benchmark share."""

    def __init__(self, tmp: Path, time_scale: float = 3.0, base: bool = False,
                 base_in_process: bool = False, **settings: Any) -> None:
        self.name = f"r{uuid.uuid4().hex[:6]}"
        self.endpoint = free_endpoint()
        if base:  # the box stands 0.32 m ahead of base_link: stop where the base stands
            settings.setdefault("standoff", TARGET[0])
        self.config = daemon_config(self.name, self.endpoint, tmp / "journal.sqlite",
                                    base=base, settings=settings)
        self.daemon = DaemonThread(self.config)
        self.arm = EmulatedArm(self.name, self.endpoint, time_scale)
        self.base = EmulatedBase(self.name, self.endpoint, time_scale, base_in_process) \
            if base else None
        self.session = client_session(self.endpoint)
        from .client import TaskClient

        self.client = TaskClient(self.session, self.name)
        self.wait_mode("idle", 40.0)

    def close(self) -> None:
        self.session.close()
        self.daemon.close()
        self.arm.close()
        if self.base is not None:
            self.base.close()

    def state(self) -> dict:
        return self.client.state(timeout=3.0)

    def wait_mode(self, mode: str, timeout: float = 20.0) -> dict:
        return wait_until(lambda: (s := self.state())["mode"] == mode and s, timeout,
                          f"mode {mode}")

    def model(self) -> dict:
        return box_model()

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
