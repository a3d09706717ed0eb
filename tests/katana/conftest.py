"""Fixtures of the Katana tests.

- `emulated_arm`: the emulator served in a thread on a real pty, and the real driver on
  that pty's path (in-process emulator API).
- `emulator`: the emulator as its own process through its command line (INTERFACES.md:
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
