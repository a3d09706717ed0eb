"""A client of the base's Zenoh node (`hardware.base.node`) for the daemon, behaviours
and tools: the latest odometry and state, cmd_vel, commands (blocking or pending), the
heartbeat that keeps a goto alive, and the node's liveliness.

    with BaseClient(session, "r1") as base:
        base.motors(True)
        result = base.goto(1.0, 0.0, 0.0)       # relative goal in base_link (m, rad)
        base.cmd_vel(0.2, 0.0)                  # holds 0.6 s unless repeated
        base.odom()                             # {"x", "y", "theta", "covariance", ...}

A pending command (`send_async`) never blocks: `done()` polls, `result(timeout)` waits.
"""

from __future__ import annotations

import json
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from .keys import BaseKeys

JSON = zenoh.Encoding.APPLICATION_JSON
REPLY_MARGIN = 10.0  # s beyond a command's own timeout before the query gives up
DEFAULT_TIMEOUT = 120.0


@dataclass(frozen=True)
class CommandResult:
    """The node's answer: status "succeeded" | "failed" | "stopped" | "rejected" |
    "timeout" (no answer), `code`, `error`, and the rest of the reply (e.g. goto's
    "pose", "goal", "remaining" in odom)."""

    id: str
    command: str
    status: str
    code: str | None = None
    error: str | None = None
    body: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "succeeded"

    @classmethod
    def from_json(cls, raw: bytes, rid: str, command: str) -> CommandResult:
        try:
            d = json.loads(raw)
            if not isinstance(d, dict):
                raise ValueError("not an object")
        except ValueError:
            return cls(rid, command, "failed", "bad_reply", f"unreadable reply {raw[:80]!r}")
        return cls(
            str(d.get("id", rid)),
            str(d.get("command", command)),
            str(d.get("status", "failed")),
            d.get("code"),
            d.get("error"),
            d,
        )


class PendingCommand:
    """A command sent and not yet answered."""

    def __init__(self, rid: str, command: str) -> None:
        self.id, self.command = rid, command
        self._event = threading.Event()
        self._result: CommandResult | None = None

    def _set(self, result: CommandResult) -> None:
        if self._result is None:
            self._result = result
            self._event.set()

    def done(self) -> bool:
        return self._event.is_set()

    def result(self, timeout: float | None = None) -> CommandResult:
        if not self._event.wait(timeout):
            return CommandResult(self.id, self.command, "timeout", "timeout", "no answer yet")
        assert self._result is not None
        return self._result


class BaseClient:
    """Client of one robot's base node on an open Zenoh session."""

    def __init__(
        self,
        session: zenoh.Session,
        robot: str,
        heartbeat_period: float = 0.2,
        heartbeat: bool = True,
    ) -> None:
        self.session, self.keys = session, BaseKeys(robot)
        self.client_id = uuid.uuid4().hex
        self._lock = threading.Lock()
        self._latest: dict[str, dict[str, Any] | None] = {"odom": None, "state": None}
        self._events = {"odom": threading.Event(), "state": threading.Event()}
        self._odom_listeners: list[Callable[[dict[str, Any]], None]] = []
        self._subs = [
            session.declare_subscriber(self.keys.odom, lambda s: self._on("odom", s)),
            session.declare_subscriber(self.keys.state, lambda s: self._on("state", s)),
        ]
        self._cmd_vel_pub = session.declare_publisher(self.keys.cmd_vel, encoding=JSON)
        self._hb_stop = threading.Event()
        self._hb_sent = threading.Event()
        self._hb_thread: threading.Thread | None = None
        if heartbeat:
            self._hb_thread = threading.Thread(
                target=self._beat, args=(heartbeat_period,), daemon=True, name="base-heartbeat"
            )
            self._hb_thread.start()

    def close(self) -> None:
        self._hb_stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=2.0)
        for sub in self._subs:
            sub.undeclare()
        self._cmd_vel_pub.undeclare()

    def __enter__(self) -> BaseClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- streams ---------------------------------------------------------------------

    def _on(self, what: str, sample: zenoh.Sample) -> None:
        try:
            msg = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self._latest[what] = msg
            listeners = list(self._odom_listeners) if what == "odom" else []
        self._events[what].set()
        for listener in listeners:
            listener(msg)

    def odom(self, timeout: float = 1.0) -> dict[str, Any] | None:
        """The latest odometry message (pose, velocities, `delta`, covariance in odom),
        waiting up to `timeout` s for the first."""
        self._events["odom"].wait(timeout)
        with self._lock:
            return self._latest["odom"]

    def state(self, timeout: float = 1.0) -> dict[str, Any] | None:
        self._events["state"].wait(timeout)
        with self._lock:
            return self._latest["state"]

    def on_odom(self, listener: Callable[[dict[str, Any]], None]) -> None:
        """Call `listener(message)` on every odometry message (e.g. to feed an EKF)."""
        with self._lock:
            self._odom_listeners.append(listener)

    def info(self, timeout: float = 2.0) -> dict[str, Any] | None:
        for reply in self.session.get(self.keys.info, timeout=timeout):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
        return None

    def alive(self, timeout: float = 1.0) -> bool:
        replies = self.session.liveliness().get(self.keys.alive, timeout=timeout)
        return any(r.ok is not None for r in replies)

    def watch_alive(self, callback: Callable[[bool], None]) -> Any:
        """`callback(True/False)` as the node appears / disappears; returns the
        subscriber (undeclare it to stop)."""
        return self.session.liveliness().declare_subscriber(
            self.keys.alive, lambda s: callback(s.kind == zenoh.SampleKind.PUT), history=True
        )

    # ---- commands --------------------------------------------------------------------

    def cmd_vel(self, v: float, w: float) -> None:
        """Put a velocity (m/s, rad/s); the node stops the base unless it is repeated
        within its cmd_vel timeout (0.6 s)."""
        self._cmd_vel_pub.put(json.dumps({"v": float(v), "w": float(w), "client": self.client_id}))

    def send_async(
        self, command: str, payload: dict[str, Any] | None = None, timeout: float | None = None
    ) -> PendingCommand:
        body = dict(payload or {})
        rid = str(body.setdefault("id", uuid.uuid4().hex))
        body.setdefault("client", self.client_id)
        if timeout is not None:
            body["timeout"] = timeout
        pending = PendingCommand(rid, command)
        if self._hb_thread is not None:
            self._hb_sent.wait(1.0)

        def on_reply(reply: zenoh.Reply) -> None:
            ok = reply.ok
            raw = ok.payload.to_bytes() if ok is not None else reply.err.payload.to_bytes()
            pending._set(CommandResult.from_json(raw, rid, command))

        def on_done() -> None:
            pending._set(CommandResult(rid, command, "timeout", "timeout", "no reply"))

        self.session.get(
            self.keys.cmd(command),
            zenoh.handlers.Callback(on_reply, on_done),
            payload=json.dumps(body),
            encoding=JSON,
            timeout=(timeout or DEFAULT_TIMEOUT) + REPLY_MARGIN,
        )
        return pending

    def send(
        self, command: str, payload: dict[str, Any] | None = None, timeout: float | None = None
    ) -> CommandResult:
        pending = self.send_async(command, payload, timeout)
        return pending.result((timeout or DEFAULT_TIMEOUT) + 2 * REPLY_MARGIN)

    def goto(
        self, x: float, y: float, theta: float = 0.0, timeout: float | None = None
    ) -> CommandResult:
        """Drive to (x, y, theta) relative to the current pose (base_link, m, rad)."""
        return self.send("goto", {"x": float(x), "y": float(y), "theta": float(theta)}, timeout)

    def goto_async(
        self, x: float, y: float, theta: float = 0.0, timeout: float | None = None
    ) -> PendingCommand:
        body = {"x": float(x), "y": float(y), "theta": float(theta)}
        return self.send_async("goto", body, timeout)

    def stop(self) -> CommandResult:
        return self.send("stop", {}, 10.0)

    def estop(self) -> CommandResult:
        return self.send("estop", {}, 10.0)

    def motors(self, on: bool) -> CommandResult:
        return self.send("motors", {"on": bool(on)}, 10.0)

    # ---- heartbeat -------------------------------------------------------------------

    def _beat(self, period: float) -> None:
        pub = self.session.declare_publisher(self.keys.heartbeat, encoding=JSON)
        seq = 0
        try:
            while not self._hb_stop.is_set():
                pub.put(json.dumps({"client": self.client_id, "seq": seq, "stamp": time.time()}))
                self._hb_sent.set()
                seq += 1
                self._hb_stop.wait(period)
        except zenoh.ZError:
            pass
        finally:
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass
