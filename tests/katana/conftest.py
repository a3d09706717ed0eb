"""Fixtures of the Katana tests.

- `emulated_arm`: the emulator served in a thread on a real pty, and the real driver on
  that pty's path (in-process emulator API).
- `emulator`: the emulator as its own process through its command line (docs/interfaces.md:
  `python -m sim_stubs.katana --pty | --tcp PORT ...`), the way an outside user runs it;
  `katana`: the real driver opened on such an emulator's URL. Both are closed at the end
  of the test; every wait has its own deadline.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from hardware.katana.arm import Katana

FAST = 25.0  # emulated clock speed-up in the tests
ROOT = Path(__file__).resolve().parents[2]
START_DEADLINE = 20.0  # s for an emulator process to print its URL


@pytest.fixture
def emulated_arm() -> Iterator[Callable[..., tuple[Katana, object]]]:
    """A factory: `emulated_arm(calibrated=True, faults=Faults(...), model=...)` → (driver,
    emulator); everything is closed at the end of the test."""
    from sim_stubs.katana import KatanaEmulator, PtyServer

    opened: list[tuple[Katana, PtyServer]] = []

    def make(
        calibrated: bool = True,
        faults=None,
        model=None,
        timeout: float = 0.3,
        time_scale: float = FAST,
    ) -> tuple[Katana, KatanaEmulator]:
        emu = KatanaEmulator(model, time_scale=time_scale, calibrated=calibrated, faults=faults)
        server = PtyServer(emu)
        arm = Katana.open(
            server.path, model=model, timeout=timeout, poll_interval=0.01, calibration_poll=0.02
        )
        opened.append((arm, server))
        return arm, emu

    yield make
    for arm, server in opened:
        arm.close()
        server.stop()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class EmulatorProcess:
    """`python -m sim_stubs.katana` in its own process; `url` is the serial URL it
    printed (a pty path, or socket://127.0.0.1:PORT with `tcp`)."""

    def __init__(
        self,
        *flags: str,
        tcp: int | None = None,
        time_scale: float = FAST,
        calibrated: bool = True,
    ) -> None:
        cmd = [sys.executable, "-m", "sim_stubs.katana"]
        cmd += ["--tcp", str(tcp)] if tcp is not None else ["--pty"]
        cmd += ["--time-scale", str(time_scale)] + (["--calibrated"] if calibrated else [])
        cmd += list(flags)
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        ready, _, _ = select.select([self.proc.stdout], [], [], START_DEADLINE)
        line = self.proc.stdout.readline().strip() if ready else ""  # type: ignore[union-attr]
        if not line:
            self.close()
            raise RuntimeError(f"emulator {cmd} printed no URL within {START_DEADLINE} s")
        self.url = line

    def kill(self) -> None:
        """Kill the process at once (SIGKILL: the device disappears mid-exchange)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()


@pytest.fixture
def emulator() -> Iterator[Callable[..., EmulatorProcess]]:
    """A factory: `emulator("--corrupt-rate", "0.3", tcp=None, time_scale=25,
    calibrated=True)` → EmulatorProcess."""
    started: list[EmulatorProcess] = []

    def make(*flags: str, **kw) -> EmulatorProcess:
        emu = EmulatorProcess(*flags, **kw)
        started.append(emu)
        return emu

    yield make
    for emu in started:
        emu.close()


@pytest.fixture
def katana() -> Iterator[Callable[..., Katana]]:
    """A factory: `katana(url, timeout=0.3, model=None)` → the real driver on `url`."""
    opened: list[Katana] = []

    def make(url: str, timeout: float = 0.3, model=None) -> Katana:
        arm = Katana.open(url, model=model, timeout=timeout, poll_interval=0.01)
        arm.calibration_poll = 0.02
        opened.append(arm)
        return arm

    yield make
    for arm in opened:
        arm.close()


def wait_until(predicate: Callable[[], bool], deadline: float, what: str) -> None:
    """Poll `predicate` every 10 ms until it holds; fail naming `what` after `deadline` s."""
    end = time.monotonic() + deadline
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"{what}: not within {deadline} s")
        time.sleep(0.01)


@pytest.fixture
def until() -> Callable[[Callable[[], bool], float, str], None]:
    """`until(predicate, deadline_s, what)`: see `wait_until`."""
    return wait_until


class NodeRig:
    """An emulator process, the real driver on it, an `ArmNode` on a Zenoh session that
    listens on a free loopback port (multicast off), and a client session connected to
    it. `client(**kw)` makes a KatanaClient; `get(command, payload)` sends a raw query
    and returns (ok, body) of its one reply."""

    def __init__(
        self,
        emulator: EmulatorProcess,
        robot: str,
        heartbeat_timeout: float = 1.0,
        read_timeout: float = 0.3,
        **config,
    ) -> None:
        import zenoh

        from hardware.katana.node import ArmNode, NodeConfig
        from hardware.nodekit.zenoh_config import loopback_config

        self.emulator = emulator
        self.arm = Katana.open(emulator.url, timeout=read_timeout, poll_interval=0.01)
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.node_session = zenoh.open(loopback_config(listen=[self.endpoint]))
        self.session = zenoh.open(loopback_config(connect=[self.endpoint]))
        self.node = ArmNode(
            self.arm,
            self.node_session,
            NodeConfig(robot, rate=20.0, heartbeat_timeout=heartbeat_timeout, **config),
        )
        self.node.start()
        self.keys = self.node.keys
        self._clients: list = []
        self._wait_ready()

    def _wait_ready(self, deadline: float = 20.0) -> None:
        """Until the client session sees the node's queryables (its info answers)."""
        end = time.monotonic() + deadline
        while time.monotonic() < end:
            if any(r.ok is not None for r in self.session.get(self.keys.info, timeout=1.0)):
                return
            time.sleep(0.05)
        raise AssertionError(f"the node's queryables were not reachable within {deadline} s")

    def client(self, **kw):
        from hardware.katana.client import KatanaClient

        c = KatanaClient(self.session, self.keys.robot, **kw)
        self._clients.append(c)
        return c

    def get(self, command: str, payload: bytes | str, timeout: float = 10.0) -> tuple[bool, dict]:
        import json

        replies = list(self.session.get(self.keys.cmd(command), payload=payload, timeout=timeout))
        assert len(replies) == 1, f"{len(replies)} replies to {command}"
        r = replies[0]
        raw = r.ok.payload.to_bytes() if r.ok is not None else r.err.payload.to_bytes()
        return r.ok is not None, json.loads(raw)

    def close(self) -> None:
        for c in self._clients:
            c.close()
        self.node.close()
        self.session.close()
        self.node_session.close()
        self.arm.close()


@pytest.fixture
def node_rig(emulator) -> Iterator[Callable[..., NodeRig]]:
    """A factory: `node_rig(*emulator_flags, tcp=None, time_scale=25, calibrated=True,
    heartbeat_timeout=1.0, **NodeConfig fields)` → NodeRig, closed at the end."""
    rigs: list[NodeRig] = []

    def make(*flags: str, tcp=None, time_scale=FAST, calibrated=True, **kw) -> NodeRig:
        emu = emulator(*flags, tcp=tcp, time_scale=time_scale, calibrated=calibrated)
        rig = NodeRig(emu, f"r{os.getpid()}x{free_port()}", **kw)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()
