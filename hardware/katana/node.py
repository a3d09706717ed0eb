"""The arm on Zenoh: a driver process that publishes the arm's state, serves commands as
queryables, declares a liveliness token and stops the arm when its command link falls
silent.

    python -m hardware.katana.node --port URL --robot NAME [--connect EP] [--listen EP]
        [--no-multicast] [--rate HZ] [--heartbeat-timeout S]

Key expressions and payloads: docs/API.md (`keys.ArmKeys`). Threads: the state loop owns
the periodic reads (positions every cycle, flags when the bus has time left in the cycle);
each command runs in its own worker thread and waits on the state loop's samples instead
of polling the bus itself, so a long move never blocks the state stream; serial access is
serialised by the transport lock. One motion command at a time; `stop` is always served.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from .arm import ArmState, Katana, Reader
from .errors import DeviceTimeout, KatanaError, MoveAborted, TargetOutOfRange
from .keys import ArmKeys, session_config
from .model import GRIPPER, NUM_JOINTS, load_model

log = logging.getLogger("hardware.katana.node")
JSON = zenoh.Encoding.APPLICATION_JSON
MOTION = frozenset({"move", "trajectory", "gripper", "calibrate"})
MAX_FLAG_SKIP = 5  # read the flags at least every this many cycles


class BadRequest(ValueError):
    """A command payload that cannot be served (named problem)."""


@dataclass(frozen=True)
class NodeConfig:
    """rate: state samples per second; heartbeat_timeout: s of command-link silence
    after which the arm is stopped (0 disables the watchdog and the heartbeat
    requirement); stall_timeout: s without a fresh state sample before a waiting command
    fails."""

    robot: str
    rate: float = 20.0
    heartbeat_timeout: float = 1.0
    stall_timeout: float = 2.0


@dataclass(frozen=True)
class Sample:
    """One state sample: monotonic stamps (s) of the encoder and the flags reads."""

    seq: int
    stamp: float
    wall: float
    state: ArmState | None
    flags_stamp: float
    error: str | None


class _StateCache:
    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.latest: Sample | None = None

    def put(self, sample: Sample) -> None:
        with self._cond:
            self.latest = sample
            self._cond.notify_all()

    def wait_next(self, after_seq: int, timeout: float) -> Sample:
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.latest is None or self.latest.seq <= after_seq:
                left = deadline - time.monotonic()
                if left <= 0 or not self._cond.wait(left):
                    raise DeviceTimeout(f"no fresh arm state for {timeout:.1f} s")
            return self.latest


def _obj(payload: bytes) -> dict[str, Any]:
    try:
        req = json.loads(payload.decode("utf-8")) if payload else {}
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise BadRequest(f"payload is not JSON: {e}") from e
    if not isinstance(req, dict):
        raise BadRequest("payload must be a JSON object")
    return req


def _numbers(
    req: dict[str, Any], key: str, shape: tuple[int, ...] | None = None, required: bool = True
) -> np.ndarray | None:
    if key not in req:
        if required:
            raise BadRequest(f"missing field {key!r}")
        return None
    try:
        a = np.asarray(req[key], dtype=float)
    except (TypeError, ValueError) as e:
        raise BadRequest(f"field {key!r} must hold numbers") from e
    if shape is not None and a.shape != shape:
        raise BadRequest(f"field {key!r} must have shape {list(shape)}, got {list(a.shape)}")
    if not np.all(np.isfinite(a)):
        raise BadRequest(f"field {key!r} must be finite")
    return a


def _timeout(req: dict[str, Any]) -> float | None:
    t = req.get("timeout")
    if t is None:
        return None
    if isinstance(t, bool) or not isinstance(t, int | float) or not 0 < t < 3600:
        raise BadRequest("field 'timeout' must be a number of seconds in (0, 3600)")
    return float(t)


class ArmNode:
    """Serves one `Katana` on a Zenoh session."""

    def __init__(self, arm: Katana, session: zenoh.Session, config: NodeConfig) -> None:
        self.arm, self.session, self.config = arm, session, config
        self.keys = ArmKeys(config.robot)
        self._cache = _StateCache()
        self._running = threading.Event()
        self._commands: list[threading.Thread] = []
        self._active_lock = threading.Lock()
        self._active: tuple[str, str] | None = None  # (id, command)
        self._abort_reason: str | None = None
        self._hb_lock = threading.Lock()
        self._hb_last = 0.0
        self._hb_armed = False
        self._hb_seq: dict[str, int] = {}
        self._threads: list[threading.Thread] = []
        self._entities: list[Any] = []
        self._info: dict[str, Any] = {}

    # ---- lifecycle -------------------------------------------------------------------

    def start(self) -> None:
        info = self.arm.info()
        m = self.arm.model
        self._info = {
            "firmware": info.firmware,
            "identification": info.identification,
            "model": m.name,
            "joint_lower": list(m.joint_lower),
            "joint_upper": list(m.joint_upper),
            "tool_length": m.tool_length,
            "base_height": m.base_height,
        }
        self._running.set()
        s, k = self.session, self.keys
        self._publisher = s.declare_publisher(k.state, encoding=JSON)
        self._events = s.declare_publisher(k.event, encoding=JSON)
        self._entities += [self._publisher, self._events]
        for name in ("move", "trajectory", "gripper", "calibrate", "stop", "recover", "motors"):
            self._entities.append(s.declare_queryable(k.cmd(name), self._query_handler(name)))
        self._entities.append(s.declare_queryable(k.info, self._on_info))
        self._entities.append(s.declare_subscriber(k.heartbeat, self._on_heartbeat))
        for target in (self._state_loop, self._watchdog_loop):
            th = threading.Thread(target=target, daemon=True, name=f"katana-{target.__name__}")
            th.start()
            self._threads.append(th)
        self._token = s.liveliness().declare_token(k.alive)
        log.info("katana node %s serving %s", k.prefix, info)

    def close(self) -> None:
        """Stop serving; stops the arm if a motion command is active."""
        if not self._running.is_set():
            return
        with self._active_lock:
            active = self._active
        if active is not None:
            self._stop_arm(f"node shutting down during {active[1]} {active[0]}")
        self._running.clear()
        # Commands still running (the one just stopped among them) reply and publish their
        # event before the publishers go: a caller is never left without an answer.
        for th in self._threads + self._commands:
            th.join(timeout=2.0)
        self._token.undeclare()
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception:  # noqa: BLE001 - already closed with the session
                pass

    # ---- state stream ----------------------------------------------------------------

    def _state_loop(self) -> None:
        period = 1.0 / self.config.rate
        seq, flags, flags_stamp, flag_cost, skipped = 0, None, 0.0, 0.0, MAX_FLAG_SKIP
        next_t = time.monotonic()
        while self._running.is_set():
            start = time.monotonic()
            error = None
            state = None
            try:
                enc = self.arm.read_encoders()
                stamp = time.monotonic()
                left = next_t + period - stamp
                if flags is None or skipped >= MAX_FLAG_SKIP or left > 1.5 * flag_cost:
                    flags = self.arm.read_flags()
                    flags_stamp = time.monotonic()
                    flag_cost, skipped = flags_stamp - stamp, 0
                else:
                    skipped += 1
                state = self.arm.make_state(enc, flags)
            except KatanaError as e:
                error = f"{type(e).__name__}: {e}"
                stamp = time.monotonic()
            seq += 1
            sample = Sample(seq, stamp if state else start, time.time(), state, flags_stamp, error)
            self._cache.put(sample)
            self._publish_state(sample)
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:  # fell behind: do not try to catch up
                next_t = time.monotonic()
            else:
                time.sleep(max(delay, 0.0))

    def _publish_state(self, s: Sample) -> None:
        with self._active_lock:
            active = self._active
        msg: dict[str, Any] = {
            "seq": s.seq,
            "stamp": s.wall,
            "error": s.error,
            "active": None if active is None else {"id": active[0], "command": active[1]},
        }
        if s.state is not None:
            st = s.state
            msg.update(
                joints=[float(v) for v in st.joints],
                encoders=list(st.encoders),
                flags=list(st.flags or ()),
                flags_age=max(s.stamp - s.flags_stamp, 0.0),
                gripper={"encoder": st.encoders[GRIPPER - 1], "open_fraction": st.gripper},
                moving=st.moving,
                crashed=list(st.crashed),
            )
        try:
            self._publisher.put(json.dumps(msg))
        except zenoh.ZError as e:
            log.warning("state publish failed: %s", e)

    def _reader(self, since: float) -> Reader:
        """States from the state loop for `Katana.wait_for`: each call waits for the next
        sample; flags read before `since` (the command) do not count."""
        last = [-1]

        def read() -> ArmState:
            s = self._cache.wait_next(last[0], self.config.stall_timeout)
            last[0] = s.seq
            if s.state is None:
                raise DeviceTimeout(f"arm state unavailable: {s.error}")
            flags = s.state.flags if s.flags_stamp > since else None
            return self.arm.make_state(s.state.encoders, flags)

        return read

    # ---- commands --------------------------------------------------------------------

    def _query_handler(self, name: str) -> Callable[[zenoh.Query], None]:
        return lambda query: self._on_query(name, query)

    def _on_query(self, name: str, query: zenoh.Query) -> None:
        rid = ""
        try:
            req = _obj(query.payload.to_bytes() if query.payload is not None else b"")
            rid = str(req.get("id") or uuid.uuid4().hex)
            action = self._action(name, req)
        except (BadRequest, TargetOutOfRange) as e:
            self._reply(query, rid, name, "rejected", str(e), ok=False)
            return
        if name == "stop":
            self._spawn(self._execute, query, rid, name, action)
            return
        with self._active_lock:
            busy = self._active
            if busy is None:
                self._active = (rid, name)
                self._abort_reason = None
        if busy is not None:
            self._reply(query, rid, name, "rejected", f"busy with {busy[1]} {busy[0]}", ok=False)
            return
        self._spawn(self._execute, query, rid, name, action, True)

    def _action(self, name: str, req: dict[str, Any]) -> Callable[[], Any]:
        """Validate a request and return the call that serves it (BadRequest names the
        problem)."""
        arm, timeout = self.arm, _timeout(req)
        since = time.monotonic()
        if name == "move":
            q = _numbers(req, "joints", (NUM_JOINTS,))
            arm.model.encoders_from_joints(q)
            return lambda: arm.move_joints(q, timeout=timeout, reader=self._reader(since))
        if name == "trajectory":
            times = _numbers(req, "times")
            points = _numbers(req, "points")
            assert times is not None and points is not None
            if times.ndim != 1 or points.shape != (len(times), NUM_JOINTS):
                raise BadRequest(f"'times' must be K numbers and 'points' K × {NUM_JOINTS}")
            vel = _numbers(req, "velocities", points.shape, required=False)
            arm.model.check_joints(points)
            return lambda: arm.follow_trajectory(
                times, points, vel, timeout=timeout, reader=self._reader(since)
            )
        if name == "gripper":
            action = req.get("action")
            if action not in ("open", "close"):
                raise BadRequest("field 'action' must be 'open' or 'close'")
            return lambda: arm.gripper(
                action == "close", timeout=timeout, reader=self._reader(since)
            )
        if name == "calibrate":
            return lambda: arm.calibrate(**({"timeout": timeout} if timeout else {}))
        if name == "motors":
            on = req.get("on")
            if not isinstance(on, bool):
                raise BadRequest("field 'on' must be true or false")
            return arm.motors_on if on else arm.motors_off
        if name == "recover":
            return arm.recover
        return lambda: self._stop_arm("stop requested")

    def _execute(
        self,
        query: zenoh.Query,
        rid: str,
        name: str,
        action: Callable[[], Any],
        exclusive: bool = False,
    ) -> None:
        t0 = time.monotonic()
        status, error, ok = "succeeded", None, True
        try:
            if name in MOTION and not self._await_heartbeat():
                raise BadRequest(
                    f"command link silent: no heartbeat on {self.keys.heartbeat} within "
                    f"{self.config.heartbeat_timeout} s"
                )
            action()
        except BadRequest as e:
            status, error, ok = "rejected", str(e), False
        except MoveAborted as e:
            status, error = "stopped", self._abort_reason or str(e)
        except TargetOutOfRange as e:
            status, error, ok = "rejected", str(e), False
        except KatanaError as e:
            status, error = "failed", f"{type(e).__name__}: {e}"
        except Exception as e:  # noqa: BLE001 - a command must never kill the node
            log.exception("command %s %s failed", name, rid)
            status, error = "failed", f"internal error: {type(e).__name__}: {e}"
        finally:
            if exclusive:
                with self._active_lock:
                    self._active = None
        self._reply(query, rid, name, status, error, ok, time.monotonic() - t0)

    def _reply(
        self,
        query: zenoh.Query,
        rid: str,
        name: str,
        status: str,
        error: str | None,
        ok: bool = True,
        duration: float = 0.0,
    ) -> None:
        result: dict[str, Any] = {
            "id": rid,
            "command": name,
            "status": status,
            "error": error,
            "duration": duration,
        }
        latest = self._cache.latest
        if latest is not None and latest.state is not None:
            result["joints"] = [float(v) for v in latest.state.joints]
        body = json.dumps(result)
        try:
            if ok:
                query.reply(query.key_expr, body, encoding=JSON)
            else:
                query.reply_err(body, encoding=JSON)
            query.drop()
        except zenoh.ZError as e:
            log.warning("reply to %s %s failed: %s", name, rid, e)
        self._event(result)

    def _event(self, result: dict[str, Any]) -> None:
        try:
            self._events.put(json.dumps(result))
        except zenoh.ZError as e:
            log.warning("event publish failed: %s", e)

    def _on_info(self, query: zenoh.Query) -> None:
        query.reply(query.key_expr, json.dumps(self._info), encoding=JSON)

    def _stop_arm(self, reason: str) -> None:
        self._abort_reason = reason
        self.arm.stop()

    def _spawn(self, target: Callable[..., None], *args: object) -> None:
        th = threading.Thread(target=target, args=args, daemon=True, name="katana-command")
        self._commands = [c for c in self._commands if c.is_alive()] + [th]
        th.start()

    # ---- heartbeat watchdog ----------------------------------------------------------

    def _on_heartbeat(self, sample: zenoh.Sample) -> None:
        try:
            msg = json.loads(sample.payload.to_bytes())
            seq, client = int(msg["seq"]), str(msg.get("client", ""))
        except (ValueError, KeyError, TypeError) as e:
            log.warning("bad heartbeat ignored: %s", e)
            return
        with self._hb_lock:
            if seq > self._hb_seq.get(client, -1):  # a replayed or stuck sequence is no beat
                self._hb_seq[client] = seq
                self._hb_last = time.monotonic()
                self._hb_armed = True

    def _await_heartbeat(self) -> bool:
        """Whether the command link is alive: a fresh heartbeat now or within one
        timeout (a command may overtake its client's first heartbeat)."""
        deadline = time.monotonic() + self.config.heartbeat_timeout
        while not self._heartbeat_fresh():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    def _heartbeat_fresh(self) -> bool:
        if self.config.heartbeat_timeout <= 0:
            return True
        with self._hb_lock:
            return time.monotonic() - self._hb_last <= self.config.heartbeat_timeout

    def _watchdog_loop(self) -> None:
        limit = self.config.heartbeat_timeout
        while self._running.is_set() and limit > 0:
            time.sleep(min(0.05, limit / 4))
            with self._hb_lock:
                silent = self._hb_armed and time.monotonic() - self._hb_last > limit
                if silent:
                    self._hb_armed = False
            if not silent:
                continue
            with self._active_lock:
                active = self._active
            latest = self._cache.latest
            moving = latest is not None and latest.state is not None and latest.state.moving
            if active is None and not moving:
                continue
            reason = f"command link silent for more than {limit} s: arm stopped"
            log.warning(reason)
            try:
                self._stop_arm(reason)
            except KatanaError as e:
                log.error("watchdog stop failed: %s", e)
            self._event(
                {
                    "id": active[0] if active else None,
                    "command": "watchdog",
                    "status": "stopped",
                    "error": reason,
                }
            )


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m hardware.katana.node",
        description="Serve a Katana arm on Zenoh (docs/API.md).",
    )
    ap.add_argument("--port", required=True, help="serial URL of the arm")
    ap.add_argument("--robot", required=True, help="robot name: keys robot/NAME/arm/...")
    ap.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    ap.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on (repeatable)",
    )
    ap.add_argument("--no-multicast", action="store_true", help="multicast scouting off")
    ap.add_argument("--mode", choices=("peer", "client", "router"), default="peer")
    ap.add_argument("--rate", type=float, default=20.0, help="state samples per second")
    ap.add_argument(
        "--heartbeat-timeout",
        type=float,
        default=1.0,
        metavar="S",
        help="stop the arm after S s without a heartbeat (0: no watchdog)",
    )
    ap.add_argument("--model", help="arm model TOML (default: the packaged 6M180)")
    ap.add_argument("--read-timeout", type=float, default=0.3, metavar="S")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    if not 0 < args.rate <= 200:
        ap.error("--rate must be in (0, 200] Hz")
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    try:
        keys = ArmKeys(args.robot)
        model = load_model(args.model)
    except (OSError, KeyError, ValueError) as e:
        ap.error(str(e))
    try:
        arm = Katana.open(args.port, model=model, timeout=args.read_timeout)
    except OSError as e:
        print(f"katana node: cannot open {args.port}: {e}", file=sys.stderr)
        return 1
    session = zenoh.open(
        session_config(args.connect, args.listen, not args.no_multicast, args.mode)
    )
    node = ArmNode(arm, session, NodeConfig(keys.robot, args.rate, args.heartbeat_timeout))
    try:
        node.start()
    except KatanaError as e:
        print(f"katana node: the arm does not answer: {type(e).__name__}: {e}", file=sys.stderr)
        session.close()
        return 1
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    print(f"katana node serving {keys.prefix}", file=sys.stderr, flush=True)
    while not done.wait(0.5):
        pass
    node.close()
    session.close()
    arm.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
