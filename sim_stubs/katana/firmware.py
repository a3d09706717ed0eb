"""The emulated Katana master board and its six motors (docs/katana.md, "Emulator").

`KatanaFirmware.respond` maps one request payload to the reply frame the firmware would
send; the motors move as closed-form functions of the emulated clock, evaluated when asked.
Each motor has a true position (ticks in the calibrated frame) between its two mechanical
stops, and an encoder reading = true position + an offset that setting the actual position
(`C, SID+128, …`) changes. A motor is calibrated when its actual position is set, while it
stands at a mechanical stop, to that stop's encoder value; until then motion commands are
refused, except a target beyond ±31000 (KNI's ±32000), which drives the motor to its stop.
Obstacles (the mechanical stops, a `block_motor` object) stall a motor: it stands still
with velocity 0 while its set point runs on; with crash limits on (`A`) it crashes (msf 40)
once the set point is `crash limit` ticks past the obstacle. A crash stops every motor.

Thread-safe: one lock guards the state; the world reads it from its own thread.
"""

from __future__ import annotations

import math
import random
import struct
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from . import constants as c
from .encoders import KATANA_6M180, ArmSpec
from .framing import error_frame, error_text, reply_frame
from .motor import CRASH_LIMIT, Motor
from .servers import PtyServer, Server, TcpServer
from .spline import Linear, Polynomial, Segment

IDENTIFICATION = "Katana 6M180 emulator (sim_stubs.katana)"
SEARCH_BEYOND = 31000  # |target| above this on an uncalibrated motor: search the stop
CALIBRATE_SEARCH_SPEED = 45  # ticks per 10 ms of a per-motor `C, SID, 4, ±T` search
FREEZE_SLACK = 10  # ticks: "freeze where it is" needs no calibration


@dataclass(frozen=True)
class Faults:
    """Injected faults. `crash_motor` (1-based) crashes `crash_after_move` emulated
    seconds after it starts its next move (once); `silence_after` answers that many
    requests, then nothing; a fraction `corrupt_rate` of replies get a wrong CRC; a
    fraction `drop_rate` are never sent; `refuse_style` "ok0" or "error"; `seed` seeds
    the corrupt/drop draws."""

    crash_motor: int | None = None
    crash_after_move: float = 0.5
    silence_after: int | None = None
    corrupt_rate: float = 0.0
    drop_rate: float = 0.0
    refuse_style: str = "ok0"
    seed: int = 0


@dataclass(frozen=True)
class EmulatorState:
    """The emulated arm now: time (emulated s), encoder readings (6, ticks), ROS joint
    angles of the five arm motors from their true positions (rad), flags (6), per-motor
    calibration."""

    time: float
    encoders: tuple[float, ...]
    joints: np.ndarray
    flags: tuple[int, ...]
    calibrated: tuple[bool, ...]


class _Refuse(Exception):
    def __init__(self, code: int, text: str, axis: int = 0) -> None:
        super().__init__(text)
        self.code, self.text, self.axis = code, text, axis


def _int16(v: float) -> int:
    return max(-32768, min(32767, round(v)))


class KatanaFirmware:
    """The emulated master board and motors; thread-safe. `respond` answers one request
    payload; the rest is the in-process API of the simulated world (encoders, joint angles,
    blocking and crashing a motor, serving on a pty or TCP port, the emulated clock)."""

    def __init__(
        self,
        model: ArmSpec | None = None,
        time_scale: float = 1.0,
        calibrated: bool = False,
        faults: Faults | None = None,
        calibration_time: float = 8.0,
        clock: Callable[[], float] = time.monotonic,
        read_latency: float = 0.0,
    ) -> None:
        """`model`: the emulator's own arm description (default the 6M180; anything else
        is ignored with a warning). `time_scale`: emulated seconds per real second.
        `calibration_time`: emulated s of an all-motor (`C, 0, 4, …`) calibration.
        `clock`: real time source (s). `read_latency`: real s before an `N` reply."""
        if not isinstance(model, ArmSpec):
            if model is not None:
                warnings.warn(
                    "KatanaFirmware uses its own arm description; the model passed is ignored",
                    DeprecationWarning,
                    stacklevel=2,
                )
            model = KATANA_6M180
        if not time_scale > 0:
            raise ValueError("time_scale must be positive")
        self.model = model
        self.faults = faults or Faults()
        self.calibration_time = calibration_time
        self.read_latency = read_latency
        self._clock = clock
        self._scale = float(time_scale)
        self._base_real, self._base_emulated = clock(), 0.0
        self._lock = threading.RLock()
        self._rng = random.Random(self.faults.seed)
        self._crash_armed = self.faults.crash_motor is not None
        self._crash_at: float | None = None
        self._hbuf: list[tuple[Segment | None, ...]] = []
        self._last_error: tuple[int, int, int, str] = (0, 0, 0, "no error")
        self._servers: list[Server] = []
        self.requests = 0  # complete, well-formed request frames received
        self.replies = 0  # reply frames sent
        self.bad_frames = 0  # frames with a wrong CRC, and garbage bytes skipped
        self.motors = [
            Motor(
                j, float(j.park if calibrated else (j.encoder_min + j.encoder_max) // 2), calibrated
            )
            for j in model.joints
        ]
        for m in self.motors:
            m.params[c.S_SPEED_LIMITS] = bytes((c.VELOCITY_LIMIT, c.VELOCITY_LIMIT, 0))
            m.params[c.S_CRASH_LIMIT] = struct.pack(">HB", CRASH_LIMIT, 0)

    # ---- clock ------------------------------------------------------------------------

    def now(self) -> float:
        """Emulated seconds since the start."""
        with self._lock:
            return self._base_emulated + (self._clock() - self._base_real) * self._scale

    @property
    def time_scale(self) -> float:
        """Emulated seconds per real second; may be changed while running."""
        return self._scale

    @time_scale.setter
    def time_scale(self, value: float) -> None:
        if not value > 0:
            raise ValueError("time_scale must be positive")
        with self._lock:
            real = self._clock()  # one reading: the emulated clock neither jumps nor stalls
            self._base_emulated += (real - self._base_real) * self._scale
            self._base_real, self._scale = real, float(value)

    # ---- the simulated world's API -----------------------------------------------------

    def motor_encoders(self) -> tuple[int, ...]:
        """The six encoder readings now (ticks, motor order, the gripper last), as `N`
        reports them."""
        with self._lock:
            t = self._settled()
            return tuple(_int16(m.reading(t)) for m in self.motors)

    def joint_angles(self) -> tuple[float, ...]:
        """The six KNI angles now (rad) of the motors' true positions, by this emulator's
        encoder model (equal to what the readings say once calibrated)."""
        with self._lock:
            t = self._settled()
            return tuple(m.spec.kni_angle(m.position(t)) for m in self.motors)

    def block_motor(self, index: int, encoder: int | None) -> None:
        """An obstacle: motor `index` (0-based) cannot move past reading `encoder` (ticks)
        in its current direction of travel (standing still: in the direction of
        `encoder`, or of its last motion when it stands at `encoder`); it stops there and
        reports it as its position (one already past it is held back to it). None removes
        the block: a move it held up goes on to its target."""
        with self._lock:
            t = self._settled()
            mot = self._motor_at(index)
            if encoder is None:
                mot.clear_block(t)
            elif not math.isfinite(encoder):
                raise ValueError(f"block position {encoder} of motor {index} is not finite")
            else:
                mot.set_block(encoder - mot.shift, t)

    def crash_motor(self, index: int) -> None:
        """Motor `index` (0-based) collides now: msf 40, every motor stops, as the
        `--crash-motor` fault does; `C, SID, 8, pos` (freeze) unblocks it."""
        with self._lock:
            t = self._settled()
            self._motor_at(index)
            self._collide(index + 1, t)

    def serve_pty(self) -> str:
        """Serve this firmware on a new pseudo-terminal from a thread; its device path."""
        server = PtyServer(self)
        self._servers.append(server)
        return server.path

    def serve_tcp(self, port: int = 0, host: str = "127.0.0.1") -> int:
        """Serve this firmware on TCP `host:port` from a thread (0: a free port); the port
        (clients open ``socket://host:port``). OSError if it cannot listen."""
        server = TcpServer(self, port, host)
        self._servers.append(server)
        return server.port

    def close(self) -> None:
        """Stop every server started by serve_pty / serve_tcp."""
        servers, self._servers = self._servers, []
        for server in servers:
            server.stop()

    def __enter__(self) -> KatanaFirmware:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def snapshot(self) -> EmulatorState:
        """The whole state now, in one consistent read."""
        with self._lock:
            t = self._settled()
            return EmulatorState(
                t,
                tuple(m.reading(t) for m in self.motors),
                np.array([m.spec.ros_angle(m.position(t)) for m in self.motors[:5]]),
                tuple(m.msf for m in self.motors),
                tuple(m.calibrated for m in self.motors),
            )

    def _motor_at(self, index: int) -> Motor:
        if not 0 <= index < c.NUM_MOTORS:
            raise IndexError(f"motor index {index} outside 0…{c.NUM_MOTORS - 1}")
        return self.motors[index]

    # ---- events: the end of motions, crashes --------------------------------------------

    def _settled(self) -> float:
        t = self.now()
        self._settle(t)
        return t

    def _settle(self, t: float) -> None:
        while True:
            events: list[tuple[float, int, bool]] = []
            if self._crash_at is not None and self._crash_at <= t:
                assert self.faults.crash_motor is not None
                events.append((self._crash_at, self.faults.crash_motor, True))
            for sid, mot in enumerate(self.motors, 1):
                tc = mot.crash_time()
                if tc is not None and tc <= t:
                    events.append((tc, sid, False))
            if not events:
                break
            tc, sid, injected = min(events)
            if injected:
                self._crash_at = None
                motion = self.motors[sid - 1].motion
                if motion is None or tc >= motion.end_time:
                    self._crash_armed = True  # its move ended first: wait for the next one
                    continue
            self._collide(sid, tc)
        for mot in self.motors:
            if mot.motion is not None and t >= mot.motion.end_time:
                mot.finish()

    def _collide(self, sid: int, t: float) -> None:
        for mot in self.motors:
            if mot.motion is not None:
                if t >= mot.motion.end_time:
                    mot.finish()
                else:
                    mot.halt(t)
                    mot.msf = c.MSF_IDLE
            mot.held = None  # a crash stops every motor's controller
        crashed = self.motors[sid - 1]
        crashed.crashed, crashed.msf = True, c.MSF_CRASHED

    # ---- requests ---------------------------------------------------------------------

    def respond(self, payload: bytes) -> bytes | None:
        """The reply frame to one request payload after the faults (None: no reply)."""
        with self._lock:
            self.requests += 1
            silence = self.faults.silence_after
            if silence is not None and self.replies >= silence:
                return None
            t = self._settled()
            try:
                reply = reply_frame(self._handle(payload, t))
            except _Refuse as r:
                self._last_error = (payload[0] if payload else 0, r.code, r.axis, r.text)
                if self.faults.refuse_style == "error" or r.code == c.ERR_UNKNOWN_COMMAND:
                    reply = error_frame()
                else:
                    reply = reply_frame(_ok0(payload))
            if self.faults.drop_rate and self._rng.random() < self.faults.drop_rate:
                return None
            if self.faults.corrupt_rate and self._rng.random() < self.faults.corrupt_rate:
                reply = reply[:-1] + bytes((reply[-1] ^ 0x5A,))
            self.replies += 1
            return reply

    def _handle(self, q: bytes, t: float) -> bytes:
        if q == c.ERROR_TEXT_REQUEST:
            return error_text(*self._last_error)
        if not q:
            raise _Refuse(c.ERR_UNKNOWN_COMMAND, "empty request")
        cmd = q[0]
        handler = self._handlers().get(cmd)
        if handler is None:
            raise _Refuse(c.ERR_UNKNOWN_COMMAND, f"unknown command {cmd:#04x}")
        if len(q) != c.REQUEST_LEN[cmd]:
            raise _Refuse(c.ERR_UNKNOWN_COMMAND, f"command {cmd:#04x} with {len(q)} bytes")
        return handler(q, t)

    def _handlers(self) -> dict[int, Callable[[bytes, float], bytes]]:
        return {
            ord("B"): lambda q, t: bytes((ord("b"), *c.FIRMWARE)),
            ord("Z"): lambda q, t: b"z",
            ord("Y"): lambda q, t: b"y" + IDENTIFICATION.encode().ljust(83, b"\0"),
            ord("C"): self._cmd_set,
            ord("D"): self._cmd_motor_state,
            ord("N"): self._cmd_all,
            ord("E"): lambda q, t: b"e\x01" + bytes(16),
            ord("V"): lambda q, t: bytes((ord("v"), 1, self._sid(q[1]), 2, 1, 0, 0)).ljust(
                13, b"\0"
            ),
            ord("G"): self._cmd_poly,
            ord("G") + 128: self._cmd_start,
            ord("H"): self._cmd_segment,
            ord("A"): self._cmd_crash_limits,
            ord("S"): self._cmd_parameters,
        }

    @staticmethod
    def _sid(raw: int, allow_all: bool = False) -> int:
        if not (0 if allow_all else 1) <= raw <= c.NUM_MOTORS:
            raise _Refuse(c.ERR_BAD_ARGUMENT, f"no motor {raw}")
        return raw

    def _sids(self, raw: int) -> range:
        sid = self._sid(raw, allow_all=True)
        return range(1, c.NUM_MOTORS + 1) if sid == 0 else range(sid, sid + 1)

    def _cmd_all(self, q: bytes, t: float) -> bytes:
        if q[1:3] == b"\x03\x00":
            return b"n" + struct.pack(">6h", *(_int16(m.reading(t)) for m in self.motors))
        if q[1:3] == b"\x01\x00":
            return (b"n" + bytes(m.msf for m in self.motors)).ljust(13, b"\0")
        raise _Refuse(c.ERR_UNKNOWN_COMMAND, f"unknown N request {q[1:3].hex()}")

    def _cmd_motor_state(self, q: bytes, t: float) -> bytes:
        m = self.motors[self._sid(q[1]) - 1]
        vel = _int16(m.velocity(t))
        pwm = max(-128, min(127, vel // 2))
        return b"d\x01" + bytes((m.msf,)) + struct.pack(">hhb", _int16(m.reading(t)), vel, pwm)

    def _cmd_crash_limits(self, q: bytes, t: float) -> bytes:
        for sid in self._sids(q[1]):
            m = self.motors[sid - 1]
            if q[2] and not m.crash_check:
                m.checked_since = t
            m.crash_check = q[2] != 0
        return b"a\x01"

    def _cmd_parameters(self, q: bytes, t: float) -> bytes:
        sub, values = q[2], q[3:6]
        if sub >= c.S_READ_BACK:
            m = self.motors[self._sid(q[1]) - 1]
            values = m.params.get(sub - c.S_READ_BACK, bytes(3))
        else:
            for sid in self._sids(q[1]):
                self._set_parameters(sid, sub, values)
        return b"s" + q[1:3] + values

    def _set_parameters(self, sid: int, sub: int, values: bytes) -> None:
        m = self.motors[sid - 1]
        if sub == c.S_SPEED_LIMITS:
            if not (values[0] and values[1]):
                raise _Refuse(c.ERR_BAD_ARGUMENT, f"motor {sid} speed limit 0", sid)
            m.speed_up = min(values[0], self.model.velocity_limit)
            m.speed_down = min(values[1], self.model.velocity_limit)
        elif sub == c.S_CRASH_LIMIT:
            m.crash_limit = max(1, struct.unpack(">H", values[:2])[0])
        m.params[sub] = bytes(values)

    def _cmd_set(self, q: bytes, t: float) -> bytes:
        actual, flag = bool(q[1] & c.SID_ACTUAL), q[2]
        (pos,) = struct.unpack(">h", q[3:5])
        sids = self._sids(q[1] & 0x7F)
        if flag == c.FLAG_CALIBRATE and len(sids) > 1 and not actual:
            self._calibrate_all(t)
        else:
            for sid in sids:
                if actual:
                    self._set_actual(sid, flag, pos, t)
                else:
                    self._set_motor(sid, flag, pos, t)
        return bytes((ord("c"), 1, q[1]))

    def _calibrate_all(self, t: float) -> None:
        if any(m.crashed for m in self.motors):
            raise _Refuse(c.ERR_COLLISION, "axis collision: unblock first")
        for m in self.motors:
            m.halt(t)
            dist = max(abs(m.spec.park - m.pos), 1.0)
            m.motion = Linear(m.pos, float(m.spec.park), t, dist / self.calibration_time)
            m.kind, m.msf, m.calibrated = "calibrate", c.MSF_CALIBRATING, False

    def _set_actual(self, sid: int, flag: int, pos: int, t: float) -> None:
        m = self.motors[sid - 1]
        m.halt(t)
        stop = m.at_stop()
        if stop is not None and pos == stop:
            m.pos, m.shift, m.calibrated = float(stop), 0.0, True
        else:
            m.shift, m.calibrated = pos - m.pos, False
        m.crashed, m.on, m.msf = False, flag != c.FLAG_OFF, c.MSF_IDLE

    def _set_motor(self, sid: int, flag: int, pos: int, t: float) -> None:
        m = self.motors[sid - 1]
        if flag == c.FLAG_OFF:
            m.halt(t)
            m.on, m.msf = False, c.MSF_IDLE
            return
        if flag == c.FLAG_CLEAR_MOVEBUFFER:
            m.gbuf.clear()
            self._hbuf.clear()
            return
        if m.kind == "calibrate":
            raise _Refuse(c.ERR_BUSY, "calibrating", sid)
        if flag == c.FLAG_CALIBRATE:
            if m.crashed:
                raise _Refuse(c.ERR_COLLISION, f"axis collision on motor {sid}: unblock first", sid)
            m.halt(t)
            lo, hi = m.bounds()
            end = hi if pos - m.shift > m.pos else lo
            speed = CALIBRATE_SEARCH_SPEED / c.TICK
            m.motion, m.kind, m.msf = Linear(m.pos, end, t, speed), "search", c.MSF_CALIBRATING
            return
        if flag not in (c.FLAG_FREEZE, c.FLAG_ON):
            raise _Refuse(c.ERR_BAD_ARGUMENT, f"unknown motor flag {flag}", sid)
        if flag == c.FLAG_FREEZE and m.crashed:
            m.crashed, m.msf = False, c.MSF_IDLE  # unblock
        if flag == c.FLAG_FREEZE and abs(pos - m.reading(t)) <= FREEZE_SLACK:
            m.halt(t)
            m.on = True
            if m.msf in (c.MSF_MOVING, c.MSF_CALIBRATING, c.MSF_MECH_STOP):
                m.msf = c.MSF_IDLE
            return
        target = pos - m.shift
        self._check_motion(sid, [target], search=not m.calibrated and abs(pos) > SEARCH_BEYOND)
        m.halt(t)
        limit = m.speed_up if target >= m.pos else m.speed_down
        m.motion = Linear(m.pos, target, t, limit / c.TICK)
        m.kind, m.msf, m.on = "move", c.MSF_MOVING, True
        self._started(sid, t)

    def _check_motion(self, sid: int, targets: Sequence[float], search: bool = False) -> None:
        m = self.motors[sid - 1]
        if m.crashed:
            raise _Refuse(c.ERR_COLLISION, f"axis collision on motor {sid}: unblock first", sid)
        if m.kind == "calibrate":
            raise _Refuse(c.ERR_BUSY, "calibrating", sid)
        if search:
            return
        if not m.calibrated:
            raise _Refuse(c.ERR_NOT_CALIBRATED, f"motor {sid} not calibrated", sid)
        lo, hi = m.spec.encoder_min, m.spec.encoder_max
        if any(not lo <= v <= hi for v in targets):
            raise _Refuse(c.ERR_BAD_ARGUMENT, f"motor {sid} target out of range", sid)

    def _started(self, sid: int, t: float) -> None:
        if self._crash_armed and sid == self.faults.crash_motor:
            self._crash_armed = False
            self._crash_at = t + self.faults.crash_after_move

    def _check_segment(self, sid: int, seg: Segment) -> None:
        if seg.duration <= 0:
            raise _Refuse(c.ERR_BAD_ARGUMENT, f"motor {sid} segment without duration", sid)
        us = np.linspace(0.0, seg.duration, 17)
        self._check_motion(sid, [*np.asarray(seg.position(us)).tolist(), seg.target])
        if seg.peak_speed() > self.model.velocity_limit * 1.02:
            raise _Refuse(c.ERR_BAD_ARGUMENT, f"motor {sid} segment exceeds the speed limit", sid)

    def _cmd_poly(self, q: bytes, t: float) -> bytes:
        sid = self._sid(q[1])
        target, duration, *coeffs = struct.unpack(">6h", q[2:14])
        seg = Segment(target, duration, *coeffs)
        self._check_segment(sid, seg)
        self.motors[sid - 1].gbuf.append(seg)
        return b"g\x01"

    def _cmd_start(self, q: bytes, t: float) -> bytes:
        loaded = [sid for sid, m in enumerate(self.motors, 1) if m.gbuf]
        if not loaded:
            raise _Refuse(c.ERR_BAD_ARGUMENT, "no segments loaded")
        for sid in loaded:
            m = self.motors[sid - 1]
            m.halt(t)
            m.motion, m.kind, m.msf = Polynomial(tuple(m.gbuf), t), "poly", c.MSF_MOVING
            m.gbuf.clear()
            self._started(sid, t)
        return bytes((ord("G") + 128 | 0x20, 1))

    def _cmd_segment(self, q: bytes, t: float) -> bytes:
        more, exact = q[-2], q[-1]
        row: list[Segment | None] = []
        for i in range(c.NUM_MOTORS):
            duration, target, *coeffs = struct.unpack(">6h", q[1 + 12 * i : 13 + 12 * i])
            if i == c.NUM_MOTORS - 1 and exact & c.EXACT_NO_GRIPPER:
                row.append(None)
                continue
            seg = Segment(target, duration, *coeffs)
            self._check_segment(i + 1, seg)
            row.append(seg)
        running = max(
            (len(m.motion.segments) for m in self.motors if isinstance(m.motion, Polynomial)),
            default=0,
        )
        if len(self._hbuf) + running >= self.model.max_segments:
            raise _Refuse(c.ERR_BAD_ARGUMENT, "segment buffer full")
        self._hbuf.append(tuple(row))
        if more != c.MORE_HOLD:
            self._run_hbuf(t)
        return b"h\x01\x00"

    def _run_hbuf(self, t: float) -> None:
        for sid, m in enumerate(self.motors, 1):
            column = [row[sid - 1] for row in self._hbuf if row[sid - 1] is not None]
            if not column:
                continue
            if m.kind == "poly" and isinstance(m.motion, Polynomial):
                m.motion = m.motion.extended(column)  # type: ignore[arg-type]
            else:
                m.halt(t)
                m.motion, m.kind = Polynomial(tuple(column), t), "poly"  # type: ignore[arg-type]
                self._started(sid, t)
            m.msf = c.MSF_MOVING
        self._hbuf.clear()


def _ok0(payload: bytes) -> bytes:
    """The normal reply of a refused command with ok = 0."""
    cmd = payload[0]
    return bytes((cmd | 0x20, 0)).ljust(c.REPLY_LEN.get(cmd, 2), b"\0")


KatanaEmulator = KatanaFirmware  # the name before the package split
