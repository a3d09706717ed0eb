"""The Katana arm over its serial link: identify, calibrate, motors on/off, read encoders
and joints, move (joint targets, trajectories, gripper) and wait, crash detection and
recovery, stop.

Every target is range-checked against the arm model (joint limits in rad, encoder limits
in ticks, speed limit) before anything is sent. Joint angles are ROS-convention radians
(`model`); encoders are ticks; times are seconds.

A noisy line does not break a command: `C` targets are resent on a bad or lost reply
(they are absolute, so a repeat changes nothing) for up to `TARGET_ROUNDS` rounds of the
transport's tries; a wait tolerates up to `MAX_READ_FAILURES` failed reads in a row.
`stop()` freezes every motor whatever some replies do: it tries every motor, retries
each, reads back flags and positions until every motor is confirmed still, and names the
motors it could not confirm (`StopUnconfirmed`).

Threading: each exchange holds the transport lock; command sequences (several frames that
belong together, e.g. the five targets of a move) also hold the arm's command lock, so a
concurrent state read may fall between two commands but never inside a frame. `stop()`
may be called from any thread and does not wait for the command lock: it raises the stop
flag first (a move sends no further target and its wait ends with `MoveAborted`), then
freezes the motors.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import protocol as p
from . import trajectory
from .errors import (
    CommandRefused,
    DeviceLost,
    FirmwareError,
    KatanaError,
    LinkError,
    MotorCrashed,
    MoveAborted,
    MoveTimeout,
    NotCalibrated,
    StopUnconfirmed,
)
from .model import GRIPPER, NUM_JOINTS, NUM_MOTORS, ArmModel, default_model
from .transport import READ_TIMEOUT, Transport

log = logging.getLogger(__name__)

CALIBRATION_SEARCH = 32000  # ticks: a target beyond every mechanical stop
CALIBRATION_SPEED = 25  # ticks per 10 ms while searching a stop (KNI's type 300)
ALL_MOTORS = tuple(range(1, NUM_MOTORS + 1))
ARM_MOTORS = tuple(range(1, NUM_JOINTS + 1))
TARGET_ROUNDS = 4  # rounds of the transport's tries for a `C` target (12 attempts in all)
MAX_READ_FAILURES = 8  # failed state reads in a row that end a wait
STOP_TIMEOUT = 5.0  # s for stop() to confirm every motor still
STOP_REPLY_TIMEOUT = 0.1  # s per reply during a stop (the slowest, N, takes 40–55 ms)
STILL_TICKS = 3  # a motor moving less than this between two reads stands still
T = TypeVar("T")


@dataclass(frozen=True)
class ArmInfo:
    firmware: str
    identification: str


@dataclass(frozen=True)
class ArmState:
    """One reading: encoders (6, ticks), joints (5, ROS rad), status flags (6, or None
    when not read), gripper opening fraction (0 closed … 1 open), monotonic stamp (s)."""

    encoders: tuple[int, ...]
    joints: NDArray[np.float64]
    flags: tuple[int, ...] | None
    gripper: float
    stamp: float = field(default_factory=time.monotonic)

    @property
    def crashed(self) -> tuple[int, ...]:
        """1-based motors reporting a crash (msf 40)."""
        return tuple(i + 1 for i, f in enumerate(self.flags or ()) if f == p.MSF_CRASHED)

    @property
    def moving(self) -> bool:
        return any(f in p.MOVING_FLAGS for f in self.flags or ())


Reader = Callable[[], ArmState]


@dataclass(frozen=True)
class StopReport:
    """What `stop()` did: `latency` (s from the call until every motor was confirmed
    still), verification `rounds`, and the positions (ticks) it froze at."""

    latency: float
    rounds: int
    encoders: tuple[int, ...]


class Katana:
    """Driver of one Katana arm on a `Transport`."""

    def __init__(
        self,
        transport: Transport,
        model: ArmModel | None = None,
        poll_interval: float = 0.05,
        calibration_poll: float = 1.0,
    ) -> None:
        self.transport = transport
        self.model = model or default_model()
        self.poll_interval = poll_interval
        self.calibration_poll = calibration_poll
        self._command_lock = threading.RLock()
        self._stop = threading.Event()
        self._stop_lock = threading.Lock()  # one stop at a time; a move waits for it

    @classmethod
    def open(
        cls, url: str, model: ArmModel | None = None, timeout: float = READ_TIMEOUT, **kw: float
    ) -> Katana:
        """Open the serial URL (`serial_for_url`) and return a driver on it."""
        return cls(Transport.open(url, timeout=timeout), model, **kw)

    def close(self) -> None:
        self.transport.close()

    def reopen(self) -> None:
        """Open the serial URL again after `DeviceLost` (DeviceLost if it still fails)."""
        self.transport.reopen()

    def __enter__(self) -> Katana:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- reading ---------------------------------------------------------------------

    def info(self) -> ArmInfo:
        """Firmware version (`B`) and identification string (`Y`)."""
        fw = self.transport.exchange(p.get_firmware())
        ident = self.transport.exchange(p.identify())
        return ArmInfo(str(fw), ident.text)

    def ping(self) -> None:
        self.transport.exchange(p.ping())

    def read_encoders(self) -> tuple[int, ...]:
        """All six encoder positions (ticks)."""
        return tuple(self.transport.exchange(p.positions()))

    def read_flags(self) -> tuple[int, ...]:
        """All six motor status flags."""
        return tuple(self.transport.exchange(p.flags()))

    def read_joints(self) -> NDArray[np.float64]:
        """The five arm joints (ROS rad)."""
        return self.model.joints_from_encoders(self.read_encoders())

    def read_state(self, with_flags: bool = True) -> ArmState:
        """Encoders first, then (optionally) the flags."""
        enc = self.read_encoders()
        flags = self.read_flags() if with_flags else None
        return self.make_state(enc, flags)

    def make_state(self, enc: Sequence[int], flags: Sequence[int] | None) -> ArmState:
        """An ArmState from raw encoder values and (optionally) flags."""
        return ArmState(
            tuple(enc),
            self.model.joints_from_encoders(enc),
            None if flags is None else tuple(flags),
            self.model.gripper.open_fraction(enc[GRIPPER - 1]),
        )

    def motor_state(self, sid: int) -> p.MotorState:
        return self.transport.exchange(p.motor_state(sid))

    # ---- motors on/off, calibration --------------------------------------------------

    def motors_on(self) -> None:
        """Freeze every motor where it is (`C, SID, 8, current position`)."""
        with self._command_lock:
            enc = self._retry(self.read_encoders)
            for sid in ALL_MOTORS:
                self._set(sid, p.MOTOR_FREEZE, enc[sid - 1], what="motors on")

    def motors_off(self) -> None:
        """Switch every motor off (`C, SID, 0, position`): the arm goes limp."""
        with self._command_lock:
            enc = self._retry(self.read_encoders)
            for sid in ALL_MOTORS:
                self._set(sid, p.MOTOR_OFF, enc[sid - 1], what="motors off")

    def calibrate(self, timeout: float = 120.0) -> None:
        """Calibrate in the model's style ("400": all motors at once, `C, 0, 4, 32000`;
        "300": motor by motor in `calibration_order`, KNI's sequence: `_calibrate_motor`),
        then leave the motors holding."""
        self._begin_motion()
        deadline = time.monotonic() + timeout
        with self._command_lock:
            if self.model.calibration == "400":
                self._set(0, p.MOTOR_CALIBRATE, CALIBRATION_SEARCH, what="calibrate")
                self._wait_motor(
                    1,
                    deadline,
                    lambda s: s.msf != p.MSF_CALIBRATING,
                    self.calibration_poll,
                    "calibration",
                )
                flags = self._retry(self.read_flags)
                crashed = [i + 1 for i, f in enumerate(flags) if f == p.MSF_CRASHED]
                if crashed:
                    raise MotorCrashed(crashed)
            else:
                for sid in self.model.calibration_order:
                    self._calibrate_motor(sid, deadline)

    def _calibrate_motor(self, sid: int, deadline: float) -> None:
        """KNI's type-300 sequence for one motor (docs/katana.md, "Calibration"): set the
        actual position to 0, lower the speed limit, drive towards the stop with a target
        beyond the encoder range, detect the stop, set the actual position there to the
        encoder offset, restore the speed limit, move to the park position."""
        motor = self.model.motors[sid - 1]
        toward = CALIBRATION_SEARCH if motor.encoder_offset > 0 else -CALIBRATION_SEARCH
        self._set(sid, p.MOTOR_ON, 0, actual=True, what=f"set actual position of motor {sid}")
        self._speed_limit(sid, CALIBRATION_SPEED)
        try:
            self._set(sid, p.MOTOR_ON, toward, what=f"calibration search of motor {sid}")
            first = self._retry(lambda: self.motor_state(sid)).position
            # at the stop: the flag says so, or the motor has moved and stands still again
            self._wait_motor(
                sid,
                deadline,
                lambda s: (
                    s.msf == p.MSF_MECH_STOP
                    or (
                        s.msf not in p.MOVING_FLAGS
                        and s.velocity == 0
                        and abs(s.position - first) > self.model.move_tolerance
                    )
                ),
                self.poll_interval,
                f"calibration of motor {sid}",
            )
            self._set(
                sid,
                p.MOTOR_ON,
                motor.encoder_offset,
                actual=True,
                what=f"set actual position of motor {sid}",
            )
        finally:
            self._speed_limit(sid, self.model.velocity_limit)
        self._set(sid, p.MOTOR_ON, motor.calibration_park, what=f"park motor {sid}")
        self.wait_for({sid: motor.calibration_park}, deadline - time.monotonic())

    def _speed_limit(self, sid: int, ticks_per_10ms: int) -> None:
        """`S, SID, 3, v, v, 0`: the motor's speed limit in both directions."""
        v = max(1, min(int(ticks_per_10ms), 255))
        self._retry(lambda: self.transport.exchange(p.parameters(sid, p.PARAM_SPEED_LIMITS, v, v)))

    def _wait_motor(
        self,
        sid: int,
        deadline: float,
        done: Callable[[p.MotorState], bool],
        poll: float,
        what: str,
    ) -> None:
        while True:
            state = self._retry(lambda: self.motor_state(sid))
            if state.msf == p.MSF_CRASHED:
                raise MotorCrashed([sid])
            if done(state):
                return
            if time.monotonic() + poll > deadline:
                raise MoveTimeout(f"{what} did not finish in time (motor {sid} msf {state.msf})")
            if self._stop.wait(poll):
                raise MoveAborted(f"{what} stopped")

    # ---- motion ----------------------------------------------------------------------

    def move_joints(
        self,
        q: ArrayLike,
        wait: bool = True,
        timeout: float | None = None,
        reader: Reader | None = None,
    ) -> dict[int, int]:
        """Move the five arm joints to `q` (ROS rad); with `wait`, until every motor is
        within the model's tolerance of its target. Returns the encoder targets."""
        targets = dict(zip(ARM_MOTORS, self.model.encoders_from_joints(q), strict=True))
        return self._move(targets, wait, timeout, reader)

    def move_encoders(
        self,
        targets: dict[int, int],
        wait: bool = True,
        timeout: float | None = None,
        reader: Reader | None = None,
    ) -> dict[int, int]:
        """Move motors (1-based SID → target ticks), range-checked against the encoder
        limits before anything is sent."""
        for sid, enc in targets.items():
            if not 1 <= sid <= NUM_MOTORS:
                raise ValueError(f"motor SID {sid} outside 1…{NUM_MOTORS}")
            self.model.check_encoder(sid, int(enc))
        return self._move({s: int(e) for s, e in targets.items()}, wait, timeout, reader)

    def gripper(
        self,
        close: bool,
        wait: bool = True,
        timeout: float | None = None,
        reader: Reader | None = None,
    ) -> dict[int, int]:
        """Open or close the gripper (motor 6 to its open / closed encoder value).

        Closing ends when the gripper stands still: at its closed value (nothing between
        the fingers) or idle short of it (the fingers stopped on an object); the encoder
        then says how far it closed (docs/katana.md, "Gripper")."""
        g = self.model.gripper
        target = {GRIPPER: g.closed_encoder if close else g.open_encoder}
        self.model.check_encoder(GRIPPER, target[GRIPPER])
        return self._move(target, wait, timeout, reader, stall_ok=close)

    def _move(
        self,
        targets: dict[int, int],
        wait: bool,
        timeout: float | None,
        reader: Reader | None,
        stall_ok: bool = False,
    ) -> dict[int, int]:
        with self._command_lock:
            self._begin_motion()
            start = self._retry(self.read_encoders)
            try:
                for sid, enc in targets.items():
                    if self._stop.is_set():
                        raise MoveAborted("move stopped before all targets were sent")
                    self._set(sid, p.MOTOR_ON, enc, what="move", motion=True)
            except (KatanaError, ValueError) as e:
                if not isinstance(e, MoveAborted | DeviceLost):
                    self._abort_motion()  # motors already started must not go on alone
                raise
        if wait:
            if timeout is None:
                ticks = max(abs(e - start[s - 1]) for s, e in targets.items())
                timeout = 2.0 * ticks / (self.model.velocity_limit * 100.0) + 2.0
            self.wait_for(targets, timeout, reader, stalled_from=start if stall_ok else None)
        return targets

    def follow_trajectory(
        self,
        times: ArrayLike,
        points: ArrayLike,
        velocities: ArrayLike | None = None,
        wait: bool = True,
        timeout: float | None = None,
        reader: Reader | None = None,
    ) -> trajectory.SegmentPlan:
        """Follow waypoints `points` (K, 5, ROS rad) at `times` (K,, s from now) as cubic
        segments: `H` segments for all motors (Katana 400/450) or, with the model's
        trajectory style "G" (Katana 300), per-motor `G` segments started segment by
        segment and checked by position."""
        if self.model.trajectory == "G" and not wait:
            raise ValueError("Katana 300 (G) trajectories start segment by segment: wait=True")
        start = self._retry(self.read_encoders)
        plan = trajectory.plan(self.model, start, times, points, velocities)
        if timeout is None:
            timeout = 1.5 * plan.total_time + 2.0
        deadline = time.monotonic() + timeout
        self._begin_motion()
        if self.model.trajectory == "H":
            last = len(plan.segments) - 1
            exact = p.EXACT_HOLD | p.EXACT_NO_GRIPPER
            self._upload(
                p.trajectory_segment(
                    (*segs, trajectory.hold_segment(start[GRIPPER - 1], segs[0].duration)),
                    p.MORE_LAST if k == last else p.MORE_HOLD,
                    exact,
                )
                for k, segs in enumerate(plan.segments)
            )
            if wait:
                final = dict(zip(ARM_MOTORS, plan.final_targets(), strict=True))
                self.wait_for(final, deadline - time.monotonic(), reader)
            return plan
        for segs in plan.segments:
            self._upload(
                [
                    *(p.poly_segment(sid, seg) for sid, seg in zip(ARM_MOTORS, segs, strict=True)),
                    p.start_segments(p.MORE_LAST, p.EXACT_HOLD),
                ]
            )
            targets = dict(zip(ARM_MOTORS, (s.target for s in segs), strict=True))
            self.wait_for(targets, deadline - time.monotonic(), reader, use_flags=False)
        return plan

    def _upload(self, requests: Iterable[p.Request[p.Ack]]) -> None:
        """Send segment uploads and the start under the command lock. Nothing moves before
        the last request (the others only fill the move buffers), so a bad or lost reply
        to one of them clears the buffers and uploads everything again (`TARGET_ROUNDS`
        times at most); a lost reply to the last one is resolved by reading the flags
        (moving = started). On any other failure the buffers are cleared and the arm is
        stopped, so that no half-loaded trajectory can start later."""
        batch = list(requests)
        with self._command_lock:
            for attempt in range(TARGET_ROUNDS):
                try:
                    self._send_batch(batch)
                    return
                except LinkError as e:
                    self._clear_buffers()
                    if attempt == TARGET_ROUNDS - 1:
                        self._abort_motion()
                        raise
                    log.debug("katana: trajectory upload again after %s", e)
                except (KatanaError, ValueError):
                    self._clear_buffers()
                    self._abort_motion()
                    raise

    def _send_batch(self, batch: Sequence[p.Request[p.Ack]]) -> None:
        for k, request in enumerate(batch):
            if self._stop.is_set():
                raise MoveAborted("trajectory stopped before it started")
            try:
                self._exchange_ack(request, "trajectory segment", motion=True)
            except LinkError:
                if k == len(batch) - 1:
                    flags = self._attempt(self.read_flags)
                    if flags is not None and any(f in p.MOVING_FLAGS for f in flags):
                        return  # the start was executed; only its reply was lost
                raise

    def _clear_buffers(self) -> None:
        try:
            self._set(0, p.CLEAR_MOVEBUFFER, 0, what="clear move buffers")
        except KatanaError as e:
            log.error("could not clear the move buffers after a failed upload: %s", e)

    def _abort_motion(self) -> None:
        """Best-effort stop after a failed command sequence (the original error wins)."""
        try:
            self.stop()
        except KatanaError as e:
            log.error("could not stop the arm after a failed command: %s", e)

    def wait_for(
        self,
        targets: dict[int, int],
        timeout: float,
        reader: Reader | None = None,
        use_flags: bool = True,
        stalled_from: tuple[int, ...] | None = None,
    ) -> ArmState:
        """Wait until every motor in `targets` is within the model's tolerance (ticks)
        and (with `use_flags`) no motor is moving. `reader` supplies states (default: read
        the arm every `poll_interval`). With `stalled_from` (the encoders before the move
        was sent) a motor that has left that position by more than the tolerance and that
        two states in a row show idle within STILL_TICKS of one position counts as arrived
        short of its target (a gripper stopped by the object it holds). Raises
        MotorCrashed, MoveAborted (stop()), or MoveTimeout (after stopping the arm)."""
        deadline = time.monotonic() + max(timeout, 0.0)
        tol = self.model.move_tolerance
        failures = 0
        previous: ArmState | None = None
        while True:
            try:
                state = reader() if reader is not None else self.read_state()
                failures = 0
            except LinkError as e:  # a noisy line: try again, up to a limit
                failures += 1
                if failures >= MAX_READ_FAILURES or time.monotonic() > deadline:
                    self._abort_motion()
                    raise type(e)(
                        f"{e}; {failures} state reads in a row failed during the "
                        "move (the arm was stopped)"
                    ) from e
                if self._stop.wait(0 if reader is not None else self.poll_interval):
                    raise MoveAborted("move stopped before reaching its target") from None
                continue
            if state.crashed:
                raise MotorCrashed(state.crashed)
            near = all(abs(state.encoders[s - 1] - e) <= tol for s, e in targets.items())
            flags = state.flags or ()
            idle = not use_flags or (bool(flags) and not state.moving)
            if near and idle:
                return state
            left = stalled_from is not None and all(
                abs(state.encoders[s - 1] - stalled_from[s - 1]) > tol for s in targets
            )
            if left and bool(flags) and not state.moving:
                if previous is not None and all(
                    abs(state.encoders[s - 1] - previous.encoders[s - 1]) < STILL_TICKS
                    for s in targets
                ):
                    return state
                else:
                    previous = state
            else:
                previous = None
            if self._stop.is_set():
                raise MoveAborted("move stopped before reaching its target")
            if time.monotonic() > deadline:
                self._abort_motion()
                raise MoveTimeout(
                    f"move not finished after {timeout:.1f} s (encoders {state.encoders}, "
                    f"targets {targets}); the arm was stopped"
                )
            if reader is None and self._stop.wait(self.poll_interval):
                raise MoveAborted("move stopped before reaching its target")

    def stop(self, timeout: float = STOP_TIMEOUT) -> StopReport:
        """Stop now: abort any wait (MoveAborted) and freeze every motor where it is.

        Every motor gets `C, SID, 8, position` (retried like any target) whatever the
        others answer; then flags and positions are read back until every motor is
        confirmed still (not moving and within STILL_TICKS between two reads); a motor
        still moving is frozen again at its newest position. The stop holds the link and
        waits at most STOP_REPLY_TIMEOUT per reply. Raises StopUnconfirmed naming the
        motors not confirmed within `timeout` s, DeviceLost when the port fails."""
        t0 = time.monotonic()
        self._stop.set()
        with self._stop_lock, self.transport.urgent(STOP_REPLY_TIMEOUT):
            deadline = t0 + timeout
            enc = self._attempt(self.read_encoders, rounds=1)
            flags = self._attempt(self.read_flags, rounds=1)
            pending = set(ALL_MOTORS)
            unacked: set[int] = set()
            rounds = 0
            while pending and (rounds == 0 or time.monotonic() < deadline):
                rounds += 1
                for sid in sorted(pending):
                    if flags is not None and flags[sid - 1] == p.MSF_CRASHED:
                        continue  # a crashed motor holds still by itself
                    pos = enc[sid - 1] if enc is not None else self._motor_position(sid)
                    if pos is None:
                        unacked.add(sid)
                        continue
                    freeze = p.set_motor(sid, p.MOTOR_FREEZE, pos)
                    ok = self._attempt(lambda r=freeze: self._acked(r, "stop"), rounds=1)
                    (unacked.discard if ok is not None else unacked.add)(sid)
                still, new_enc, new_flags = self._still_motors()
                pending -= still
                # a failed read keeps the last values (never unblock a crashed motor)
                enc, flags = new_enc or enc, new_flags or flags
        if pending:
            silent = sorted(pending & unacked)
            moving = sorted(pending - unacked)
            detail = "; ".join(
                part
                for part in (
                    f"freeze not acknowledged by {', '.join(map(str, silent))}" if silent else "",
                    f"still moving or unread: {', '.join(map(str, moving))}" if moving else "",
                )
                if part
            )
            raise StopUnconfirmed(sorted(pending), f"{detail} (after {rounds} round(s))")
        return StopReport(time.monotonic() - t0, rounds, tuple(enc or ()))

    def _still_motors(
        self,
    ) -> tuple[set[int], tuple[int, ...] | None, tuple[int, ...] | None]:
        """Read encoders, flags, encoders: the motors that stand still, the newest
        encoders and the flags (None for a read that failed)."""
        e1 = self._attempt(self.read_encoders, rounds=1)
        f = self._attempt(self.read_flags, rounds=1)
        e2 = self._attempt(self.read_encoders, rounds=1)
        if e1 is None or f is None or e2 is None:
            return set(), e2 if e2 is not None else e1, f
        still = {
            sid
            for sid in ALL_MOTORS
            if f[sid - 1] not in p.MOVING_FLAGS and abs(e2[sid - 1] - e1[sid - 1]) <= STILL_TICKS
        }
        return still, e2, f

    def _motor_position(self, sid: int) -> int | None:
        state = self._attempt(lambda: self.motor_state(sid), rounds=1)
        return None if state is None else state.position

    def recover(self) -> tuple[int, ...]:
        """Unblock crashed motors (KNI: `D` then `C, SID, 8, position` per motor).
        Returns the motors that were crashed."""
        with self._command_lock:
            flags = self._retry(self.read_flags)
            crashed = tuple(i + 1 for i, f in enumerate(flags) if f == p.MSF_CRASHED)
            for sid in crashed:
                state = self._retry(lambda s=sid: self.motor_state(s))
                self._set(sid, p.MOTOR_FREEZE, state.position, what=f"unblock motor {sid}")
            return crashed

    # ---- helpers ---------------------------------------------------------------------

    def _begin_motion(self) -> None:
        """Clear the stop flag for a new motion (after any stop in progress)."""
        with self._stop_lock:
            self._stop.clear()

    def _retry(self, fn: Callable[[], T], rounds: int = TARGET_ROUNDS) -> T:
        """`fn()` again on a LinkError, up to `rounds` calls (the last error is raised)."""
        for attempt in range(rounds):
            try:
                return fn()
            except LinkError:
                if attempt == rounds - 1:
                    raise
                log.debug("katana: retrying after a link error (round %d)", attempt + 1)
        raise AssertionError("unreachable")

    def _attempt(self, fn: Callable[[], T], rounds: int = TARGET_ROUNDS) -> T | None:
        """`fn()` with `rounds` retry rounds, or None when the link or the firmware
        refuses it (logged); DeviceLost is raised."""
        try:
            return self._retry(fn, rounds)
        except (LinkError, FirmwareError, CommandRefused) as e:
            log.debug("katana: %s", e)  # the caller goes on without it (stop, diagnosis)
            return None

    def _set(
        self,
        sid: int,
        flag: int,
        position: int,
        actual: bool = False,
        what: str = "",
        motion: bool = False,
    ) -> None:
        request = p.set_motor(sid, flag, position, actual)
        self._retry(lambda: self._exchange_ack(request, what, motion))

    def _exchange_ack(self, request: p.Request[p.Ack], what: str, motion: bool = False) -> None:
        """One acknowledged command. A `motion` command is sent only if no stop has been
        requested, checked under the link's lock: a stop raises its flag before it takes
        the link, so a target cannot slip in behind the stop's freeze."""
        try:
            if motion:
                with self.transport.lock:
                    if self._stop.is_set():
                        raise MoveAborted(f"{what or 'motion'} not sent: the arm is stopping")
                    ack = self.transport.exchange(request)
            else:
                ack = self.transport.exchange(request)
        except FirmwareError as e:
            if motion:
                raise self._refusal(what, f"firmware error {e.code}: {e.text}", e.code) from e
            raise
        if not ack.ok:
            raise (
                self._refusal(what, "ok = 0")
                if motion
                else CommandRefused(f"the arm refused {what or 'the command'} (ok = 0)")
            )

    def _acked(self, request: p.Request[p.Ack], what: str) -> bool:
        """`_exchange_ack`, True once acknowledged (for `_attempt`, where None = failed)."""
        self._exchange_ack(request, what)
        return True

    def _refusal(self, what: str, detail: str, code: int | None = None) -> KatanaError:
        """Why a motion command was refused: a crash (flags, or firmware code −10), else
        (targets being range-checked before sending) the arm is not calibrated; a firmware
        error with another code is reported as it is."""
        flags = self._attempt(self.read_flags)
        crashed = [i + 1 for i, f in enumerate(flags or ()) if f == p.MSF_CRASHED]
        if crashed:
            return MotorCrashed(crashed)
        if code in (None, 0, -1) or "calibrat" in detail.lower():
            return NotCalibrated(
                f"the arm refused {what} ({detail}): not calibrated, run calibrate"
            )
        return CommandRefused(f"the arm refused {what} ({detail})")
