"""`python -m hardware.base` (docs/interfaces.md) against the emulator, as processes: info,
drive with --json, odom, stop, exits 0 / 1 / 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sim_stubs.base import Faults, PioneerEmulator

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(60)


def run(*args: str, timeout: float = 30) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hardware.base", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture
def emu():
    e = PioneerEmulator(time_scale=5.0)
    yield e
    e.close()


def test_info_drive_odom_stop(emu: PioneerEmulator) -> None:
    port = emu.serve_pty()
    r = run("--port", port, "info")
    assert r.returncode == 0, r.stderr
    assert "subclass: p3dx" in r.stdout
    r = run("--port", port, "--json", "drive", "0.3", "0.2", "1.0")
    assert r.returncode == 0, r.stderr
    pose = json.loads(r.stdout.strip().splitlines()[-1])
    assert {"x", "y", "theta"} <= set(pose) and pose["frame"] == "odom"
    assert pose["x"] > 0.5
    assert emu.velocity() == (0.0, 0.0)  # returned stopped
    ox, oy, _ = emu.odometry_pose()
    assert abs(pose["x"] - ox) < 0.002 and abs(pose["y"] - oy) < 0.002
    r = run("--port", port, "odom", "--json")
    assert r.returncode == 0 and json.loads(r.stdout.splitlines()[-1])["x"] == pose["x"]
    r = run("--port", port, "stop")
    assert r.returncode == 0, r.stderr
    assert not emu.session_open  # ENABLE 0 + CLOSE on the way out


@pytest.mark.parametrize(
    "args",
    [
        ("drive", "2.5", "0", "1"),
        ("drive", "0.1", "9", "1"),
        ("drive", "nan", "0", "1"),
        ("drive", "0.1", "0"),
        ("drive", "0.1", "0", "-1"),
        ("fly",),
    ],
)
def test_bad_arguments_exit_2_nothing_sent(emu: PioneerEmulator, args: tuple[str, ...]) -> None:
    port = emu.serve_pty()
    r = run("--port", port, *args)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) <= 3 and "Traceback" not in r.stderr
    assert emu.stats.packets == 0


def test_device_errors_exit_1_in_one_line(tmp_path: Path) -> None:
    r = run("--port", str(tmp_path / "no-such-tty"), "info")
    assert r.returncode == 1
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    mute = PioneerEmulator(realtime=False)
    mute.feed = lambda data: None  # type: ignore[method-assign]  # hears nothing, says nothing
    try:
        r = run("--port", mute.serve_pty(), "info")
        assert r.returncode == 1 and "NoAnswer" in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    finally:
        mute.close()


def test_stall_during_drive_exits_1() -> None:
    e = PioneerEmulator(time_scale=5.0, faults=Faults(stall_at=1.0, stall_for=30.0))
    try:
        r = run("--port", e.serve_pty(), "drive", "0.2", "0", "2")
        assert r.returncode == 1
        assert "Stalled" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    finally:
        e.close()


def test_silence_exits_1_in_one_line() -> None:
    e = PioneerEmulator(time_scale=5.0, faults=Faults(silence_at=1.0))
    try:
        r = run("--port", e.serve_pty(), "--silence-timeout", "0.5", "drive", "0.2", "0", "4")
        assert r.returncode == 1, r.stdout
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "silent" in r.stderr or "SIP" in r.stderr
    finally:
        e.close()


def test_frozen_driver_process_is_stopped_by_the_watchdog() -> None:
    """The real driver (the CLI's drive) frozen with SIGSTOP: the emulator's watchdog
    halts the base. Woken up, the driver finds its link silent for too long: it
    reconnects, and drive ends with exit 1 naming the loss; the base stays stopped."""
    import signal

    from .conftest import wait_until

    e = PioneerEmulator(time_scale=2.0)
    proc = subprocess.Popen(
        [sys.executable, "-m", "hardware.base", "--port", e.serve_pty(), "drive", "0.2", "0", "30"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_until(lambda: e.velocity()[0] > 0.15, 20, "the drive")
        assert e.stats.watchdog_trips == 0
        proc.send_signal(signal.SIGSTOP)
        wait_until(lambda: e.halted, 10, "the watchdog")
        wait_until(lambda: e.velocity()[0] == 0.0, 10, "the halt")
        proc.send_signal(signal.SIGCONT)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 1, err
        assert "lost" in err and len(err.strip().splitlines()) == 1, err
        assert e.velocity() == (0.0, 0.0) and not e.motors_enabled
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGCONT)
            proc.kill()
            proc.wait(10)
        e.close()


@pytest.mark.parametrize("module", ["hardware.base", "hardware.base.node"])
def test_unknown_url_scheme_is_a_usage_error_in_one_line(module: str) -> None:
    extra = ("info",) if module == "hardware.base" else ("--robot", "r1")
    r = subprocess.run(
        [sys.executable, "-m", module, "--port", "foo://x", *extra],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"python -m {module}: error: --port: cannot use serial URL 'foo://x': "
        "invalid URL, protocol 'foo' not known"
    ]
