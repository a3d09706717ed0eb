"""The command lines of INTERFACES.md: `python -m hardware.katana` (exit codes 0 / 1 / 2,
an out-of-range target refused with nothing sent) and `python -m sim_stubs.katana`
(--pty path on the first line, --tcp, fault flags)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from hardware.katana.arm import Katana
from hardware.katana.errors import DeviceTimeout
from sim_stubs.katana import KatanaEmulator, PtyServer

pytestmark = pytest.mark.timeout(60)
ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def cli(*args: str, module: str = "hardware.katana") -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=30,
    )


@pytest.fixture
def served() -> Iterator[tuple[str, KatanaEmulator]]:
    emu = KatanaEmulator(time_scale=25.0, calibrated=True)
    with PtyServer(emu) as server:
        yield server.path, emu


def test_read_move_gripper_json(served) -> None:
    path, emu = served
    out = cli("--port", path, "--json", "read")
    assert out.returncode == 0, out.stderr
    state = json.loads(out.stdout)
    assert len(state["joints"]) == 5 and len(state["encoders"]) == 6
    out = cli("--port", path, "move", "-0.5", "1.0", "0.2", "0", "0", "--json")
    assert out.returncode == 0, out.stderr
    moved = json.loads(out.stdout)
    assert moved["joints"][0] == pytest.approx(-0.5, abs=0.01)
    assert emu.snapshot().joints[0] == pytest.approx(-0.5, abs=0.01)
    assert cli("--port", path, "gripper", "close").returncode == 0
    assert emu.snapshot().encoders[5] == pytest.approx(-16768, abs=100)
    info = cli("--port", path, "info")
    assert info.returncode == 0 and "firmware: 3.8" in info.stdout


def test_out_of_range_target_exits_2_with_nothing_sent(served) -> None:
    path, emu = served
    before = emu.requests
    out = cli("--port", path, "move", "0", "2.5", "0", "0", "0")
    assert out.returncode == 2
    assert "joint 2" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert cli("--port", path, "move", "0", "1").returncode == 2  # too few joints
    assert cli("--port", path, "gripper", "half").returncode == 2
    assert emu.requests == before


def test_device_errors_exit_1() -> None:
    emu = KatanaEmulator(time_scale=25.0, calibrated=False)
    with PtyServer(emu) as server:
        out = cli("--port", server.path, "move", "0", "1", "0", "0", "0")
        assert out.returncode == 1 and "NotCalibrated" in out.stderr
    out = cli("--port", "/dev/does-not-exist", "read")
    assert out.returncode == 1 and "cannot use port" in out.stderr


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _emulator(*flags: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "sim_stubs.katana", *flags],
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.PIPE,
        text=True,
    )


def test_emulator_pty_and_silence_flag() -> None:
    proc = _emulator("--pty", "--calibrated", "--time-scale", "25", "--silence-after", "1")
    try:
        path = proc.stdout.readline().strip()  # type: ignore[union-attr]
        assert path.startswith("/dev/")
        out = cli("--port", path, "--read-timeout", "0.05", "info")  # B answered, Y not
        assert out.returncode == 1 and "DeviceTimeout" in out.stderr
    finally:
        proc.terminate()
        assert proc.wait(10) == 0


def test_emulator_tcp_and_socket_url() -> None:
    port = _free_port()
    proc = _emulator("--tcp", str(port), "--calibrated", "--time-scale", "25")
    try:
        url = proc.stdout.readline().strip()  # type: ignore[union-attr]
        assert url == f"socket://127.0.0.1:{port}"
        with Katana.open(url, poll_interval=0.01) as arm:
            assert arm.info().firmware == "3.8"
            arm.move_joints([0.1, 1.0, 0.1, 0.0, 0.0])
            assert arm.read_joints()[0] == pytest.approx(0.1, abs=0.01)
    finally:
        proc.terminate()
        proc.wait(10)


def test_emulator_rejects_bad_flags() -> None:
    for flags in (
        ["--pty", "--corrupt-rate", "1.5"],
        ["--pty", "--refuse-style", "maybe"],
        ["--pty", "--tcp", "1"],
        ["--pty", "--crash-motor", "7"],
    ):
        assert cli(*flags, module="sim_stubs.katana").returncode == 2, flags


def test_driver_timeout_is_named(served) -> None:
    path, emu = served
    emu.faults = type(emu.faults)(silence_after=emu.replies)
    with Katana.open(path, timeout=0.05) as arm, pytest.raises(DeviceTimeout):
        arm.read_encoders()
