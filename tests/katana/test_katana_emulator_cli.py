"""`python -m sim_stubs.katana`: every fault flag of the command line at work over TCP and
a pty, the seeded faults repeatable, and bad flags refused in one line (exit 2)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import serial

from sim_stubs.katana import request_frame
from sim_stubs.katana.probe import check, launch, set_motor

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
Z_REPLY = bytes.fromhex("7a e3 81")


@contextmanager
def emulator(*flags: str) -> Iterator[str]:
    """The CLI running with `flags`; yields its first stdout line."""
    proc, line = launch(*flags)
    try:
        yield line
    finally:
        proc.terminate()
        assert proc.wait(10) == 0


@contextmanager
def connect(url: str) -> Iterator[socket.socket]:
    host, port = url.removeprefix("socket://").split(":")
    with socket.create_connection((host, int(port)), timeout=5.0) as sock:
        yield sock


def exchange(sock: socket.socket, payload: bytes, size: int, wait: float = 5.0) -> bytes | None:
    """One request; the raw reply of `size` bytes, None when nothing came within `wait` s
    (short only where silence is expected)."""
    sock.settimeout(wait)
    sock.sendall(request_frame(payload))
    out = b""
    try:
        while len(out) < size:
            chunk = sock.recv(size - len(out))
            if not chunk:
                break
            out += chunk
    except TimeoutError:
        return out or None
    return out


def test_tcp_port_0_and_the_crash_flags() -> None:
    with (
        emulator(
            "--tcp",
            "0",
            "--calibrated",
            "--time-scale",
            "25",
            "--crash-motor",
            "2",
            "--crash-after-move",
            "0.2",
        ) as url,
        connect(url) as sock,
    ):
        assert url.startswith("socket://127.0.0.1:")
        assert check(exchange(sock, set_motor(2, 24, -20000), 5)) == b"c\x01\x02"
        deadline = time.monotonic() + 5.0
        while (flags := check(exchange(sock, b"N\x01\x00", 15))[1:7])[1] != 40:
            assert time.monotonic() < deadline, flags
        assert flags == bytes((8, 40, 8, 8, 8, 8))


def test_pty_and_silence_after() -> None:
    with emulator("--pty", "--silence-after", "2") as path:
        assert path.startswith("/dev/")
        with serial.Serial(path, 57600, timeout=5.0) as tty:
            for _ in range(2):
                tty.write(request_frame(b"Z"))
                assert tty.read(3) == Z_REPLY
            tty.timeout = 0.3  # silence expected now
            tty.write(request_frame(b"Z"))
            assert tty.read(3) == b""


def test_corrupt_and_drop_rates() -> None:
    with emulator("--tcp", "0", "--corrupt-rate", "1") as url, connect(url) as sock:
        raw = exchange(sock, b"Z", 3)
        assert raw is not None and raw[:1] == b"z" and raw != Z_REPLY
    with emulator("--tcp", "0", "--drop-rate", "1") as url, connect(url) as sock:
        assert exchange(sock, b"Z", 3, wait=0.3) is None


def pattern(*flags: str) -> str:
    with emulator("--tcp", "0", *flags) as url, connect(url) as sock:
        return "".join(
            "." if r == Z_REPLY else "x" for r in (exchange(sock, b"Z", 3) for _ in range(40))
        )


def test_seeded_faults_repeat() -> None:
    a = pattern("--corrupt-rate", "0.5", "--seed", "7")
    assert a == pattern("--corrupt-rate", "0.5", "--seed", "7")
    assert a != pattern("--corrupt-rate", "0.5", "--seed", "8")
    assert 5 < a.count("x") < 35


def test_refuse_style_and_uncalibrated_start() -> None:
    with emulator("--tcp", "0", "--refuse-style", "error") as url, connect(url) as sock:
        assert exchange(sock, set_motor(1, 24, 0), 3) == bytes.fromhex("c0 50 00")
    with emulator("--tcp", "0") as url, connect(url) as sock:
        assert check(exchange(sock, set_motor(1, 24, 0), 5)) == b"c\x00\x00"


@pytest.mark.parametrize(
    "flags",
    [
        ["--pty", "--corrupt-rate", "1.5"],
        ["--pty", "--drop-rate", "nan"],
        ["--pty", "--refuse-style", "maybe"],
        ["--pty", "--tcp", "1"],
        ["--pty", "--crash-motor", "7"],
        ["--pty", "--time-scale", "0"],
        ["--pty", "--silence-after", "-1"],
        ["--tcp", "70000"],
        [],
    ],
)
def test_bad_flags_exit_2_in_one_line(flags: list[str]) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "sim_stubs.katana", *flags],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
