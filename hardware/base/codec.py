"""ARCOS packets (docs/base.md): framing with the checksum, command arguments, the
incremental reader that drops corrupt packets and re-synchronises on the next header,
and the parsers of the robot's packets (SYNC2 identity, standard SIP, CONFIG).

Wire facts: header FA FB, a count N of the bytes that follow it (ID, data, 2 checksum
bytes), data integers 16-bit little-endian, checksum high byte first."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

HEADER = b"\xfa\xfb"
MAX_PACKET = 200  # bytes of a packet we send, header included
MAX_COUNT = 204  # a count byte above this is garbage, not a packet

ARG_POS, ARG_NEG, ARG_STR = 0x3B, 0x1B, 0x2B
SIP_IDS = frozenset((0x32, 0x33))
CONFIG_ID = 0x20
THETA_UNITS = 4096  # THPOS per revolution


class Cmd:
    """Client command numbers."""

    SYNC0, SYNC1, SYNC2 = 0, 1, 2
    PULSE, OPEN, CLOSE = 0, 1, 2
    ENABLE = 4
    SETA = 5
    SETV = 6
    SETO = 7
    MOVE = 8
    SETRV = 10
    VEL = 11
    HEAD = 12
    DHEAD = 13
    CONFIG = 18
    RVEL = 21
    SETRA = 23
    STOP = 29
    VEL2 = 32
    HOSTBAUD = 50
    ESTOP = 55


def checksum(body: bytes) -> int:
    """Over ID + data: big-endian 16-bit words summed modulo 2¹⁶, an odd last byte XORed."""
    c = 0
    even = len(body) & ~1
    for i in range(0, even, 2):
        c = (c + ((body[i] << 8) | body[i + 1])) & 0xFFFF
    if len(body) & 1:
        c ^= body[-1]
    return c


def frame(pid: int, data: bytes = b"") -> bytes:
    """One packet: header, count, ID, data, checksum (high byte first)."""
    body = bytes([pid & 0xFF]) + bytes(data)
    if len(body) + 5 > MAX_PACKET:
        raise ValueError(f"packet of {len(body) + 5} bytes exceeds {MAX_PACKET}")
    return HEADER + bytes([len(body) + 2]) + body + checksum(body).to_bytes(2, "big")


def command(cmd: int, arg: int | None = None) -> bytes:
    """A command with no argument or a signed integer argument (|arg| ≤ 65535): type
    byte 0x3B (≥ 0) or 0x1B (< 0, magnitude follows), then 16 bits little-endian."""
    if arg is None:
        return frame(cmd)
    arg = int(arg)
    if abs(arg) > 0xFFFF:
        raise ValueError(f"argument {arg} of command {cmd} does not fit 16 bits")
    kind = ARG_POS if arg >= 0 else ARG_NEG
    return frame(cmd, bytes([kind]) + abs(arg).to_bytes(2, "little"))


def string_command(cmd: int, text: bytes) -> bytes:
    """A command with a string argument: 0x2B, a length byte, the characters."""
    if len(text) > 190:
        raise ValueError("string argument longer than 190 bytes")
    return frame(cmd, bytes([ARG_STR, len(text)]) + bytes(text))


@dataclass
class ReaderStats:
    packets: int = 0
    bad_checksums: int = 0
    garbage_bytes: int = 0


class PacketReader:
    """Incremental reader: `feed(bytes)` → complete valid packets as (id, data). A bad
    checksum or an impossible count drops the frame and resumes at the next header."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = ReaderStats()

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        buf, out = self._buf, []
        buf += data
        while True:
            start = buf.find(HEADER)
            if start < 0:
                keep = 1 if buf[-1:] == HEADER[:1] else 0
                self.stats.garbage_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                return out
            self.stats.garbage_bytes += start
            del buf[:start]
            if len(buf) < 3:
                return out
            n = buf[2]
            if not 3 <= n <= MAX_COUNT:
                self.stats.garbage_bytes += 2
                del buf[:2]
                continue
            if len(buf) < 3 + n:
                return out
            body = bytes(buf[3 : 1 + n])
            if checksum(body) != int.from_bytes(buf[1 + n : 3 + n], "big"):
                self.stats.bad_checksums += 1
                del buf[:2]
                continue
            del buf[: 3 + n]
            self.stats.packets += 1
            out.append((body[0], body[1:]))


class _Cursor:
    """Reads little-endian fields from a packet's data; `left` bytes remain."""

    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    @property
    def left(self) -> int:
        return len(self.data) - self.pos

    def take(self, fmt: str) -> int:
        size = struct.calcsize(fmt)
        if self.left < size:
            raise ValueError(f"packet ends at byte {self.pos}, {size} more expected")
        (value,) = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += size
        return value

    def text(self) -> str:
        end = self.data.find(b"\0", self.pos)
        if end < 0:
            raise ValueError("string without its NUL terminator")
        s = self.data[self.pos : end].decode("latin-1")
        self.pos = end + 1
        return s


@dataclass(frozen=True)
class Identity:
    """The SYNC2 reply: robot name, class and subclass (e.g. "Pioneer", "p3dx")."""

    name: str
    robot_class: str
    subclass: str


def parse_identity(data: bytes) -> Identity:
    parts = data.split(b"\0")
    if len(parts) < 3:
        raise ValueError(f"SYNC2 reply {data[:40]!r} lacks name, class and subclass")
    name, cls, sub = (p.decode("latin-1").strip() for p in parts[:3])
    return Identity(name, cls, sub)


@dataclass(frozen=True)
class Sip:
    """A standard SIP in wire units: xpos, ypos (15-bit counters), thpos (4096 / rev),
    wheel velocities (mm/s), battery (0.1 V), stall/bumper bits, flags; `rot_vel`
    (0.1 deg/s) and `battery_x10` when the optional tail is present."""

    moving: bool
    xpos: int
    ypos: int
    thpos: int
    left_vel: int
    right_vel: int
    battery: int
    stall_bumpers: int
    control: int
    flags: int
    compass: int
    sonar: tuple[tuple[int, int], ...]
    battery_x10: int | None = None
    rot_vel: int | None = None
    fault_flags: int | None = None

    @property
    def left_stalled(self) -> bool:
        return bool(self.stall_bumpers & 0x0001)

    @property
    def right_stalled(self) -> bool:
        return bool(self.stall_bumpers & 0x0100)

    @property
    def motors_enabled(self) -> bool:
        return bool(self.flags & 0x0001)

    @property
    def theta(self) -> float:
        """THPOS in rad."""
        return self.thpos * 2 * math.pi / THETA_UNITS

    @property
    def voltage(self) -> float:
        """Battery in V (the finer tail field when present)."""
        return (self.battery_x10 if self.battery_x10 else self.battery) / 10.0


def parse_sip(pid: int, data: bytes) -> Sip:
    """A standard SIP (ID 0x32 stopped, 0x33 moving); ValueError names a short packet."""
    c = _Cursor(data)
    x, y, th = c.take("H") & 0x7FFF, c.take("H") & 0x7FFF, c.take("h")
    lv, rv, batt = c.take("h"), c.take("h"), c.take("B")
    stall, control, flags, compass = c.take("H"), c.take("h"), c.take("H"), c.take("B")
    sonar = tuple((c.take("B"), c.take("H")) for _ in range(c.take("B")))
    tail: list[int | None] = [None, None, None]
    if c.left >= 5:
        c.pos += 5  # gripper state, analog port, analog, digital in, digital out
        if c.left >= 2:
            tail[0] = c.take("H")
        if c.left >= 1:
            c.take("B")  # charge state
        if c.left >= 2:
            tail[1] = c.take("h")
        if c.left >= 2:
            tail[2] = c.take("H")
    return Sip(pid == 0x33, x, y, th, lv, rv, batt, stall, control, flags, compass, sonar, *tail)


@dataclass(frozen=True)
class RobotConfig:
    """The CONFIG packet's fields the driver uses (wire units: mm/s, deg/s, mm/s²)."""

    robot_class: str
    subclass: str
    serial: str
    rot_vel_top: int
    trans_vel_top: int
    name: str
    sip_cycle_ms: int
    watchdog_ms: int
    rot_vel_max: int
    trans_vel_max: int
    rot_accel: int
    rot_decel: int
    trans_accel: int
    trans_decel: int
    firmware: str | None = None


def parse_config(data: bytes) -> RobotConfig:
    """The CONFIG reply (ID 0x20) up to the firmware version, where present."""
    c = _Cursor(data)
    cls, sub, serial = c.text(), c.text(), c.text()
    c.take("B")
    rot_top, trans_top = c.take("H"), c.take("H")
    c.pos += 6  # accel tops, PWM max
    name = c.text()
    cycle = c.take("B")
    c.pos += 2 + 2 + 2 + 1 + 2 + 2  # bauds, gripper, sonars, low battery, rev count
    watchdog = c.take("H")
    c.pos += 1 + 2 + 2 + 2 + 2  # normal packets, stall value/count, joystick
    rot_max, trans_max, rot_acc, rot_dec = c.take("H"), c.take("H"), c.take("H"), c.take("H")
    c.pos += 6
    trans_acc, trans_dec = c.take("H"), c.take("H")
    firmware = None
    try:
        c.pos += 6 + 4 + 1 + 1 + 2 + 2 + 2 + 2
        firmware = c.text()
    except ValueError:
        pass
    return RobotConfig(
        cls,
        sub,
        serial,
        rot_top,
        trans_top,
        name,
        cycle,
        watchdog,
        rot_max,
        trans_max,
        rot_acc,
        rot_dec,
        trans_acc,
        trans_dec,
        firmware,
    )
