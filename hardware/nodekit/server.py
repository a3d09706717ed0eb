"""The request path every command node shares (docs/API.md, "Node conventions").

`CommandServer` serves a node's ``cmd/<name>`` queryables: it decodes the payload
(bounded strict JSON, `id` of 1–64 printable ASCII, made up when absent), runs each id
once (`RequestLedger`: a repeat gets the recorded reply, the same id for another
command is `id_conflict`), hands a new request to the node's `dispatch`, and runs the
job the node submits in one of three lanes:

- `STOP`: its own worker (16 waiting), so a stop is always served;
- `MOTION`: one at a time (a second one is `busy`), the active command (`Active`)
  bound to its commander's heartbeats (`CommandWatchdog`): without a fresh heartbeat
  the command is rejected `no_heartbeat`; when the heartbeats stop, the node's `halt`
  stops the device and a watchdog event names the client and the command;
- `MISC`: a small pool.

A full lane is `busy`. Every reply is one JSON body `{"id", "command", "status",
"code", "error", "duration", ...}` (the node's `annotate` adds its own fields), sent
with `reply` or, for a rejection, `reply_err`, and published on ``event``. A failure
inside a node's dispatch is answered `internal` and frees the id. The node keeps its
device, its executor and its streams; `publisher` / `subscriber` declare them so that
`close` undeclares everything.
"""

from __future__ import annotations

import json
import logging
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from common.payload import BadRequest, decode_object, optional_id
from common.queries import query_payload, reply_json

from .commands import Begin, RequestLedger, WorkerPool
from .keys import NodeKeys
from .watchdog import CommandWatchdog

JSON = zenoh.Encoding.APPLICATION_JSON
Answer = Callable[[dict[str, Any], bool], None]  # (reply body, ok)
STOP, MOTION, MISC = "stop", "motion", "misc"


@dataclass(frozen=True)
class Outcome:
    """How a command ended: status "succeeded" | "stopped" | "failed" | "rejected", a
    machine `code`, a one-line `error`, and fields the reply carries besides (`extra`)."""

    status: str
    code: str | None = None
    error: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Whether the reply is an ok reply (everything but a rejection)."""
        return self.status != "rejected"


SUCCEEDED = Outcome("succeeded")


@dataclass(frozen=True)
class Active:
    """The motion command that runs: its id, command and commander (heartbeat id)."""

    id: str
    command: str
    client: str | None


@dataclass(frozen=True)
class Lanes:
    """The workers of a node: the motion lane's backlog, the misc pool's size."""

    motion_backlog: int = 1
    workers: int = 2
    backlog: int = 8
    stop_backlog: int = 16


class CommandServer:
    """The queryable side of one node (see the module docstring).

    `dispatch(name, req, rid, answer)` validates a new request and calls `submit` (or
    `finish` with its rejection); `annotate(body)` adds the node's fields to every reply
    (e.g. the joints, the pose); `halt(reason)` stops the device when the commander
    falls silent and returns the reason the watchdog event gives; `settle(outcome)`
    sees every outcome before it is answered. `device` ("arm", "base") names what was
    stopped. `event_on_conflict`: whether an `id_conflict` rejection is published too.
    """

    def __init__(
        self,
        name: str,
        device: str,
        keys: NodeKeys,
        heartbeat_timeout: float,
        history: int,
        lanes: Lanes,
        dispatch: Callable[[str, dict[str, Any], str, Answer], None],
        annotate: Callable[[dict[str, Any]], None],
        halt: Callable[[str], str],
        settle: Callable[[Outcome], None] | None = None,
        logger: logging.Logger | None = None,
        event_on_conflict: bool = True,
    ) -> None:
        self.keys, self.device, self.heartbeat_timeout = keys, device, heartbeat_timeout
        self._dispatch, self._annotate, self._halt = dispatch, annotate, halt
        self._settle = settle or (lambda outcome: None)
        self.log = logger or logging.getLogger(__name__)
        self._event_on_conflict = event_on_conflict
        self.ledger = RequestLedger(history)
        self.watchdog = CommandWatchdog(heartbeat_timeout, self._on_silent)
        self._pools = {
            MOTION: WorkerPool(1, lanes.motion_backlog, f"{name}-motion"),
            STOP: WorkerPool(1, lanes.stop_backlog, f"{name}-stop"),
            MISC: WorkerPool(lanes.workers, lanes.backlog, f"{name}-command"),
        }
        self._active_lock = threading.Lock()
        self._active: Active | None = None
        self.abort = threading.Event()  # set (with abort_reason) to end the motion
        self.abort_reason: str | None = None
        self._running = threading.Event()
        self._entities: list[Any] = []
        self._token: Any = None
        self._events: Any = None

    # ---- lifecycle -------------------------------------------------------------------

    @property
    def running(self) -> bool:
        return self._running.is_set()

    def open(self, session: zenoh.Session, info: Callable[[], dict[str, Any]]) -> None:
        """Serve: the event publisher, the command queryables, ``info`` (replying
        `info()`), the heartbeat subscriber and the watchdog. The node then starts its
        own streams and calls `announce`."""
        self.session = session
        self._running.set()
        self._events = self.publisher(self.keys.event)
        for name in self.keys.COMMANDS:
            self._queryable(self.keys.cmd(name), self._handler(name))
        self._queryable(self.keys.info, lambda q: reply_json(q, info(), True))
        self.subscriber(
            self.keys.heartbeat, lambda s: self.watchdog.on_heartbeat(s.payload.to_bytes())
        )
        self.watchdog.start()

    def _queryable(self, key: str, callback: Callable[[zenoh.Query], Any]) -> None:
        self._entities.append(self.session.declare_queryable(key, callback))

    def publisher(self, key: str) -> Any:
        """A JSON publisher on `key`, undeclared by `close`."""
        pub = self.session.declare_publisher(key, encoding=JSON)
        self._entities.append(pub)
        return pub

    def subscriber(self, key: str, callback: Callable[[zenoh.Sample], Any]) -> Any:
        """A subscriber on `key`, undeclared by `close`."""
        sub = self.session.declare_subscriber(key, callback)
        self._entities.append(sub)
        return sub

    def announce(self) -> None:
        """Declare the liveliness token (``alive``): the node serves."""
        self._token = self.session.liveliness().declare_token(self.keys.alive)

    def drain(self) -> None:
        """Let running commands finish and reply (their events still go out), then stop
        publishing and watching."""
        for pool in self._pools.values():
            pool.close()
        self._running.clear()
        self.watchdog.close()

    def close(self) -> None:
        """Withdraw the token and undeclare everything (after `drain`)."""
        if self._token is not None:
            self._token.undeclare()
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception:  # noqa: BLE001 - already closed with the session
                pass

    # ---- publishing ------------------------------------------------------------------

    def put(self, publisher: Any, body: dict[str, Any], what: str) -> None:
        """Publish `body` as JSON while serving (a failed put is logged)."""
        if not self._running.is_set():
            return
        try:
            publisher.put(json.dumps(body))
        except zenoh.ZError as e:
            self.log.warning("%s publish failed: %s", what, e)

    def event(self, body: dict[str, Any]) -> None:
        self.put(self._events, body, "event")

    # ---- the active motion -----------------------------------------------------------

    @property
    def active(self) -> Active | None:
        with self._active_lock:
            return self._active

    def _claim(self, rid: str, command: str, client: str | None) -> bool:
        with self._active_lock:
            if self._active is not None:
                return False
            self._active = Active(rid, command, client)
            self.abort.clear()
            self.abort_reason = None
            return True

    def _release(self) -> None:
        with self._active_lock:
            self._active = None

    def abort_motion(self, reason: str) -> None:
        """Ask the active motion to end `stopped` with `reason`."""
        self.abort_reason = reason
        self.abort.set()

    def _on_silent(self, client: str, silent_for: float) -> None:
        active = self.active  # before the stop ends it
        reason = (
            f"command link silent: no heartbeat from client {client} for {silent_for:.1f} s "
            f"(limit {self.heartbeat_timeout} s): {self.device} stopped"
        )
        self.log.warning(reason)
        reason = self._halt(reason)
        self.event(
            {
                "id": active.id if active else None,
                "command": "watchdog",
                "status": "stopped",
                "code": "no_heartbeat",
                "error": reason,
                "client": client,
            }
        )

    # ---- requests --------------------------------------------------------------------

    def _handler(self, name: str) -> Callable[[zenoh.Query], None]:
        def handle(query: zenoh.Query) -> None:
            try:
                self._on_query(name, query)
            except Exception:  # noqa: BLE001 - a callback must always answer
                self.log.exception("query %s failed", name)
                body = self.body("", name, Outcome("failed", "internal", "internal error"))
                reply_json(query, body, False)

        return handle

    def _on_query(self, name: str, query: zenoh.Query) -> None:
        answer: Answer = lambda body, ok: reply_json(query, body, ok)  # noqa: E731
        rid = ""
        try:
            req = decode_object(query_payload(query))
            rid = optional_id(req) or uuid.uuid4().hex
        except BadRequest as e:
            self.answer(answer, rid, name, Outcome("rejected", "bad_request", str(e)))
            return
        begin = self.ledger.begin(rid, name, answer)
        if begin in (Begin.DONE, Begin.WAITING):
            return
        if begin is Begin.CONFLICT:
            why = f"id: {rid!r} was already used for another command"
            conflict = Outcome("rejected", "id_conflict", why)
            self.answer(answer, rid, name, conflict, publish=self._event_on_conflict)
            return
        try:
            self._dispatch(name, req, rid, answer)
        except Exception as e:  # noqa: BLE001 - answer, and free the id for a retry
            self.log.exception("query %s %s failed", name, rid)
            failed = Outcome("failed", "internal", f"internal error: {type(e).__name__}: {e}")
            self.finish(answer, rid, name, failed, False)

    def submit(
        self,
        answer: Answer,
        rid: str,
        command: str,
        client: str | None,
        lane: str,
        job: Callable[[], Outcome],
    ) -> None:
        """Run `job` (→ its Outcome) in `lane` and answer with its outcome; `busy` when
        the lane is full or, for MOTION, another motion is active."""
        if lane == MOTION:
            if not self._claim(rid, command, client):
                a = self.active
                why = f"busy with {a.command} {a.id}" if a else "busy with another motion"
                self.finish(answer, rid, command, Outcome("rejected", "busy", why), False)
                return
            queued = self._pools[MOTION].submit(self._run_motion, answer, rid, command, client, job)
            if not queued:
                self._release()
        else:
            queued = self._pools[lane].submit(self._run, answer, rid, command, job)
        if not queued:
            why = "busy: too many commands in flight"
            self.finish(answer, rid, command, Outcome("rejected", "busy", why), False)

    def _run(self, answer: Answer, rid: str, command: str, job: Callable[[], Outcome]) -> None:
        t0 = time.monotonic()
        outcome = job()
        self._settle(outcome)
        self.finish(answer, rid, command, outcome, duration=time.monotonic() - t0)

    def _run_motion(
        self,
        answer: Answer,
        rid: str,
        command: str,
        client: str | None,
        job: Callable[[], Outcome],
    ) -> None:
        t0 = time.monotonic()
        try:
            if not self.watchdog.link_alive(client):
                why = (
                    f"command link silent: no heartbeat from client {client} on "
                    f"{self.keys.heartbeat} within {self.heartbeat_timeout} s"
                )
                self.finish(answer, rid, command, Outcome("rejected", "no_heartbeat", why), False)
                return
            self.watchdog.bind(client)
            outcome = job()
        finally:
            self.watchdog.release(client)
            self._release()
        self._settle(outcome)
        self.finish(answer, rid, command, outcome, duration=time.monotonic() - t0)

    # ---- replies ---------------------------------------------------------------------

    def body(self, rid: str, name: str, outcome: Outcome, duration: float = 0.0) -> dict[str, Any]:
        """The reply body of `outcome` (with the node's own fields)."""
        body: dict[str, Any] = {
            "id": rid,
            "command": name,
            "status": outcome.status,
            "code": outcome.code,
            "error": outcome.error,
            "duration": duration,
            **outcome.extra,
        }
        self._annotate(body)
        return body

    def answer(
        self, answer: Answer, rid: str, name: str, outcome: Outcome, publish: bool = True
    ) -> None:
        """Answer without recording (the request never entered the ledger)."""
        body = self.body(rid, name, outcome)
        answer(body, outcome.ok)
        if publish:
            self.event(body)

    def finish(
        self,
        answer: Answer,
        rid: str,
        name: str,
        outcome: Outcome,
        record: bool = True,
        duration: float = 0.0,
    ) -> None:
        """Answer the request and every repeat of its id waiting for it; keep the result
        for later repeats (`record`) or forget the id (nothing ran: it may be resent)."""
        body = self.body(rid, name, outcome, duration)
        answer(body, outcome.ok)
        self.ledger.finish(rid, body, outcome.ok, record)
        self.event(body)
