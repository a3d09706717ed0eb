"""A minimal client of the emulator for tests and tools: frame a request, get the checked
reply payload back, and a manual clock to drive the emulated time by hand."""

from __future__ import annotations

import os
import select
import struct
import subprocess
import sys
from pathlib import Path

from .constants import ERROR_FLAG
from .firmware import KatanaFirmware
from .framing import crc16_arc


class ManualClock:
    """A real-time source (s) that moves only when told: `clock.t += 0.5`."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class BadReply(Exception):
    """No reply, or a reply whose CRC does not match."""


def check(raw: bytes | None) -> bytes:
    """The payload of a raw reply frame (BadReply if missing or its CRC is wrong); the
    error frame gives ``b"\\xc0"``."""
    if raw is None or len(raw) < 3:
        raise BadReply(f"no reply or a short one: {raw!r}")
    payload, crc = raw[:-2], struct.unpack(">H", raw[-2:])[0]
    if crc != crc16_arc(payload):
        raise BadReply(f"CRC {crc:#06x} does not match {payload.hex(' ')}")
    return payload


def ask(firmware: KatanaFirmware, payload: bytes) -> bytes:
    """Send one request payload to `firmware` in-process; the checked reply payload."""
    return check(firmware.respond(payload))


def refused(reply: bytes) -> bool:
    """True for the error frame or an ok = 0 reply."""
    return reply[0] == ERROR_FLAG or (len(reply) > 1 and reply[1] == 0)


def set_motor(sid: int, flag: int, position: int, actual: bool = False) -> bytes:
    """The `C` request payload."""
    return bytes((ord("C"), sid | (0x80 if actual else 0), flag)) + struct.pack(">h", position)


def encoders(firmware: KatanaFirmware) -> tuple[int, ...]:
    """The six readings through `N, 3, 0`."""
    return struct.unpack(">6h", ask(firmware, b"N\x03\x00")[1:13])


def flags(firmware: KatanaFirmware) -> tuple[int, ...]:
    """The six motor status flags through `N, 1, 0`."""
    return tuple(ask(firmware, b"N\x01\x00")[1:7])


def motor(firmware: KatanaFirmware, sid: int) -> tuple[int, int, int]:
    """(msf, position, velocity) of motor `sid` through `D`."""
    d = ask(firmware, bytes((ord("D"), sid)))
    return d[2], *struct.unpack(">hh", d[3:7])


def launch(*flags: str, timeout: float = 20.0) -> tuple[subprocess.Popen[str], str]:
    """Start ``python -m sim_stubs.katana FLAGS`` (from this checkout); the process and its
    first stdout line (the pty path or ``socket://…``), read within `timeout` s. The caller
    terminates the process. RuntimeError if no line came in time."""
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_stubs.katana", *flags],
        cwd=root,
        env={**os.environ, "PYTHONPATH": str(root)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    line = proc.stdout.readline().strip() if ready else ""
    if not line:
        proc.kill()
        proc.wait(10)
        raise RuntimeError(f"the emulator printed nothing in {timeout} s: {flags}")
    return proc, line
