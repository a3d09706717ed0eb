"""The emulated Pioneer: the ARCOS server's session, commands, SIP stream, watchdog and
faults over the motion model, usable in-process (thread-safe) by tests and the simulated
world, and servable on a pty or TCP port. Protocol facts: docs/base.md.

Frames: the true pose is in the world frame where the base was placed (`set_true_pose`);
the odometry pose is what the encoders integrate, from (0, 0, 0) at start or SETO, and
drifts from the true motion (`DriftModel`, drawn from `seed`)."""

from __future__ import annotations

import math
import random
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from . import constants as C
from .codec import Command, Deframer, decode_command, packet
from .models import P3DX, DriftModel, RobotModel
from .motion import Drive, wrap

MOTION = frozenset((C.VEL, C.RVEL, C.VEL2, C.MOVE, C.HEAD, C.DHEAD))
SUBSTEP = 0.01  # s of emulated time per integration step
TICK = 0.005  # s of wall time between clock advances in real-time mode


@dataclass(frozen=True)
class Faults:
    """Injected faults, times in emulated seconds after the first OPEN. `silence_for`
    None: silent for good."""

    stall_at: float | None = None
    stall_for: float = 0.0
    silence_at: float | None = None
    silence_for: float | None = None
    corrupt_rate: float = 0.0  # fraction of SIPs sent with a wrong checksum


@dataclass
class EmulatorStats:
    packets: int = 0
    bad_checksums: int = 0
    oversize: int = 0
    sips: int = 0
    watchdog_trips: int = 0
    sessions: int = 0
    closes: int = 0
    corrupted: int = 0


def _u16(v: float) -> bytes:
    return struct.pack("<H", int(v) & 0xFFFF)


def _i16(v: float) -> bytes:
    return struct.pack("<h", max(-32768, min(32767, int(round(v)))))


def _cstr(s: str) -> bytes:
    return s.encode("ascii") + b"\0"


class PioneerEmulator:
    """One emulated base. `realtime`: a thread advances the clock `time_scale` times
    faster than the wall clock; otherwise the owner calls `step(dt)`."""

    def __init__(
        self,
        model: RobotModel = P3DX,
        drift: DriftModel | None = None,
        seed: int = 0,
        time_scale: float = 1.0,
        faults: Faults | None = None,
        realtime: bool = True,
        watchdog: float = C.WATCHDOG_S,
    ) -> None:
        if not time_scale > 0:
            raise ValueError(f"time_scale must be > 0, got {time_scale}")
        self.model = model
        self.drift = drift or DriftModel()
        self.faults = faults or Faults()
        self.time_scale = float(time_scale)
        self.watchdog = watchdog
        self.stats = EmulatorStats()
        self._lock = threading.RLock()
        self._rng = random.Random(seed)
        self._fault_rng = random.Random(seed + 1)
        d = self.drift
        self._scale = self._rng.gauss(0.0, d.scale_sigma)
        self._turn_scale = self._rng.gauss(0.0, d.turn_scale_sigma)
        self._bias = self._rng.gauss(0.0, d.heading_bias_sigma)
        self._t = 0.0
        self._true = [0.0, 0.0, 0.0]
        self._odom = [0.0, 0.0, 0.0]
        self._drive = Drive(model)
        self._deframer = Deframer()
        self._sinks: list[Callable[[bytes], None]] = []
        self._sync = 0  # handshake stage: 0, 1, 2; 3 = synced
        self._open = False
        self._first_open: float | None = None
        self._next_sip = 0.0
        self._last_rx = 0.0
        self._halted = False
        self._motors = False
        self._manual_stall = False
        self._battery = float(model.battery_decivolts)
        self._servers: list[object] = []
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None
        if realtime:
            self._ticker = threading.Thread(target=self._tick, daemon=True, name="base-emu")
            self._ticker.start()

    # ---- the API for tests and the simulated world -----------------------------------

    def now(self) -> float:
        """Emulated seconds since creation."""
        with self._lock:
            return self._t

    def true_pose(self) -> tuple[float, float, float]:
        """(x, y, theta) m, rad in the world frame."""
        with self._lock:
            return (self._true[0], self._true[1], self._true[2])

    def set_true_pose(self, x: float, y: float, theta: float) -> None:
        """Teleport (initial placement); odometry is not touched."""
        with self._lock:
            self._true = [float(x), float(y), wrap(float(theta))]

    def odometry_pose(self) -> tuple[float, float, float]:
        """(x, y, theta) m, rad: what the encoders integrate (exact, before the SIP's
        quantisation)."""
        with self._lock:
            return (self._odom[0], self._odom[1], self._odom[2])

    def set_odometry_pose(self, x: float, y: float, theta: float) -> None:
        """Preset what the encoders have integrated (as if the base had driven there)."""
        with self._lock:
            self._odom = [float(x), float(y), wrap(float(theta))]

    def velocity(self) -> tuple[float, float]:
        """True (v m/s, w rad/s)."""
        with self._lock:
            return (self._drive.v, self._drive.w)

    def stall(self, on: bool) -> None:
        """Stall the wheels (stall bits set, no motion) or free them."""
        with self._lock:
            self._manual_stall = bool(on)

    def set_velocity(self, v: float, w: float) -> None:
        """Command (v m/s, w rad/s) in-process, as VEL/RVEL would (motors enabled)."""
        with self._lock:
            self._motors = True
            self._drive.vel(v)
            self._drive.rvel(w)

    @property
    def session_open(self) -> bool:
        with self._lock:
            return self._open

    @property
    def motors_enabled(self) -> bool:
        with self._lock:
            return self._motors

    @property
    def halted(self) -> bool:
        """Whether the watchdog holds the base now."""
        with self._lock:
            return self._halted

    def stalled(self) -> bool:
        with self._lock:
            return self._stalled_at(self._t)

    def serve_pty(self) -> str:
        """Serve on a new pseudo-terminal from a thread; returns the device path."""
        from .server import PtyServer

        server = PtyServer(self)
        self._servers.append(server)
        return server.path

    def serve_tcp(self, port: int = 0, host: str = "127.0.0.1") -> int:
        """Serve on TCP `host:port` (0: a free port) from a thread; returns the port."""
        from .server import TcpServer

        server = TcpServer(self, port, host)
        self._servers.append(server)
        return server.port

    def close(self) -> None:
        self._stop.set()
        for server in self._servers:
            server.stop()  # type: ignore[attr-defined]
        if self._ticker is not None and self._ticker is not threading.current_thread():
            self._ticker.join(timeout=1.0)

    # ---- wire side -------------------------------------------------------------------

    def attach(self, sink: Callable[[bytes], None]) -> Callable[[], None]:
        """Send the robot's packets to `sink` (must not block); returns the detacher."""
        with self._lock:
            self._sinks.append(sink)

        def detach() -> None:
            with self._lock:
                if sink in self._sinks:
                    self._sinks.remove(sink)

        return detach

    def feed(self, data: bytes) -> None:
        """Bytes from the client."""
        with self._lock:
            if self._silent_at(self._t):
                return
            packets = self._deframer.feed(data)
            self.stats.bad_checksums = self._deframer.bad_checksums
            self.stats.oversize = self._deframer.oversize
            for pid, body in packets:
                self.stats.packets += 1
                self._last_rx = self._t
                self._halted = False
                self._handle(decode_command(pid, body))

    def _send(self, data: bytes) -> None:
        for sink in list(self._sinks):
            try:
                sink(data)
            except OSError:
                pass

    def _handle(self, c: Command) -> None:
        cmd, arg = c.cmd, c.arg
        if not self._open:
            if cmd == C.SYNC0:
                self._sync = 1
                self._send(packet(C.SYNC0))
            elif cmd == C.SYNC1 and self._sync == 1:
                self._sync = 2
                self._send(packet(C.SYNC1))
            elif cmd == C.SYNC2 and self._sync == 2:
                self._sync = 3
                m = self.model
                names = _cstr(m.name) + _cstr(m.robot_class) + _cstr(m.subclass)
                self._send(packet(C.SYNC2, names))
            elif cmd == C.OPEN and self._sync == 3:  # OPEN shares ID 1 with SYNC1
                self._open = True
                self.stats.sessions += 1
                if self._first_open is None:
                    self._first_open = self._t
                self._next_sip = self._t
                self._motors = False
                self._drive.estop()
            elif cmd == C.CLOSE:  # SYNC2 and CLOSE share ID 2
                self._sync = 0
            return
        d, rad = self._drive, math.radians
        if cmd == C.CLOSE:
            self._open, self._sync, self._motors = False, 0, False
            self.stats.closes += 1
            d.estop()
        elif cmd == C.ENABLE:
            self._motors = arg == 1
            d.stop() if self._motors else d.estop()
        elif cmd == C.ESTOP:
            d.estop()
        elif cmd == C.STOP:
            d.stop()
        elif cmd == C.SETO:
            self._odom = [0.0, 0.0, 0.0]
        elif cmd == C.CONFIG:
            self._send(self._config_packet())
        elif arg is None or not self._motors and cmd in MOTION:
            return  # PULSE, HOSTBAUD, an argument missing, or motion with the motors off
        elif cmd == C.VEL:
            d.vel(arg / 1000)
        elif cmd == C.RVEL:
            d.rvel(rad(arg))
        elif cmd == C.VEL2:
            raw = arg & 0xFFFF
            left = ((raw >> 8) ^ 0x80) - 0x80
            right = ((raw & 0xFF) ^ 0x80) - 0x80
            vl, vr = left * 0.02, right * 0.02
            d.vel((vl + vr) / 2)
            d.rvel((vr - vl) / (self.model.axle_mm / 1000))
        elif cmd == C.MOVE:
            d.move(arg / 1000)
        elif cmd == C.HEAD:
            d.head(rad(arg))
        elif cmd == C.DHEAD:
            d.head(self._odom[2] + rad(arg))
        else:
            self._set_limit(cmd, arg)

    def _set_limit(self, cmd: int, arg: int) -> None:
        m, lim, rad = self.model, self._drive.limits, math.radians
        if cmd == C.SETV:
            lim.v_max = min(abs(arg), m.trans_vel_top) / 1000
        elif cmd == C.SETRV:
            lim.w_max = rad(min(abs(arg), m.rot_vel_top))
        elif cmd == C.SETA and arg:
            value = min(abs(arg), m.trans_accel_top) / 1000
            if arg > 0:
                lim.accel = value
            else:
                lim.decel = value
        elif cmd == C.SETRA and arg:
            value = rad(min(abs(arg), m.rot_accel_top))
            if arg > 0:
                lim.rot_accel = value
            else:
                lim.rot_decel = value

    # ---- packets the robot sends -----------------------------------------------------

    def _sip(self) -> bytes:
        m, d = self.model, self._drive
        x, y, th = self._odom
        units = C.THETA_UNITS / (2 * math.pi)
        thpos = int(round(th * units))
        thpos = (thpos + 2048) % 4096 - 2048
        half = d.w * m.axle_mm / 2000
        lvel, rvel = (d.v - half) * 1000, (d.v + half) * 1000
        stalled = self._stalled_at(self._t)
        control = d.head_target if d.head_target is not None else th
        data = b"".join(
            (
                _u16(int(round(x * 1000 / m.dist_conv)) & 0x7FFF),
                _u16(int(round(y * 1000 / m.dist_conv)) & 0x7FFF),
                _i16(thpos),
                _i16(lvel),
                _i16(rvel),
                bytes([max(0, min(255, int(self._battery)))]),
                _u16(0x0101 if stalled else 0),
                _i16(int(round(control * units)) % 4096),
                _u16(1 if self._motors else 0),
                bytes([0]),  # compass
                bytes([0]),  # no sonar readings
                bytes([0, 0, 0, 0, 0]),  # grip state, anport, analog, digin, digout
                _u16(int(self._battery)),  # battery × 10 (0.1 V units)
                bytes([0]),  # charge state
                _i16(math.degrees(d.w) * 10),
                _u16(0),  # fault flags
            )
        )
        return packet(C.SIP_MOVING if d.moving else C.SIP_STOPPED, data)

    def _config_packet(self) -> bytes:
        m, lim, deg = self.model, self._drive.limits, math.degrees
        b, u16 = bytes, _u16
        data = b"".join(
            (
                _cstr(m.robot_class),
                _cstr(m.subclass),
                _cstr(m.serial),
                b([0]),  # 4-motor flag
                u16(m.rot_vel_top),
                u16(m.trans_vel_top),
                u16(m.rot_accel_top),
                u16(m.trans_accel_top),
                u16(1000),  # PWM max
                _cstr(m.name),
                b([int(C.SIP_PERIOD_S * 1000)]),
                b([0, 0]),  # host baud, aux baud
                u16(0),  # gripper
                u16(0),  # front sonar
                b([0]),  # rear sonar
                u16(110),  # low battery, 0.1 V
                u16(16570),  # rev count
                u16(int(self.watchdog * 1000)),
                b([0]),  # normal motor packets
                u16(0),
                u16(0),  # stall value, count
                u16(0),
                u16(0),  # joystick velocities
                u16(round(deg(lim.w_max))),
                u16(round(lim.v_max * 1000)),
                u16(round(deg(lim.rot_accel))),
                u16(round(deg(lim.rot_decel))),
                u16(40),
                u16(20),
                u16(0),  # rot KP KV KI
                u16(round(lim.accel * 1000)),
                u16(round(lim.decel * 1000)),
                u16(40),
                u16(30),
                u16(0),  # trans KP KV KI
                b([0, 0, 0, 40, 0, 0]),  # front/rear bumps, charger, sonar cycle, reset baud, gyro
                _i16(0),  # drift factor
                b([0, 0]),  # aux2/aux3 baud
                u16(int(round(1 / m.dist_conv))),  # ticks per mm
                u16(100),  # shutdown voltage
                _cstr(m.firmware),
                u16(0),
                u16(0),  # gyro cw / ccw
                b([0]),  # kinematics delay
                u16(0) * 5,  # lateral velocity/acceleration fields
                u16(0),  # charge threshold
                b([0]),  # PDB port
                u16(0),  # gyro rate limit
                b([0]),  # high temperature shutdown
                u16(0),  # power bits
                b([0]),  # battery type
                u16(0),
                u16(0),  # state of charge low / shutdown
                _cstr(""),  # bootloader version
                struct.pack("<I", 0),  # config flags
                _i16(0),  # gyro firmware version
            )
        )
        return packet(C.CONFIG_REPLY, data)

    # ---- time ------------------------------------------------------------------------

    def _fault_time(self, t: float) -> float | None:
        return None if self._first_open is None else t - self._first_open

    def _stalled_at(self, t: float) -> bool:
        if self._manual_stall:
            return True
        f, rel = self.faults, self._fault_time(t)
        if f.stall_at is None or rel is None:
            return False
        return f.stall_at <= rel < f.stall_at + f.stall_for

    def _silent_at(self, t: float) -> bool:
        f, rel = self.faults, self._fault_time(t)
        if f.silence_at is None or rel is None or rel < f.silence_at:
            return False
        return f.silence_for is None or rel < f.silence_at + f.silence_for

    def step(self, dt: float) -> None:
        """Advance the emulated clock by `dt` s (motion, drift, SIPs, watchdog)."""
        with self._lock:
            while dt > 1e-12:
                h = min(SUBSTEP, dt)
                dt -= h
                self._substep(h)

    def _substep(self, h: float) -> None:
        self._t += h
        t = self._t
        if self._open and not self._halted and t - self._last_rx > self.watchdog:
            self._halted = True
            self.stats.watchdog_trips += 1
        blocked = self._stalled_at(t) or not self._motors
        v, w = self._drive.step(h, self._odom[2], self._halted, blocked)
        dist, turn = v * h, w * h
        tx, ty, tth = self._true
        mid = tth + turn / 2
        self._true = [tx + dist * math.cos(mid), ty + dist * math.sin(mid), wrap(tth + turn)]
        if dist or turn:
            self._integrate_odometry(dist, turn)
            self._battery = max(0.0, self._battery - self.model.battery_drain_per_s * h)
        if self._open and t >= self._next_sip:
            self._next_sip = max(self._next_sip + C.SIP_PERIOD_S, t - C.SIP_PERIOD_S)
            if not self._silent_at(t):
                self.stats.sips += 1
                sip = self._sip()
                if self.faults.corrupt_rate and self._fault_rng.random() < self.faults.corrupt_rate:
                    sip = sip[:-1] + bytes([sip[-1] ^ 0x5A])
                    self.stats.corrupted += 1
                self._send(sip)

    def _integrate_odometry(self, dist: float, turn: float) -> None:
        d, g = self.drift, self._rng.gauss
        ad, at = abs(dist), abs(turn)
        d_o = dist * (1 + self._scale)
        if d.dist_var:
            d_o += g(0.0, math.sqrt(d.dist_var * ad))
        a_o = turn * (1 + self._turn_scale) + self._bias * ad
        var = d.heading_var_per_m * ad + d.heading_var_per_rad * at
        if var:
            a_o += g(0.0, math.sqrt(var))
        x, y, th = self._odom
        mid = th + a_o / 2
        self._odom = [x + d_o * math.cos(mid), y + d_o * math.sin(mid), wrap(th + a_o)]
        self._drive.travelled(d_o)

    def _tick(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(TICK):
            now = time.monotonic()
            self.step((now - last) * self.time_scale)
            last = now
