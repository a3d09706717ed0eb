"""Katana 6M180 emulator speaking the KNI serial protocol byte for byte (KATANA.md), so
that the real driver runs against it unchanged.

    python -m sim_stubs.katana --pty            # prints the pty path on its first line
    python -m sim_stubs.katana --tcp 7001       # serves socket://127.0.0.1:7001

Six motors with the arm model's encoder limits; moves at the firmware speed limit (180
ticks per 10 ms); status flags calibrating 4 → idle 8 (88 after polynomial segments),
moving 16, crashed 40; motion refused before calibration; `C` targets, `G` / `G`+128 and
`H` segment buffers; answers to B, Z, Y, C, D, N, E, V, G, H, A, S and the error-text
request. Bad frames (wrong CRC, garbage, unknown commands) never stop it. Faults: crash a
motor during its next move, go silent, corrupt or drop replies, refuse with ok = 0 or with
the firmware error frame. The emulated clock runs `time_scale` times real time.

The error frame is ``192, command, code`` + CRC (5 bytes). Error codes used here (KNI's
run −1 … −13): −1 not calibrated, −2 bad argument or target out of range, −3 busy
(calibrating), −10 axis collision (a crashed motor), −13 unknown command.

From Python: `KatanaEmulator` (the firmware; `snapshot()` gives the joint state for a
simulated world) and `PtyServer` / `TcpServer` (serve it in a thread).
"""

from __future__ import annotations

import argparse
import os
import pty
import random
import select
import signal
import socket
import struct
import sys
import threading
import time
import tty
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from hardware.katana import protocol as p
from hardware.katana.errors import BadCrc, ShortReply
from hardware.katana.model import NUM_MOTORS, ArmModel, default_model, load_model

from .katana_motion import TICK, Linear, Motion, Polynomial

FIRMWARE = (3, 8)
IDENTIFICATION = "Katana 6M180 emulator (sim_stubs.katana)"
SEARCH_SPEED_FRACTION = 0.25  # calibration search speed / speed limit
FREEZE_SLACK = 10  # ticks: "freeze where it is" on an uncalibrated motor
PARTIAL_FRAME_TIMEOUT = 0.05  # s (real) before a half-received frame is discarded


@dataclass(frozen=True)
class Faults:
    """Injected faults. `crash_motor` (1-based) crashes `crash_after_move` emulated
    seconds after it starts its next move (once); `silence_after` answers that many
    requests, then nothing; a fraction `corrupt_rate` of replies get a wrong CRC; a
    fraction `drop_rate` are never sent; `refuse_style` "ok0" or "error"."""

    crash_motor: int | None = None
    crash_after_move: float = 0.5
    silence_after: int | None = None
    corrupt_rate: float = 0.0
    drop_rate: float = 0.0
    refuse_style: str = "ok0"
    seed: int = 0


@dataclass(frozen=True)
class EmulatorState:
    """The emulated arm now: time (emulated s), encoders (6, ticks), ROS joints (5, rad),
    flags (6), per-motor calibration."""

    time: float
    encoders: tuple[float, ...]
    joints: np.ndarray
    flags: tuple[int, ...]
    calibrated: tuple[bool, ...]


@dataclass
class _Motor:
    pos: float
    stop_lo: float  # mechanical stops, in the motor's (possibly shifted) encoder values
    stop_hi: float
    calibrated: bool
    msf: int = p.MSF_IDLE
    motion: Motion | None = None
    kind: str = ""  # "move" | "poly" | "search" | "calibrate"
    crashed: bool = False
    on: bool = True
    gbuf: list[p.Segment] = field(default_factory=list)

    def position(self, t: float) -> float:
        return self.pos if self.motion is None else self.motion.position(t)

    def velocity(self, t: float) -> float:
        return 0.0 if self.motion is None else self.motion.velocity(t)

    def halt(self, t: float) -> None:
        self.pos = self.position(t)
        self.motion = None
        self.kind = ""


class _Refuse(Exception):
    def __init__(self, code: int, text: str, axis: int = 0) -> None:
        super().__init__(text)
        self.code, self.text, self.axis = code, text, axis


class KatanaEmulator:
    """The emulated master board and motors. Thread-safe; `respond` maps one request
    payload to the reply frame to send (or None)."""

    def __init__(
        self,
        model: ArmModel | None = None,
        time_scale: float = 1.0,
        calibrated: bool = False,
        faults: Faults | None = None,
        calibration_time: float = 8.0,
        clock: Callable[[], float] = time.monotonic,
        read_latency: float = 0.0,
    ) -> None:
        if time_scale <= 0:
            raise ValueError("time_scale must be positive")
        self.model = model or default_model()
        self.time_scale = time_scale
        self.faults = faults or Faults()
        self.calibration_time = calibration_time
        self.read_latency = read_latency  # real s before an `N` reply (the arm: 0.040–0.055)
        self._clock = clock
        self._t0 = clock()
        self._lock = threading.RLock()
        self._rng = random.Random(self.faults.seed)
        self._crash_armed = self.faults.crash_motor is not None
        self._crash_at: float | None = None
        self._hbuf: list[tuple[p.Segment | None, ...]] = []
        self._last_error = (0, 0, 0, "no error")
        self.requests = 0  # complete, well-formed request frames received
        self.replies = 0  # reply frames sent
        self.bad_frames = 0  # frames with a wrong CRC, and garbage bytes skipped
        self.motors: list[_Motor] = []
        for m in self.model.motors:
            start = m.calibration_park if calibrated else 0.5 * (m.encoder_min + m.encoder_max)
            self.motors.append(
                _Motor(float(start), float(m.encoder_min), float(m.encoder_max), calibrated)
            )

    # ---- time and state --------------------------------------------------------------

    def now(self) -> float:
        """Emulated seconds since start."""
        return (self._clock() - self._t0) * self.time_scale

    def _settle(self, t: float) -> None:
        if self._crash_at is not None and t >= self._crash_at:
            self._apply_crash(self._crash_at)
        for mot in self.motors:
            if mot.motion is not None and t >= mot.motion.end_time:
                kind = mot.kind
                mot.halt(mot.motion.end_time)
                if kind == "poly":
                    mot.msf = p.MSF_POLY_DONE
                elif kind == "search":
                    at_stop = mot.pos in (mot.stop_lo, mot.stop_hi)
                    mot.msf = p.MSF_MECH_STOP if at_stop else p.MSF_IDLE
                else:
                    if kind == "calibrate":
                        mot.calibrated = True
                    mot.msf = p.MSF_IDLE

    def _apply_crash(self, t: float) -> None:
        sid = self.faults.crash_motor
        assert sid is not None
        self._crash_at = None
        crashed = self.motors[sid - 1]
        if crashed.motion is None or t >= crashed.motion.end_time:
            self._crash_armed = True  # the move ended first: wait for the next one
            return
        for mot in self.motors:
            if mot.motion is not None:
                mot.halt(t)
                mot.msf = p.MSF_IDLE
        crashed.crashed = True
        crashed.msf = p.MSF_CRASHED

    def snapshot(self) -> EmulatorState:
        """The joint state now (for a simulated world that follows the arm)."""
        with self._lock:
            t = self.now()
            self._settle(t)
            enc = tuple(m.position(t) for m in self.motors)
            return EmulatorState(
                t,
                enc,
                self.model.joints_from_encoders(enc),
                tuple(m.msf for m in self.motors),
                tuple(m.calibrated for m in self.motors),
            )

    # ---- requests --------------------------------------------------------------------

    def respond(self, payload: bytes) -> bytes | None:
        """The reply frame to one well-formed request payload, after the faults."""
        with self._lock:
            self.requests += 1
            silence = self.faults.silence_after
            if silence is not None and self.replies >= silence:
                return None
            t = self.now()
            self._settle(t)
            try:
                reply = p.reply_frame(self._handle(payload, t))
            except _Refuse as r:
                self._last_error = (payload[0], r.code, r.axis, r.text)
                if self.faults.refuse_style == "error" or r.code == -13:
                    reply = p.reply_frame(
                        bytes((p.ERROR_FLAG, payload[0])) + struct.pack(">b", r.code)
                    )
                else:
                    reply = p.reply_frame(_ok0(payload))
            if self.faults.drop_rate and self._rng.random() < self.faults.drop_rate:
                return None
            if self.faults.corrupt_rate and self._rng.random() < self.faults.corrupt_rate:
                reply = reply[:-1] + bytes((reply[-1] ^ 0x5A,))
            self.replies += 1
            return reply

    def _handle(self, q: bytes, t: float) -> bytes:
        cmd = q[0]
        if q == p.ERROR_TEXT_PAYLOAD:
            return p.encode_error_text(*self._last_error)
        handler = self._handlers().get(cmd)
        if handler is None:
            raise _Refuse(-13, f"unknown command {cmd:#04x}")
        try:
            return handler(q, t)
        except (IndexError, struct.error) as e:
            raise _Refuse(-13, f"malformed command {cmd:#04x}") from e

    def _handlers(self) -> dict[int, Callable[[bytes, float], bytes]]:
        return {
            ord("B"): lambda q, t: bytes((ord("b"), *FIRMWARE)),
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
            0xC7: self._cmd_start,
            ord("H"): self._cmd_segment,
            ord("A"): lambda q, t: bytes((ord("a"), 1)),
            ord("S"): lambda q, t: bytes((ord("s"), q[2], q[3], q[4], q[5], 0)),
        }

    @staticmethod
    def _sid(raw: int, allow_all: bool = False) -> int:
        if not (0 if allow_all else 1) <= raw <= NUM_MOTORS:
            raise _Refuse(-2, f"no motor {raw}")
        return raw

    def _cmd_all(self, q: bytes, t: float) -> bytes:
        if q[1:3] == b"\x03\x00":
            return b"n" + struct.pack(">6h", *(round(m.position(t)) for m in self.motors))
        if q[1:3] == b"\x01\x00":
            return (b"n" + bytes(m.msf for m in self.motors)).ljust(13, b"\0")
        raise _Refuse(-13, f"unknown N request {q[1:3].hex()}")

    def _cmd_motor_state(self, q: bytes, t: float) -> bytes:
        sid = self._sid(q[1])
        m = self.motors[sid - 1]
        vel = max(-32768, min(32767, round(m.velocity(t))))
        pwm = max(-128, min(127, vel // 2))
        return b"d\x01" + bytes((m.msf,)) + struct.pack(">hhb", round(m.position(t)), vel, pwm)

    def _cmd_set(self, q: bytes, t: float) -> bytes:
        sid = self._sid(q[1] & 0x7F, allow_all=True)
        actual, flag = bool(q[1] & 0x80), q[2]
        (pos,) = struct.unpack(">h", q[3:5])
        if flag == p.MOTOR_CALIBRATE and sid == 0:
            self._calibrate_all(t)
        else:
            for s in range(1, NUM_MOTORS + 1) if sid == 0 else (sid,):
                self._set_motor(s, flag, pos, actual, t)
        return bytes((ord("c"), 1, q[1]))

    def _calibrate_all(self, t: float) -> None:
        if any(mot.crashed for mot in self.motors):
            raise _Refuse(-10, "axis collision: unblock first")
        for mot, m in zip(self.motors, self.model.motors, strict=True):
            mot.halt(t)
            dist = max(abs(m.calibration_park - mot.pos), 1.0)
            mot.motion = Linear(mot.pos, float(m.calibration_park), t, dist / self.calibration_time)
            mot.kind, mot.msf = "calibrate", p.MSF_CALIBRATING
            # after calibration the encoder reads true positions again
            mot.stop_lo, mot.stop_hi = float(m.encoder_min), float(m.encoder_max)

    def _set_motor(self, sid: int, flag: int, pos: int, actual: bool, t: float) -> None:
        mot = self.motors[sid - 1]
        if actual:
            shift = pos - mot.position(t)
            mot.halt(t)
            mot.pos, mot.stop_lo, mot.stop_hi = float(pos), mot.stop_lo + shift, mot.stop_hi + shift
            mot.calibrated, mot.crashed, mot.msf = True, False, p.MSF_IDLE
            return
        if flag == p.MOTOR_OFF:
            mot.halt(t)
            mot.on, mot.msf = False, p.MSF_IDLE
            return
        if flag == p.CLEAR_MOVEBUFFER:
            mot.gbuf.clear()
            self._hbuf.clear()
            return
        if mot.kind == "calibrate":
            raise _Refuse(-3, "calibrating", sid)
        if flag == p.MOTOR_CALIBRATE:
            if mot.crashed:
                raise _Refuse(-10, "axis collision: unblock first", sid)
            mot.halt(t)
            end = min(max(float(pos), mot.stop_lo), mot.stop_hi)
            speed = self.model.velocity_limit / TICK * SEARCH_SPEED_FRACTION
            mot.motion, mot.kind, mot.msf = (
                Linear(mot.pos, end, t, speed),
                "search",
                p.MSF_CALIBRATING,
            )
            return
        if flag not in (p.MOTOR_FREEZE, p.MOTOR_ON):
            raise _Refuse(-2, f"unknown motor flag {flag}", sid)
        if flag == p.MOTOR_FREEZE and mot.crashed:
            mot.crashed, mot.msf = False, p.MSF_IDLE  # unblock
        here = mot.position(t)
        if flag == p.MOTOR_FREEZE and abs(pos - here) <= FREEZE_SLACK:
            mot.halt(t)
            mot.on = True
            if mot.msf in p.MOVING_FLAGS or mot.msf == p.MSF_CALIBRATING:
                mot.msf = p.MSF_IDLE
            return
        self._check_motion(sid, [pos])
        mot.halt(t)
        mot.motion = Linear(mot.pos, float(pos), t, self.model.velocity_limit / TICK)
        mot.kind, mot.msf, mot.on = "move", p.MSF_MOVING, True
        self._started(sid, t)

    def _check_motion(self, sid: int, positions: Sequence[float]) -> None:
        mot, spec = self.motors[sid - 1], self.model.motors[sid - 1]
        if mot.crashed:
            raise _Refuse(-10, f"axis collision on motor {sid}: unblock first", sid)
        if mot.kind == "calibrate":
            raise _Refuse(-3, "calibrating", sid)
        if not mot.calibrated:
            raise _Refuse(-1, f"motor {sid} not calibrated", sid)
        if any(not spec.encoder_min <= v <= spec.encoder_max for v in positions):
            raise _Refuse(-2, f"motor {sid} target out of range", sid)

    def _started(self, sid: int, t: float) -> None:
        if self._crash_armed and sid == self.faults.crash_motor:
            self._crash_armed = False
            self._crash_at = t + self.faults.crash_after_move

    def _check_segment(self, sid: int, seg: p.Segment) -> None:
        if seg.duration <= 0:
            raise _Refuse(-2, f"motor {sid} segment without duration", sid)
        ts = np.linspace(0.0, seg.duration, 17)
        pos = [seg.position(x) for x in ts]
        self._check_motion(sid, [*pos, seg.target])
        speed = max(
            abs(seg.p1 / 64 + 2 * seg.p2 * x / 1024 + 3 * seg.p3 * x * x / 32768) for x in ts
        )
        if speed > self.model.velocity_limit * 1.02:
            raise _Refuse(-2, f"motor {sid} segment exceeds the speed limit", sid)

    def _cmd_poly(self, q: bytes, t: float) -> bytes:
        sid = self._sid(q[1])
        target, duration, *coeffs = struct.unpack(">6h", q[2:14])
        seg = p.Segment(target, duration, *coeffs)
        self._check_segment(sid, seg)
        self.motors[sid - 1].gbuf.append(seg)
        return b"g\x01"

    def _cmd_start(self, q: bytes, t: float) -> bytes:
        loaded = [i for i, m in enumerate(self.motors) if m.gbuf]
        if not loaded:
            raise _Refuse(-2, "no segments loaded")
        for i in loaded:
            mot = self.motors[i]
            mot.halt(t)
            mot.motion, mot.kind, mot.msf = Polynomial(tuple(mot.gbuf), t), "poly", p.MSF_MOVING
            mot.gbuf.clear()
            self._started(i + 1, t)
        return bytes((0xC7 | 0x20, 1))

    def _cmd_segment(self, q: bytes, t: float) -> bytes:
        if len(q) != 1 + NUM_MOTORS * 12 + 2:
            raise _Refuse(-2, f"H segment of {len(q)} bytes")
        more, exact = q[-2], q[-1]
        segs: list[p.Segment | None] = []
        for i in range(NUM_MOTORS):
            duration, target, *coeffs = struct.unpack(">6h", q[1 + 12 * i : 13 + 12 * i])
            if i == NUM_MOTORS - 1 and exact & p.EXACT_NO_GRIPPER:
                segs.append(None)
                continue
            seg = p.Segment(target, duration, *coeffs)
            self._check_segment(i + 1, seg)
            segs.append(seg)
        running = [m for m in self.motors if m.kind == "poly"]
        queued = len(self._hbuf) + max(
            (
                len(m.motion.segments)
                for m in running  # type: ignore[union-attr]
            ),
            default=0,
        )
        if queued >= self.model.max_segments:
            raise _Refuse(-2, "segment buffer full")
        self._hbuf.append(tuple(segs))
        if more != p.MORE_HOLD:
            self._run_hbuf(t)
        return b"h\x01\x00"

    def _run_hbuf(self, t: float) -> None:
        for i, mot in enumerate(self.motors):
            column = [row[i] for row in self._hbuf if row[i] is not None]
            if not column:
                continue
            if mot.kind == "poly" and isinstance(mot.motion, Polynomial):
                mot.motion = mot.motion.extended(column)  # type: ignore[arg-type]
            else:
                mot.halt(t)
                mot.motion = Polynomial(tuple(column), t)  # type: ignore[arg-type]
                mot.kind = "poly"
                self._started(i + 1, t)
            mot.msf = p.MSF_MOVING
        self._hbuf.clear()


def _ok0(payload: bytes) -> bytes:
    """The normal reply of a refused command with ok = 0."""
    cmd = payload[0]
    sizes = {ord("C"): 3, ord("G"): 2, 0xC7: 2, ord("H"): 3, ord("D"): 8, ord("E"): 18}
    n = sizes.get(cmd, 2)
    return bytes((cmd | 0x20, 0)).ljust(n, b"\0")


class FrameParser:
    """Splits a byte stream into request payloads: skips garbage, drops frames with a
    bad CRC (resynchronising on the next start byte) and half frames left too long."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._since = 0.0
        self.bad = 0

    def feed(self, data: bytes, now: float) -> list[bytes]:
        if data:
            self._since = now
        elif self._buf and now - self._since > PARTIAL_FRAME_TIMEOUT:
            self.bad += 1
            self._buf.clear()
        self._buf += data
        out: list[bytes] = []
        while self._buf:
            try:
                payload, used = p.unframe_request(bytes(self._buf))
            except ShortReply:
                break
            except (BadCrc, ValueError):
                self.bad += 1
                nxt = self._buf.find(p.START, 1)
                del self._buf[: nxt if nxt > 0 else len(self._buf)]
                continue
            del self._buf[:used]
            out.append(payload)
        return out


class _Server:
    """Serve an emulator in a background thread."""

    def __init__(self, emulator: KatanaEmulator) -> None:
        self.emulator = emulator
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def _serve(self, read: Callable[[], bytes | None], write: Callable[[bytes], None]) -> None:
        parser = FrameParser()
        while not self._stop.is_set():
            try:
                data = read()
            except OSError:
                return
            if data is None:  # closed
                return
            for payload in parser.feed(data, time.monotonic()):
                reply = self.emulator.respond(payload)
                if reply and payload[:1] == b"N" and self.emulator.read_latency > 0:
                    time.sleep(self.emulator.read_latency)
                if reply:
                    try:
                        write(reply)
                    except OSError:
                        return
            self.emulator.bad_frames = parser.bad

    def _spawn(self, target: Callable[..., None], *args: object) -> None:
        th = threading.Thread(target=target, args=args, daemon=True, name="katana-emulator")
        th.start()
        self._threads.append(th)

    def stop(self) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)

    def __enter__(self) -> _Server:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


class PtyServer(_Server):
    """The emulator on a pseudo-terminal; `path` is the device a driver opens."""

    def __init__(self, emulator: KatanaEmulator) -> None:
        super().__init__(emulator)
        self._master, self._slave = pty.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self._spawn(self._serve, self._read, lambda b: os.write(self._master, b) and None)

    def _read(self) -> bytes:
        ready, _, _ = select.select([self._master], [], [], 0.02)
        return os.read(self._master, 4096) if ready else b""

    def stop(self) -> None:
        super().stop()
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


class TcpServer(_Server):
    """The emulator on a TCP port (`socket://host:port`); one client at a time is
    served, a new connection is served alongside."""

    def __init__(self, emulator: KatanaEmulator, port: int = 0, host: str = "127.0.0.1") -> None:
        super().__init__(emulator)
        self._sock = socket.create_server((host, port))
        self._sock.settimeout(0.1)
        self.host, self.port = self._sock.getsockname()[:2]
        self._spawn(self._accept)

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._spawn(self._client, conn)

    def _client(self, conn: socket.socket) -> None:
        def read() -> bytes | None:
            ready, _, _ = select.select([conn], [], [], 0.02)
            if not ready:
                return b""
            data = conn.recv(4096)
            return data or None

        with conn:
            self._serve(read, conn.sendall)

    def stop(self) -> None:
        super().stop()
        self._sock.close()


def _rate(text: str) -> float:
    v = float(text)
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"{text} is not a fraction in [0, 1]")
    return v


def _positive(text: str) -> float:
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{text} is not positive")
    return v


def _motor(text: str) -> int:
    v = int(text)
    if not 1 <= v <= NUM_MOTORS:
        raise argparse.ArgumentTypeError(f"motor {text} outside 1…{NUM_MOTORS}")
    return v


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m sim_stubs.katana", description=__doc__.split("\n\n")[0]
    )
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument(
        "--pty", action="store_true", help="serve on a pseudo-terminal (path on stdout)"
    )
    where.add_argument("--tcp", type=int, metavar="PORT", help="serve on 127.0.0.1:PORT")
    ap.add_argument("--host", default="127.0.0.1", help="address for --tcp")
    ap.add_argument("--time-scale", type=_positive, default=1.0, help="emulated clock speed-up")
    ap.add_argument("--calibrated", action="store_true", help="start as if calibrated")
    ap.add_argument(
        "--calibration-time",
        type=_positive,
        default=8.0,
        help="emulated seconds an all-motor calibration takes",
    )
    ap.add_argument("--crash-motor", type=_motor, help="motor (1-based) that crashes")
    ap.add_argument(
        "--crash-after-move",
        type=float,
        default=0.5,
        metavar="S",
        help="emulated seconds after the start of its next move",
    )
    ap.add_argument(
        "--silence-after", type=int, metavar="N", help="answer N requests, then nothing"
    )
    ap.add_argument(
        "--corrupt-rate", type=_rate, default=0.0, help="fraction of replies with a bad CRC"
    )
    ap.add_argument("--drop-rate", type=_rate, default=0.0, help="fraction of replies never sent")
    ap.add_argument(
        "--refuse-style",
        choices=("ok0", "error"),
        default="ok0",
        help="answer refused commands with ok = 0 or the firmware error frame",
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of the fault draws")
    ap.add_argument(
        "--read-latency",
        type=float,
        default=0.0,
        metavar="S",
        help="real seconds before each N (all encoders / flags) reply; the real arm: 0.04-0.055",
    )
    ap.add_argument("--model", help="arm model TOML (default: the packaged 6M180)")
    args = ap.parse_args(argv)
    if args.silence_after is not None and args.silence_after < 0:
        ap.error("--silence-after must be ≥ 0")
    try:
        model = load_model(args.model)
    except (OSError, KeyError, ValueError) as e:
        ap.error(f"cannot load the arm model: {e}")
    faults = Faults(
        args.crash_motor,
        args.crash_after_move,
        args.silence_after,
        args.corrupt_rate,
        args.drop_rate,
        args.refuse_style,
        args.seed,
    )
    if not 0.0 <= args.read_latency < 10.0:
        ap.error("--read-latency must be in [0, 10) s")
    emulator = KatanaEmulator(
        model,
        args.time_scale,
        args.calibrated,
        faults,
        args.calibration_time,
        read_latency=args.read_latency,
    )
    server: _Server
    if args.pty:
        server = PtyServer(emulator)
        print(server.path, flush=True)
    else:
        try:
            server = TcpServer(emulator, args.tcp, args.host)
        except OSError as e:
            print(f"katana emulator: cannot listen on {args.host}:{args.tcp}: {e}", file=sys.stderr)
            return 1
        print(f"socket://{server.host}:{server.port}", flush=True)
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    while not done.wait(0.5):
        pass
    server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
