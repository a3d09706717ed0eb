"""The Katana Native Interface serial protocol, byte for byte (docs/katana.md).

Request frame: ``0x01, 0x18, N, payload[N], CRC_hi, CRC_lo``; reply frame: ``payload[M],
CRC_hi, CRC_lo`` with M fixed per command and byte 0 echoing the command (``cmd | 0x20``,
the letter in lower case). CRC-16/ARC over the payload only; integers are signed 16-bit
big-endian. A firmware error reply is a 3-byte frame starting with byte 192 instead of
the echo (`ERROR_FRAME_LEN`; what its two other bytes hold is not relied upon); the error
text is then requested with the payload ``00 00 00 C1`` (answer: 193, command, code, axis,
51 bytes of ASCII text, CRC; 57 bytes in all; framing it like any request is an inference).

Each command is a function returning a `Request`: the request payload, the reply payload
length and a decoder from the checked reply payload to a typed, frozen reply. Nothing
here does I/O.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

from .crc import crc16_arc
from .errors import BadCrc, BadEcho, ShortReply

START = 0x01
ADDRESS = 0x18  # 24: the master board
ERROR_FLAG = 192
ERROR_FRAME_LEN = 3  # 192 and two more bytes, as the real firmware (KNI asserts it)
ERROR_TEXT_FLAG = 193
ERROR_TEXT_LEN = 55  # reply payload: 193, command, code, axis, 51 bytes of text
ERROR_TEXT_CHARS = 51
NUM_MOTORS = 6

# `C` flags
MOTOR_OFF = 0
MOTOR_CALIBRATE = 4
MOTOR_FREEZE = 8
MOTOR_ON = 24
CLEAR_MOVEBUFFER = 32
SET_ACTUAL_POSITION = 128  # added to the SID

# motor status flags (msf)
MSF_MECH_STOP = 1
MSF_MAX_POS = 2
MSF_CALIBRATING = 4
MSF_IDLE = 8
MSF_MOVING = 16
MSF_CRASHED = 40
MSF_POLY_DONE = 88
MSF_BUFFER_FULL = 152
MSF_NOT_VALID = 128
IDLE_FLAGS = frozenset({MSF_IDLE, MSF_POLY_DONE})
MOVING_FLAGS = frozenset({MSF_MOVING, MSF_BUFFER_FULL})

# `S` parameter blocks
PARAM_SPEED_LIMITS = 3  # b1, b2: speed limits (ticks per 10 ms) of the two directions

# trajectory `moreflag` / `exactflag`
MORE_START = 0  # start now, more segments follow
MORE_LAST = 1  # the last segment
MORE_HOLD = 2  # buffer, do not start yet
EXACT_HOLD = 1  # hold the position afterwards
EXACT_NO_GRIPPER = 2

R = TypeVar("R")


@dataclass(frozen=True)
class Request(Generic[R]):
    """One command: the request payload, its reply payload length and reply decoder.
    `idempotent`: sending it twice does no harm (a lost or corrupted reply is retried):
    reads, and `C` (it sets a state and an absolute target, so a repeat sets the same
    ones); segment uploads and starts are not (a repeated `H` would replay a segment)."""

    payload: bytes
    reply_len: int
    decode: Callable[[bytes], R]
    idempotent: bool = True

    @property
    def command(self) -> int:
        return self.payload[0]

    @property
    def name(self) -> str:
        """The command for messages: its letter, or its hex value."""
        c = self.command
        return repr(chr(c)) if 32 < c < 127 else f"{c:#04x}"

    @property
    def echo(self) -> int:
        """The byte that must open the reply."""
        return ERROR_TEXT_FLAG if self.payload == ERROR_TEXT_PAYLOAD else self.payload[0] | 0x20


def frame(payload: bytes) -> bytes:
    """The request frame for `payload`: start, address, length, payload, CRC (big-endian)."""
    if not 0 < len(payload) < 256:
        raise ValueError(f"payload length {len(payload)} outside 1…255")
    return bytes((START, ADDRESS, len(payload))) + payload + crc16_arc(payload).to_bytes(2, "big")


def unframe_request(data: bytes) -> tuple[bytes, int]:
    """Parse one request frame from the start of `data`: (payload, bytes consumed).
    Raises ShortReply when `data` holds only part of a frame, BadCrc on a wrong CRC and
    ValueError when `data` does not start with a frame header."""
    if len(data) < 3:
        raise ShortReply("incomplete request header")
    if data[0] != START or data[1] != ADDRESS or data[2] == 0:
        raise ValueError("not a request frame header")
    n = data[2]
    if len(data) < 3 + n + 2:
        raise ShortReply("incomplete request frame")
    payload = bytes(data[3 : 3 + n])
    if int.from_bytes(data[3 + n : 5 + n], "big") != crc16_arc(payload):
        raise BadCrc("request CRC mismatch")
    return payload, 5 + n


def reply_frame(payload: bytes) -> bytes:
    """A reply frame: payload then its CRC (big-endian)."""
    return bytes(payload) + crc16_arc(payload).to_bytes(2, "big")


def check_reply(raw: bytes, request: Request[R]) -> bytes:
    """The payload of a complete raw reply to `request`, after the length, CRC and echo
    checks (ShortReply, BadCrc, BadEcho)."""
    if len(raw) < request.reply_len + 2:
        raise ShortReply(f"reply to {request.name} has {len(raw)} of {request.reply_len + 2} bytes")
    payload, crc = raw[: request.reply_len], raw[request.reply_len : request.reply_len + 2]
    if int.from_bytes(crc, "big") != crc16_arc(payload):
        raise BadCrc(f"reply CRC {crc.hex()} does not match its payload {payload.hex(' ')}")
    if payload[0] != request.echo:
        raise BadEcho(f"reply starts with {payload[0]:#04x}, expected {request.echo:#04x}")
    return bytes(payload)


def i16(value: int) -> bytes:
    """Signed 16-bit big-endian; ValueError outside −32768…32767."""
    if not -32768 <= value <= 32767:
        raise ValueError(f"{value} does not fit a signed 16-bit field")
    return struct.pack(">h", value)


def _u8(value: int, what: str) -> int:
    if not 0 <= value <= 255:
        raise ValueError(f"{what} {value} does not fit a byte")
    return value


def _sid(sid: int, allow_all: bool = False) -> int:
    if not (0 if allow_all else 1) <= sid <= NUM_MOTORS:
        raise ValueError(f"motor SID {sid} outside {'0' if allow_all else '1'}…{NUM_MOTORS}")
    return sid


# ---- typed replies -------------------------------------------------------------------


@dataclass(frozen=True)
class FirmwareVersion:
    version: int
    revision: int

    def __str__(self) -> str:
        return f"{self.version}.{self.revision}"


@dataclass(frozen=True)
class Echo:
    pass


@dataclass(frozen=True)
class Identification:
    text: str


@dataclass(frozen=True)
class Ack:
    """A plain acknowledgement: ok (≠ 0 in the reply) and any extra reply bytes."""

    ok: bool
    extra: bytes = b""


@dataclass(frozen=True)
class MotorState:
    """One motor's state (`D`): status flag, position (ticks), velocity (ticks per 10 ms),
    PWM (signed byte)."""

    sid: int
    ok: bool
    msf: int
    position: int
    velocity: int
    pwm: int


@dataclass(frozen=True)
class Sensors:
    ok: bool
    values: tuple[int, ...]


@dataclass(frozen=True)
class ErrorText:
    command: int
    code: int
    axis: int
    text: str


@dataclass(frozen=True)
class Parameters:
    values: bytes


# ---- commands ------------------------------------------------------------------------


def get_firmware() -> Request[FirmwareVersion]:
    """`B`: the master firmware version."""
    return Request(b"B", 3, lambda p: FirmwareVersion(p[1], p[2]))


def ping() -> Request[Echo]:
    """`Z`: echo."""
    return Request(b"Z", 1, lambda p: Echo())


def identify() -> Request[Identification]:
    """`Y`: the identification string (83 ASCII bytes, NUL padded)."""
    return Request(
        b"Y", 84, lambda p: Identification(p[1:].split(b"\0", 1)[0].decode("ascii", "replace"))
    )


def set_motor(sid: int, flag: int, position: int, actual: bool = False) -> Request[Ack]:
    """`C`: set motor `sid` (0 = all) to `flag` (OFF/CALIBRATE/FREEZE/ON/CLEAR_MOVEBUFFER)
    with target `position` (ticks); `actual` sets the actual position instead (SID+128).
    Safe to repeat: the same flag and absolute target again change nothing."""
    b1 = _sid(sid, allow_all=True) + (SET_ACTUAL_POSITION if actual else 0)
    payload = bytes((ord("C"), b1, _u8(flag, "flag"))) + i16(position)
    return Request(payload, 3, lambda p: Ack(p[1] != 0, p[2:]))


def _decode_motor_state(sid: int) -> Callable[[bytes], MotorState]:
    def decode(p: bytes) -> MotorState:
        position, velocity = struct.unpack(">hh", p[3:7])
        return MotorState(sid, p[1] != 0, p[2], position, velocity, struct.unpack(">b", p[7:8])[0])

    return decode


def motor_state(sid: int) -> Request[MotorState]:
    """`D`: one motor's flag, position, velocity and PWM."""
    return Request(bytes((ord("D"), _sid(sid))), 8, _decode_motor_state(sid))


def positions() -> Request[tuple[int, ...]]:
    """`N 3 0`: all six encoder positions (ticks)."""
    return Request(b"N\x03\x00", 13, lambda p: struct.unpack(">6h", p[1:13]))


def flags() -> Request[tuple[int, ...]]:
    """`N 1 0`: all six motor status flags (one byte per motor in reply bytes 1–6)."""
    return Request(b"N\x01\x00", 13, lambda p: tuple(p[1:7]))


def sensors() -> Request[Sensors]:
    """`E 15`: the gripper / finger sensor bytes."""
    return Request(b"E\x0f", 18, lambda p: Sensors(p[1] != 0, tuple(p[2:18])))


@dataclass(frozen=True)
class Segment:
    """One polynomial segment of one motor: target (ticks), duration (10 ms units) and
    the coefficients of position(t) = p0 + p1·t/64 + p2·t²/1024 + p3·t³/32768 (ticks,
    t in 10 ms ticks since the segment's start)."""

    target: int
    duration: int
    p0: int
    p1: int
    p2: int
    p3: int

    def position(self, t: float) -> float:
        """Position (ticks) at t (10 ms ticks since the start; clamped to the segment)."""
        t = min(max(t, 0.0), float(self.duration))
        return self.p0 + self.p1 * t / 64 + self.p2 * t * t / 1024 + self.p3 * t**3 / 32768

    def coefficients(self) -> bytes:
        return b"".join(i16(v) for v in (self.p0, self.p1, self.p2, self.p3))


def poly_segment(sid: int, segment: Segment) -> Request[Ack]:
    """`G`: load one polynomial segment for motor `sid`."""
    payload = bytes((ord("G"), _sid(sid))) + i16(segment.target) + i16(segment.duration)
    return Request(payload + segment.coefficients(), 2, lambda p: Ack(p[1] != 0), False)


def start_segments(moreflag: int = MORE_LAST, exactflag: int = EXACT_HOLD) -> Request[Ack]:
    """`G`+128 (0xC7): start the loaded `G` segments."""
    return Request(
        bytes((0xC7, _u8(moreflag, "moreflag"), _u8(exactflag, "exactflag"))),
        2,
        lambda p: Ack(p[1] != 0),
        False,
    )


def trajectory_segment(
    segments: Sequence[Segment], moreflag: int, exactflag: int = EXACT_HOLD
) -> Request[Ack]:
    """`H`: one trajectory segment for all six motors (Katana 400/450): per motor
    duration, target, p0..p3, then moreflag and exactflag."""
    if len(segments) != NUM_MOTORS:
        raise ValueError(f"an H segment needs {NUM_MOTORS} motor segments, got {len(segments)}")
    body = b"".join(i16(s.duration) + i16(s.target) + s.coefficients() for s in segments)
    payload = b"H" + body + bytes((_u8(moreflag, "moreflag"), _u8(exactflag, "exactflag")))
    return Request(payload, 3, lambda p: Ack(p[1] != 0, p[2:]), False)


def crash_limits(motor: int, on: bool) -> Request[Ack]:
    """`A`: crash limits of `motor` (0 = all) on or off."""
    return Request(
        bytes((ord("A"), _sid(motor, allow_all=True), int(on))), 2, lambda p: Ack(p[1] != 0)
    )


def parameters(sid: int, sub: int, b1: int = 0, b2: int = 0, b3: int = 0) -> Request[Parameters]:
    """`S`: set (sub 1–239) or read back (240–255) the parameter block `sub` of `sid`."""
    payload = bytes(
        (
            ord("S"),
            _sid(sid, allow_all=True),
            _u8(sub, "sub"),
            _u8(b1, "b1"),
            _u8(b2, "b2"),
            _u8(b3, "b3"),
        )
    )
    return Request(payload, 6, lambda p: Parameters(p[1:]))


ERROR_TEXT_PAYLOAD = b"\x00\x00\x00\xc1"


def _decode_error_text(p: bytes) -> ErrorText:
    text = p[4:].split(b"\0", 1)[0].decode("ascii", "replace").strip()
    return ErrorText(p[1], struct.unpack(">b", p[2:3])[0], p[3], text)


def error_text() -> Request[ErrorText]:
    """The firmware's last error: command, signed code, axis and text."""
    return Request(ERROR_TEXT_PAYLOAD, ERROR_TEXT_LEN, _decode_error_text)
