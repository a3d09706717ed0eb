"""The Pioneer base driver (ARCOS client, docs/base.md).

    base = PioneerBase.open("/dev/ttyUSB0")      # or a pty path, socket://host:port
    base.identity                                 # name, class, subclass from SYNC2
    base.motors(True); base.set_velocity(0.3, 0.2)   # m/s, rad/s (clamped)
    base.odometry()                               # pose in odom (m, rad), velocities
    base.stop(); base.close()                     # ENABLE 0 and CLOSE

Threads: a reader thread cuts the byte stream into packets, turns every SIP into an
`Odometry` sample (15-bit counters unwrapped, DistConvFactor of the subclass the robot
named) and sends the keep-alive (the current motion command, or PULSE) after every
`keepalive_sips` SIPs; a supervisor sends it by the wall clock if SIPs stall, and when
no SIP came for `silence_timeout` s declares the link lost and reconnects (SYNC0–2 with
the stale-session recovery, OPEN, the motors as they were, velocity zero).
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import serial

from . import codec
from .codec import Cmd, Identity, RobotConfig, Sip
from .errors import BaseError, LinkLost, NoAnswer
from .geometry import Pose, relative
from .model import BaseModel, load_model
from .transport import Link

log = logging.getLogger(__name__)

HANDSHAKE_REPLY_TIMEOUT = 0.4  # s per SYNC reply
HANDSHAKE_TRIES = 5


@dataclass(frozen=True)
class Odometry:
    """One SIP as odometry in the `odom` frame (REP-105): the robot's own encoder
    frame (where it was powered on or last SETO; the first 15-bit counters are read
    as signed, then unwrapped, so the frame survives reconnects). Pose (m, rad),
    velocities of base_link (m/s, rad/s), the increment `delta` (dx, dy, dtheta) since
    the previous sample in the previous base_link frame (what the EKF predicts from),
    `stamp` (time.monotonic s), `wall` (unix s), `seq` (SIPs counted since open)."""

    x: float
    y: float
    theta: float
    v: float
    w: float
    delta: Pose
    stamp: float
    wall: float
    seq: int

    @property
    def pose(self) -> Pose:
        return (self.x, self.y, self.theta)


@dataclass(frozen=True)
class BaseState:
    """The latest SIP's status: battery (V), stall bits per wheel, bumper bits, motors
    enabled, moving; link health."""

    odometry: Odometry | None
    battery: float | None
    left_stalled: bool
    right_stalled: bool
    bumpers: int
    motors_enabled: bool
    moving: bool
    connected: bool
    error: str | None
    reconnects: int
    bad_checksums: int

    @property
    def stalled(self) -> bool:
        return self.left_stalled or self.right_stalled


@dataclass
class _Counters:
    """15-bit XPOS/YPOS unwrapped into running counts; THPOS as rad."""

    x: int = 0
    y: int = 0
    last_x: int | None = None
    last_y: int | None = None
    theta: float = 0.0

    def update(self, sip: Sip) -> None:
        if self.last_x is None or self.last_y is None:
            self.x, self.y = _signed15(sip.xpos), _signed15(sip.ypos)
        else:
            self.x += _unwrap(sip.xpos - self.last_x)
            self.y += _unwrap(sip.ypos - self.last_y)
        self.last_x, self.last_y, self.theta = sip.xpos, sip.ypos, sip.theta


def _signed15(v: int) -> int:
    """A first 15-bit counter read as signed: the robot's own frame within ±7.9 m."""
    return v - 0x8000 if v >= 0x4000 else v


def _unwrap(q: int) -> int:
    if q > 0x1000:
        q -= 0x8000
    elif q < -0x1000:
        q += 0x8000
    return q


@dataclass
class _Motion:
    """What the driver last asked for, resent as the keep-alive."""

    v_mm: int | None = None
    w_deg: int | None = None
    motors: bool = False
    extra: list[bytes] = field(default_factory=list)


class PioneerBase:
    """One base over one `Link`. Every public method is thread-safe."""

    def __init__(
        self,
        link: Link,
        model: BaseModel | None = None,
        keepalive_period: float = 0.5,
        keepalive_sips: int = 4,
        silence_timeout: float = 1.0,
        reconnect_interval: float = 0.3,
    ) -> None:
        self.link = link
        self._model_override = model
        self.model = model or load_model()
        self.keepalive_period = keepalive_period
        self.keepalive_sips = max(1, keepalive_sips)
        self.silence_timeout = silence_timeout
        self.reconnect_interval = reconnect_interval
        self.identity: Identity | None = None
        self.config: RobotConfig | None = None
        self._reader_codec = codec.PacketReader()
        self._replies: queue.Queue[tuple[int, bytes]] = queue.Queue(maxsize=64)
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._open = False  # the ARCOS session is open (SIPs expected)
        self._ready = False  # ... and the handshake finished (what `connected` says)
        self._sessions = 0
        self._closing = False
        self._error: str | None = None
        self._reconnects = 0
        self._counters = _Counters()
        self._skip_sips = 0
        self._odom: Odometry | None = None
        self._sip: Sip | None = None
        self._seq = 0
        self._last_sip_at = 0.0
        self._sips_since_send = 0
        self._last_send = 0.0
        self._motion = _Motion()
        self._listeners: list[Callable[[Odometry, BaseState], None]] = []
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._port_ok = True

    # ---- lifecycle -------------------------------------------------------------------

    @classmethod
    def open(cls, url: str, model: BaseModel | None = None, **kw: float) -> PioneerBase:
        """Open `url` and connect (NoAnswer if the robot does not answer; the port's
        own error if it cannot be opened)."""
        base = cls(Link(url), model, **kw)  # type: ignore[arg-type]
        try:
            base.connect()
        except BaseException:
            base.close(send=False)
            raise
        return base

    def connect(self) -> None:
        """Handshake, OPEN, CONFIG; start the reader and supervisor threads."""
        if not self._threads:
            for target in (self._read_loop, self._supervise):
                th = threading.Thread(target=target, daemon=True, name=f"base-{target.__name__}")
                th.start()
                self._threads.append(th)
        self._handshake()

    def close(self, send: bool = True) -> None:
        """Stop the base, disable the motors and end the session (ENABLE 0, CLOSE)."""
        with self._lock:
            if self._closing:
                return
            self._closing = True
            was_open = self._open
        if send and was_open:
            for pkt in (
                codec.command(Cmd.VEL, 0),
                codec.command(Cmd.RVEL, 0),
                codec.command(Cmd.ENABLE, 0),
                codec.frame(Cmd.CLOSE),
            ):
                self._write(pkt, quiet=True)
        self._stop.set()
        for th in self._threads:
            if th is not threading.current_thread():
                th.join(timeout=1.0)
        with self._lock:
            self._open = False
        self.link.close()

    def __enter__(self) -> PioneerBase:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- the handshake ---------------------------------------------------------------

    def _expect(self, pid: int | None, timeout: float) -> tuple[int, bytes] | None:
        """The next packet from the robot (any, or the first with ID `pid`; SIPs always
        returned, they reveal an open session)."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                got = self._replies.get(timeout=left)
            except queue.Empty:
                return None
            if pid is None or got[0] == pid or got[0] in codec.SIP_IDS:
                return got

    def _drain_replies(self) -> None:
        while True:
            try:
                self._replies.get_nowait()
            except queue.Empty:
                return

    def _handshake(self) -> None:
        last = "no reply to SYNC0"
        for attempt in range(HANDSHAKE_TRIES):
            if self._stop.is_set():
                raise LinkLost("driver closed during the handshake")
            self._drain_replies()
            try:
                identity = self._sync()
            except _StaleSession:
                log.info("base: a session is still open; sending CLOSE and starting again")
                self._write(codec.frame(Cmd.CLOSE))
                time.sleep(0.1 if attempt == 0 else self.reconnect_interval)
                last = "session still open after CLOSE"
                continue
            except _NoReply as e:
                last = str(e)
                continue
            self._start_session(identity)
            return
        raise NoAnswer(f"base on {self.link.url} does not answer the handshake: {last}")

    def _sync(self) -> Identity:
        for pid in (Cmd.SYNC0, Cmd.SYNC1, Cmd.SYNC2):
            self._write(codec.frame(pid))
            got = self._expect(pid, HANDSHAKE_REPLY_TIMEOUT)
            if got is None:
                raise _NoReply(f"no reply to SYNC{pid}")
            if got[0] in codec.SIP_IDS:
                raise _StaleSession()
        try:
            return codec.parse_identity(got[1])
        except ValueError as e:
            raise _NoReply(f"bad SYNC2 reply: {e}") from None

    def _start_session(self, identity: Identity) -> None:
        try:
            model = self._model_override or load_model(identity.subclass)
        except ValueError as e:
            log.warning("base: %s; using the p3dx model", e)
            model = load_model()
        with self._lock:
            self.identity, self.model = identity, model
            self._sips_since_send = 0
        self._write(codec.frame(Cmd.OPEN))
        with self._lock:
            self._open = True
            self._last_sip_at = time.monotonic()
        self._wait_first_sip()
        self._request_config()
        with self._lock:
            motors = self._motion.motors
            self._motion.v_mm = self._motion.w_deg = None
        if motors:
            self._write(codec.command(Cmd.ENABLE, 1))
        with self._lock:
            self._error = None
            self._reconnects += self._sessions > 0
            self._sessions += 1
            self._ready = True
        log.info(
            "base: connected to %s (%s %s)",
            *(identity.name, identity.robot_class, identity.subclass),
        )

    def _wait_first_sip(self) -> None:
        with self._cond:
            seq = self._seq
            ok = self._cond.wait_for(lambda: self._seq > seq, timeout=2.0)
        if not ok:
            with self._lock:
                self._open = False
            raise NoAnswer(f"base on {self.link.url} sends no SIPs after OPEN")

    def _request_config(self) -> None:
        self._write(codec.frame(Cmd.CONFIG))
        got = self._expect(codec.CONFIG_ID, 1.0)
        while got is not None and got[0] != codec.CONFIG_ID:
            got = self._expect(codec.CONFIG_ID, 1.0)
        if got is None:
            log.warning("base: no CONFIG reply; using the model's limits only")
            return
        try:
            self.config = codec.parse_config(got[1])
        except ValueError as e:
            log.warning("base: unreadable CONFIG packet (%s)", e)

    # ---- the reader ------------------------------------------------------------------

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.link.read()
            except (serial.SerialException, OSError, TypeError, AttributeError) as e:
                self._port_failed(e)
                continue
            if not data:
                continue
            for pid, body in self._reader_codec.feed(data):
                if pid in codec.SIP_IDS and self._open:
                    self._on_sip(pid, body)
                else:
                    try:
                        self._replies.put_nowait((pid, body))
                    except queue.Full:
                        pass

    def _port_failed(self, e: Exception) -> None:
        with self._lock:
            if self._port_ok:
                log.warning("base: port %s failed: %s", self.link.url, e)
            self._port_ok = False
            self._open = self._ready = False
            self._error = f"port {self.link.url} failed: {e}"
        if self._stop.wait(self.reconnect_interval):
            return
        try:
            self.link.reopen()
            with self._lock:
                self._port_ok = True
        except (serial.SerialException, OSError):
            pass

    def _on_sip(self, pid: int, body: bytes) -> None:
        try:
            sip = codec.parse_sip(pid, body)
        except ValueError as e:
            log.debug("base: short SIP dropped: %s", e)
            return
        now = time.monotonic()
        with self._cond:
            if self._skip_sips > 0:  # may predate the SETO: the odom frame restarts after
                self._skip_sips -= 1
                self._sip, self._last_sip_at = sip, now
                self._counters = _Counters()
                return
            m, c = self.model, self._counters
            c.update(sip)
            pose = (c.x * m.dist_conv / 1000.0, c.y * m.dist_conv / 1000.0, c.theta)
            prev = self._odom
            delta = relative(prev.pose, pose) if prev is not None else (0.0, 0.0, 0.0)
            v = (sip.left_vel + sip.right_vel) / 2000.0
            if sip.rot_vel is not None:
                w = math.radians(sip.rot_vel / 10.0)
            else:
                w = (sip.right_vel - sip.left_vel) / 2.0 * m.diff_conv
            self._seq += 1
            odom = Odometry(*pose, v, w, delta, now, time.time(), self._seq)
            self._odom, self._sip = odom, sip
            self._last_sip_at = now
            self._sips_since_send += 1
            due = self._sips_since_send >= self.keepalive_sips
            self._cond.notify_all()
            listeners = list(self._listeners)
        if due:
            self._keepalive()
        state = self.state()
        for listener in listeners:
            try:
                listener(odom, state)
            except Exception:  # noqa: BLE001 - a listener must not stop the reader
                log.exception("base: odometry listener failed")

    # ---- keep-alive and silence ------------------------------------------------------

    def _keepalive(self) -> None:
        with self._lock:
            if not self._open:
                return
            m = self._motion
            packets = []
            if m.v_mm is not None:
                packets.append(codec.command(Cmd.VEL, m.v_mm))
            if m.w_deg is not None:
                packets.append(codec.command(Cmd.RVEL, m.w_deg))
        for pkt in packets or [codec.frame(Cmd.PULSE)]:
            self._write(pkt, quiet=True)

    def _supervise(self) -> None:
        period = min(self.keepalive_period, self.silence_timeout) / 2
        last = time.monotonic()
        while not self._stop.wait(period):
            now = time.monotonic()
            # This loop itself not running for longer than the silence timeout means the
            # process was frozen (SIGSTOP, swapped out): the robot's own watchdog may have
            # halted it meanwhile, and the SIPs buffered in the port prove nothing about
            # now. Treat it as a lost link rather than resuming motion silently.
            frozen, last = now - last, now
            with self._lock:
                is_open, closing = self._open, self._closing
                silent = now - self._last_sip_at
                stale_send = now - self._last_send >= self.keepalive_period
                port_ok = self._port_ok
            if closing:
                return
            if is_open and (silent > self.silence_timeout or frozen > self.silence_timeout):
                with self._lock:
                    self._open = self._ready = False
                    self._error = (
                        f"base silent: no SIP for {silent:.1f} s"
                        if silent > self.silence_timeout
                        else f"base link lost: the driver did not run for {frozen:.1f} s"
                    )
                log.warning("base: %s; reconnecting", self._error)
                is_open = False
            if is_open and stale_send:
                self._keepalive()
            if not is_open and port_ok and not self._stop.is_set():
                self._reconnect()

    def _reconnect(self) -> None:
        try:
            self._handshake()
        except (BaseError, serial.SerialException, OSError) as e:
            with self._lock:
                self._error = f"base lost: {e}"
            self._stop.wait(self.reconnect_interval)
            return
        log.info("base: reconnected")

    def _write(self, packet: bytes, quiet: bool = False) -> None:
        try:
            self.link.write(packet)
        except (serial.SerialException, OSError) as e:
            if not quiet:
                raise LinkLost(f"cannot write to {self.link.url}: {e}") from e
            return
        with self._lock:
            self._last_send = time.monotonic()
            self._sips_since_send = 0

    # ---- state -----------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        with self._lock:
            return self._open and self._ready

    def odometry(self) -> Odometry | None:
        with self._lock:
            return self._odom

    def wait_odometry(self, after_seq: int = 0, timeout: float = 1.0) -> Odometry:
        """The first sample with seq > `after_seq` (LinkLost after `timeout` s)."""
        with self._cond:
            ok = self._cond.wait_for(
                lambda: self._odom is not None and self._odom.seq > after_seq, timeout
            )
            if not ok or self._odom is None:
                raise LinkLost(self._error or f"no SIP from the base within {timeout} s")
            return self._odom

    def state(self) -> BaseState:
        with self._lock:
            s = self._sip
            return BaseState(
                self._odom,
                None if s is None else s.voltage,
                bool(s and s.left_stalled),
                bool(s and s.right_stalled),
                0 if s is None else s.stall_bumpers & 0xFEFE,
                bool(s and s.motors_enabled),
                bool(s and s.moving),
                self._open and self._ready,
                self._error,
                self._reconnects,
                self._reader_codec.stats.bad_checksums,
            )

    def add_listener(self, listener: Callable[[Odometry, BaseState], None]) -> None:
        """Call `listener(odometry, state)` from the reader thread on every SIP."""
        with self._lock:
            self._listeners.append(listener)

    def limits(self) -> tuple[float, float]:
        """(max m/s, max rad/s): the model's, lowered to the robot's CONFIG maxima."""
        v, w = self.model.max_speed, self.model.max_turn_rate
        if self.config is not None and self.config.trans_vel_max > 0:
            v = min(v, self.config.trans_vel_max / 1000.0)
        if self.config is not None and self.config.rot_vel_max > 0:
            w = min(w, math.radians(self.config.rot_vel_max))
        return v, w

    # ---- commands --------------------------------------------------------------------

    def _command(self, *packets: bytes) -> None:
        with self._lock:
            if not self._open:
                raise LinkLost(self._error or "base not connected")
        for pkt in packets:
            self._write(pkt)

    def set_velocity(self, v: float, w: float) -> tuple[float, float]:
        """Drive at v (m/s, forward) and w (rad/s, counter-clockwise), clamped to
        `limits()`; returns the values sent. Resent as the keep-alive until changed."""
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ValueError(f"velocities must be finite, got v={v} w={w}")
        vmax, wmax = self.limits()
        v, w = max(-vmax, min(vmax, v)), max(-wmax, min(wmax, w))
        v_mm, w_deg = int(round(v * 1000)), int(round(math.degrees(w)))
        self._command(codec.command(Cmd.VEL, v_mm), codec.command(Cmd.RVEL, w_deg))
        with self._lock:
            self._motion.v_mm, self._motion.w_deg = v_mm, w_deg
        return v_mm / 1000.0, math.radians(w_deg)

    def stop(self) -> None:
        """Decelerate to a stop (STOP)."""
        with self._lock:
            self._motion.v_mm = self._motion.w_deg = None
        self._command(codec.frame(Cmd.STOP))

    def estop(self) -> None:
        """Stop at once, overriding the deceleration (ESTOP)."""
        with self._lock:
            self._motion.v_mm = self._motion.w_deg = None
        self._command(codec.frame(Cmd.ESTOP))

    def motors(self, on: bool, confirm: float = 1.0) -> bool:
        """Enable (True) or disable the motors (ENABLE 1 / 0); waits up to `confirm` s
        for a SIP whose flags show it. Returns whether one did."""
        with self._lock:
            self._motion.motors = bool(on)
            self._motion.v_mm = self._motion.w_deg = None
        self._command(codec.command(Cmd.ENABLE, 1 if on else 0))
        with self._cond:
            seq = self._seq
            return self._cond.wait_for(
                lambda: (
                    self._seq > seq + 1
                    and self._sip is not None
                    and self._sip.motors_enabled == bool(on)
                ),
                confirm,
            )

    def reset_odometry(self) -> None:
        """SETO: the robot's counters restart at zero and so does the odom frame."""
        self._command(codec.frame(Cmd.SETO))
        with self._lock:
            self._skip_sips = 2
            self._counters = _Counters()
            if self._odom is not None:
                self._odom = replace(self._odom, x=0.0, y=0.0, theta=0.0, delta=(0.0, 0.0, 0.0))

    def move(self, distance: float) -> None:
        """Firmware distance move (MOVE, mm on the wire): `distance` m forward."""
        self._command(codec.command(Cmd.MOVE, int(round(distance * 1000))))
        with self._lock:
            self._motion.v_mm = None

    def head(self, heading: float) -> None:
        """Firmware heading move (HEAD): to `heading` rad in the robot's odometry."""
        deg = int(round(math.degrees(heading))) % 360
        self._command(codec.command(Cmd.HEAD, deg))
        with self._lock:
            self._motion.w_deg = None


class _StaleSession(Exception):
    pass


class _NoReply(Exception):
    pass
