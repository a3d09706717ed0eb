"""A minimal client of the emulator for tests and tools: frame a request, get the checked
reply payload back, and a manual clock to drive the emulated time by hand."""

from __future__ import annotations

import struct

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
