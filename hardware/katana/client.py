"""A small client of the arm's Zenoh node (`hardware.katana.node`), for behaviours and
tools: the latest state, commands (blocking or pending), the heartbeat that keeps the
node's watchdog satisfied, and the node's liveliness.

    with KatanaClient(session, "r1") as arm:
        result = arm.move([0.0, 1.0, 0.0, 0.0, 0.0])
        if not result.ok: ...

A pending command (`send_async`) never blocks: `done()` polls, `result(timeout)` waits.
Every command carries this client's heartbeat id (`client`), so the node's watchdog
follows the client that issued the active command (docs/API.md).
"""

from __future__ import annotations

import json
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import zenoh

from .keys import ArmKeys

JSON = zenoh.Encoding.APPLICATION_JSON
REPLY_MARGIN = 10.0  # s beyond a command's own timeout before the query gives up


@dataclass(frozen=True)
class CommandResult:
    """The node's answer: status "succeeded" | "failed" | "stopped" | "rejected" |
    "timeout" (no answer), the machine `code` (e.g. "busy", "device_lost",
    "bad_request"; docs/API.md), the error text, the joints after the command (rad)."""

    id: str
    command: str
    status: str
    error: str | None = None
    joints: tuple[float, ...] | None = None
    duration: float = 0.0
    code: str | None = None

    @property
    def ok(self) -> bool:
        return self.status == "succeeded"

    @classmethod
    def from_json(cls, raw: bytes, rid: str, command: str) -> CommandResult:
        try:
            d = json.loads(raw)
            joints = d.get("joints")
            return cls(
                str(d.get("id", rid)),
                str(d.get("command", command)),
                str(d.get("status", "failed")),
                d.get("error"),
                None if joints is None else tuple(float(v) for v in joints),
                float(d.get("duration", 0.0)),
                d.get("code"),
            )
        except (UnicodeDecodeError, ValueError, TypeError, AttributeError):
            return cls(rid, command, "failed", f"unreadable reply {raw[:80]!r}", code="internal")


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
        """The answer; status "timeout" if none came within `timeout` s."""
        if not self._event.wait(timeout):
            return CommandResult(self.id, self.command, "timeout", "no answer yet")
        assert self._result is not None
        return self._result


class KatanaClient:
    """Client of one robot's arm node on an open Zenoh session."""

    def __init__(
        self,
        session: zenoh.Session,
        robot: str,
        heartbeat_period: float = 0.2,
        heartbeat: bool = True,
    ) -> None:
        self.session, self.keys = session, ArmKeys(robot)
        self.client_id = uuid.uuid4().hex
        self._lock = threading.Lock()
        self._state: dict[str, Any] | None = None
        self._state_event = threading.Event()
        self._sub = session.declare_subscriber(self.keys.state, self._on_state)
        self._hb_stop = threading.Event()
        self._hb_sent = threading.Event()
        self._hb_thread: threading.Thread | None = None
        if heartbeat:
            self._hb_thread = threading.Thread(
                target=self._beat, args=(heartbeat_period,), daemon=True, name="katana-heartbeat"
            )
            self._hb_thread.start()

    def close(self) -> None:
        self._hb_stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=2.0)
        self._sub.undeclare()

    def __enter__(self) -> KatanaClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- state -----------------------------------------------------------------------

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            msg = json.loads(sample.payload.to_bytes())
        except (UnicodeDecodeError, json.JSONDecodeError):
            return
        with self._lock:
            self._state = msg
        self._state_event.set()

    def state(self, timeout: float = 1.0) -> dict[str, Any] | None:
        """The latest state message (docs/API.md), waiting up to `timeout` s for the
        first; None if none came."""
        self._state_event.wait(timeout)
        with self._lock:
            return self._state

    def info(self, timeout: float = 2.0) -> dict[str, Any] | None:
        for reply in self.session.get(self.keys.info, timeout=timeout):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
        return None

    def alive(self, timeout: float = 1.0) -> bool:
        """Whether the node's liveliness token is present."""
        replies = self.session.liveliness().get(self.keys.alive, timeout=timeout)
        return any(r.ok is not None for r in replies)

    def watch_alive(self, callback: Callable[[bool], None]) -> Any:
        """Call `callback(True/False)` as the node appears / disappears; returns the
        subscriber (undeclare it to stop)."""
        return self.session.liveliness().declare_subscriber(
            self.keys.alive, lambda s: callback(s.kind == zenoh.SampleKind.PUT), history=True
        )

    # ---- commands --------------------------------------------------------------------

    def send_async(
        self, command: str, payload: dict[str, Any] | None = None, timeout: float | None = None
    ) -> PendingCommand:
        """Send `command` (keys.COMMANDS) with `payload`; returns at once."""
        body = dict(payload or {})
        rid = str(body.setdefault("id", uuid.uuid4().hex))
        body.setdefault("client", self.client_id)
        if timeout is not None:
            body["timeout"] = timeout
        pending = PendingCommand(rid, command)
        if self._hb_thread is not None:
            self._hb_sent.wait(1.0)  # the node wants a heartbeat before the first motion

        def on_reply(reply: zenoh.Reply) -> None:
            ok = reply.ok
            raw = ok.payload.to_bytes() if ok is not None else reply.err.payload.to_bytes()
            pending._set(CommandResult.from_json(raw, rid, command))

        def on_done() -> None:  # the query closed: no (more) replies will come
            pending._set(CommandResult(rid, command, "timeout", "no reply from the arm node"))

        self.session.get(
            self.keys.cmd(command),
            zenoh.handlers.Callback(on_reply, on_done),
            payload=json.dumps(body),
            encoding=JSON,
            timeout=(timeout or 120.0) + REPLY_MARGIN,
        )
        return pending

    def send(
        self, command: str, payload: dict[str, Any] | None = None, timeout: float | None = None
    ) -> CommandResult:
        """Send and wait for the answer."""
        pending = self.send_async(command, payload, timeout)
        return pending.result((timeout or 120.0) + 2 * REPLY_MARGIN)

    def move(self, joints: Sequence[float], timeout: float | None = None) -> CommandResult:
        return self.send("move", {"joints": [float(v) for v in joints]}, timeout)

    def trajectory(
        self,
        times: Sequence[float],
        points: Sequence[Sequence[float]],
        velocities: Sequence[Sequence[float]] | None = None,
        timeout: float | None = None,
    ) -> CommandResult:
        body: dict[str, Any] = {"times": list(times), "points": [list(p) for p in points]}
        if velocities is not None:
            body["velocities"] = [list(v) for v in velocities]
        return self.send("trajectory", body, timeout)

    def gripper(self, close: bool, timeout: float | None = None) -> CommandResult:
        return self.send("gripper", {"action": "close" if close else "open"}, timeout)

    def calibrate(self, timeout: float | None = None) -> CommandResult:
        return self.send("calibrate", {}, timeout)

    def stop(self) -> CommandResult:
        return self.send("stop", {}, 10.0)

    def recover(self) -> CommandResult:
        return self.send("recover", {}, 10.0)

    def motors(self, on: bool) -> CommandResult:
        return self.send("motors", {"on": on}, 10.0)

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
            pass  # the session closed
        finally:
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass
