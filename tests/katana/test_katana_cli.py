"""The command line of docs/interfaces.md, `python -m hardware.katana`, against the emulator
run through its own command line: exit 0 / 1 / 2, one line on stderr for every error
(bad URL, bad timeouts, out-of-range target with nothing sent, a refusal in the firmware
error frame, a device lost mid-move), --json output."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hardware.katana.arm import Katana

pytestmark = pytest.mark.timeout(90)
ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
DEADLINE = 30.0  # s for one CLI run


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hardware.katana", *args],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=DEADLINE,
    )


def one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1, text
    assert "Traceback" not in text
    return lines[0]


def test_read_move_gripper_json(emulator) -> None:
    url = emulator().url
    out = cli("--port", url, "--json", "read")
    assert out.returncode == 0, out.stderr
    state = json.loads(out.stdout)
    assert len(state["joints"]) == 5 and len(state["encoders"]) == 6 and len(state["flags"]) == 6
    out = cli("--port", url, "move", "0.5", "1.0", "0.3", "-0.2", "0.4", "--json")
    assert out.returncode == 0, out.stderr
    moved = json.loads(out.stdout)
    assert moved["targets"] == [2271, -13336, 1674, 16061, 3349]  # by hand, docs/katana.md
    assert abs(moved["encoders"][1] - -13336) <= 100
    assert moved["joints"][0] == pytest.approx(0.5, abs=0.0125)
    assert cli("--port", url, "gripper", "close").returncode == 0
    out = cli("--port", url, "--json", "read")
    assert abs(json.loads(out.stdout)["encoders"][5] - -16768) <= 100  # closed: −16768
    info = cli("--port", url, "info")
    assert info.returncode == 0 and info.stdout.startswith("firmware: ")


def test_out_of_range_target_exits_2_with_nothing_sent(emulator, katana) -> None:
    url = emulator().url
    out = cli("--port", url, "move", "0", "2.5", "0", "0", "0")
    assert out.returncode == 2 and "joint 2" in one_line(out.stderr)
    assert cli("--port", url, "move", "0", "1").returncode == 2  # too few joints
    assert cli("--port", url, "gripper", "half").returncode == 2
    arm = katana(url)
    assert (
        max(abs(a - b) for a, b in zip(arm.read_encoders(), arm.read_encoders(), strict=True)) == 0
    )


@pytest.mark.parametrize(
    "args, names",
    [
        (["--port", "foo://x", "read"], "protocol 'foo' not known"),
        (["--port", "/dev/null", "--read-timeout", "-1", "read"], "--read-timeout: -1 is outside"),
        (["--port", "/dev/null", "--read-timeout", "inf", "read"], "not a finite number"),
        (["--port", "/dev/null", "--timeout", "nan", "move", "0", "1", "0", "0", "0"], "'nan'"),
        (["--port", "/dev/null", "--timeout", "0", "read"], "--timeout: 0 is outside"),
        (["--port", "/dev/null", "move", "0", "1", "0", "0", "x"], "invalid"),
        (["--port", "/dev/null", "fly"], "invalid choice: 'fly'"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(args: list[str], names: str) -> None:
    out = cli(*args)
    assert out.returncode == 2, out
    assert names in one_line(out.stderr)


def test_missing_port_exits_1_with_one_line() -> None:
    out = cli("--port", "/dev/does-not-exist", "read")
    assert out.returncode == 1 and "cannot use port /dev/does-not-exist" in one_line(out.stderr)


@pytest.mark.parametrize("style", ["ok0", "error"])
def test_refusal_exits_1_with_one_line_and_nothing_moved(emulator, katana, style) -> None:
    url = emulator("--refuse-style", style, calibrated=False).url
    before = katana(url).read_encoders()
    t0 = time.monotonic()
    out = cli("--port", url, "--json", "move", "0", "1", "0", "0", "0")
    took = time.monotonic() - t0
    assert out.returncode == 1, out
    line = one_line(out.stderr)
    assert "NotCalibrated" in line and "the arm refused move" in line
    assert json.loads(out.stdout)["error"] == "NotCalibrated"
    assert katana(url).read_encoders() == before
    print(f"refusal ({style}) answered in {took:.2f} s")  # the target (≤ 1 s) is in the bench


def test_device_lost_mid_move_exits_1_with_one_line(emulator) -> None:
    emu = emulator(time_scale=1.0)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hardware.katana",
            "--port",
            emu.url,
            "move",
            "2.5",
            "1",
            "0",
            "0",
            "0",
        ],
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(1.5)  # the CLI has started and the move (≈ 4 s) is under way
    emu.kill()
    try:
        _, err = proc.communicate(timeout=DEADLINE)
    finally:
        proc.kill()
    assert proc.returncode == 1, err
    line = one_line(err)
    assert "DeviceLost" in line or "DeviceTimeout" in line, line


def test_tcp_emulator_and_socket_url(emulator) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = emulator(tcp=port).url
    assert url == f"socket://127.0.0.1:{port}"
    with Katana.open(url, poll_interval=0.01) as arm:
        assert arm.move_joints([0.5, 1.0, 0.3, -0.2, 0.4])[2] == -13336
    out = cli("--port", url, "--json", "read")
    assert out.returncode == 0 and abs(json.loads(out.stdout)["encoders"][1] - -13336) <= 100
