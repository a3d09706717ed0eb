"""`ArmNode`: one Katana on a Zenoh session (docs/API.md, "Zenoh interface").

Wiring only; the jobs live in their own modules: `requests` (payload validation),
`execution` (running a command, naming its outcome), `device` (the state loop, a lost
device and its reopening), `watchdog` (the commander's heartbeats); nodekit supplies
the payload bounds, the bounded pools and idempotency by request id.

Threads: the Zenoh callbacks only validate and queue. Motion commands (`MOTION`) run one
at a time in the motion worker (a second one is `busy`); `stop` has its own worker so it
is always served; `recover`, `motors` share a small pool. A full pool answers `busy`.
While the device is lost every command is rejected with `device_lost`.
"""

from __future__ import annotations

import json
import logging
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from hardware.nodekit.commands import Begin, RequestLedger, WorkerPool, query_payload, reply_json
from hardware.nodekit.payload import BadRequest, decode_object, optional_id

from ..arm import Katana
from ..errors import KatanaError, TargetOutOfRange
from ..keys import ArmKeys
from ..model import GRIPPER
from .device import DeviceLoop, Sample
from .execution import Executor, Outcome, outcome_of
from .requests import COMMANDS, ArmCommand, parse
from .watchdog import arm_watchdog

log = logging.getLogger("hardware.katana.node")
JSON = zenoh.Encoding.APPLICATION_JSON
Answer = Callable[[dict[str, Any], bool], None]


@dataclass(frozen=True)
class NodeConfig:
    """rate: state samples per second; heartbeat_timeout: s of silence of the active
    command's client after which the arm is stopped (0 disables the watchdog and the
    heartbeat requirement); stall_timeout: s without a state sample before a waiting
    command fails; lost_after: s of failing reads that count as a lost device; workers /
    backlog: the pool of non-motion commands; history: request ids remembered."""

    robot: str
    rate: float = 20.0
    heartbeat_timeout: float = 1.0
    stall_timeout: float = 2.0
    lost_after: float = 2.0
    workers: int = 2
    backlog: int = 8
    history: int = 256


@dataclass(frozen=True)
class Active:
    id: str
    command: str
    client: str | None


class ArmNode:
    """Serves one `Katana` on a Zenoh session."""

    def __init__(self, arm: Katana, session: zenoh.Session, config: NodeConfig) -> None:
        self.arm, self.session, self.config = arm, session, config
        self.keys = ArmKeys(config.robot)
        self.device = DeviceLoop(
            arm,
            config.rate,
            self._publish_state,
            self._on_lost,
            self._on_restored,
            config.lost_after,
        )
        self.watchdog = arm_watchdog(config.heartbeat_timeout, self._on_commander_silent)
        self.executor = Executor(arm, lambda: self._abort_reason)
        self.ledger = RequestLedger(config.history)
        self._motion_pool = WorkerPool(1, 1, "katana-motion")
        self._stop_pool = WorkerPool(1, 16, "katana-stop")
        self._misc_pool = WorkerPool(config.workers, config.backlog, "katana-command")
        self._active_lock = threading.Lock()
        self._active: Active | None = None
        self._abort_reason: str | None = None
        self._running = threading.Event()
        self._entities: list[Any] = []
        self._info: dict[str, Any] = {}

    # ---- lifecycle -------------------------------------------------------------------

    def start(self) -> None:
        """Read the arm's identity (KatanaError if it does not answer), then serve."""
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
        for name in COMMANDS:
            self._entities.append(s.declare_queryable(k.cmd(name), self._handler(name)))
        self._entities.append(s.declare_queryable(k.info, self._on_info))
        self._entities.append(
            s.declare_subscriber(
                k.heartbeat, lambda sample: self.watchdog.on_heartbeat(sample.payload.to_bytes())
            )
        )
        self.device.start()
        self.watchdog.start()
        self._token = s.liveliness().declare_token(k.alive)
        log.info("katana node %s serving %s", k.prefix, info)

    def close(self) -> None:
        """Stop serving; stops the arm if a motion command is active. Commands still
        running reply and publish their event before the publishers go."""
        if not self._running.is_set():
            return
        active = self.active
        if active is not None:
            try:
                self._stop_arm(f"node shutting down during {active.command} {active.id}")
            except KatanaError as e:
                log.error("could not stop the arm on shutdown: %s", e)
        for pool in (self._motion_pool, self._stop_pool, self._misc_pool):
            pool.close()  # running commands (the stopped one too) finish and reply
        self._running.clear()
        self.watchdog.close()
        self.device.close()
        self._token.undeclare()
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception:  # noqa: BLE001 - already closed with the session
                pass

    @property
    def active(self) -> Active | None:
        with self._active_lock:
            return self._active

    # ---- state and events ------------------------------------------------------------

    def _publish_state(self, s: Sample) -> None:
        active = self.active
        msg: dict[str, Any] = {
            "seq": s.seq,
            "stamp": s.wall,
            "device": "lost" if s.lost else "ok",
            "error": s.error,
            "active": None if active is None else {"id": active.id, "command": active.command},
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
        self._put(self._publisher, msg, "state")

    def _event(self, body: dict[str, Any]) -> None:
        self._put(self._events, body, "event")

    def _put(self, publisher: Any, body: dict[str, Any], what: str) -> None:
        if not self._running.is_set():
            return
        try:
            publisher.put(json.dumps(body))
        except zenoh.ZError as e:
            log.warning("%s publish failed: %s", what, e)

    def _on_lost(self, reason: str) -> None:
        self._event(
            {
                "id": None,
                "command": "device",
                "status": "lost",
                "code": "device_lost",
                "error": reason,
            }
        )

    def _on_restored(self) -> None:
        self._event(
            {"id": None, "command": "device", "status": "restored", "code": None, "error": None}
        )

    def _on_commander_silent(self, client: str, reason: str) -> None:
        """The watchdog's action: stop the arm, then publish which command it ended."""
        active = self.active  # before the stop ends it
        try:
            self._stop_arm(reason)
        except KatanaError as e:
            reason = f"{reason}; the stop failed: {type(e).__name__}: {e}"
            log.error(reason)
        self._event(
            {
                "id": active.id if active else None,
                "command": "watchdog",
                "status": "stopped",
                "code": "no_heartbeat",
                "error": reason,
                "client": client,
            }
        )

    def _on_info(self, query: zenoh.Query) -> None:
        reply_json(query, self._info, True)

    # ---- commands --------------------------------------------------------------------

    def _handler(self, name: str) -> Callable[[zenoh.Query], None]:
        def handle(query: zenoh.Query) -> None:
            try:
                self._on_query(name, query)
            except Exception:  # noqa: BLE001 - a callback must always answer
                log.exception("query %s failed", name)
                reply_json(
                    query,
                    self._body("", name, Outcome("failed", "internal", "internal error")),
                    False,
                )

        return handle

    def _on_query(self, name: str, query: zenoh.Query) -> None:
        answer: Answer = lambda body, ok: reply_json(query, body, ok)  # noqa: E731
        rid = ""
        try:
            req = decode_object(query_payload(query))
            rid = optional_id(req) or uuid.uuid4().hex
        except BadRequest as e:
            self._answer(answer, rid, name, Outcome("rejected", "bad_request", str(e)))
            return
        begin = self.ledger.begin(rid, name, answer)
        if begin in (Begin.DONE, Begin.WAITING):
            return
        if begin is Begin.CONFLICT:
            self._answer(
                answer,
                rid,
                name,
                Outcome(
                    "rejected", "id_conflict", f"id: {rid!r} was already used for another command"
                ),
            )
            return
        try:
            self._dispatch(name, req, rid, answer)
        except Exception as e:  # noqa: BLE001 - answer, and free the id for a retry
            log.exception("query %s %s failed", name, rid)
            failed = Outcome("failed", "internal", f"internal error: {type(e).__name__}: {e}")
            self._finish(answer, rid, name, failed, False)

    def _dispatch(self, name: str, req: dict[str, Any], rid: str, answer: Answer) -> None:
        """Validate a new request and queue it (or answer its rejection)."""
        try:
            cmd = parse(name, req, self.arm.model, require_client=self.watchdog.enabled)
        except (BadRequest, TargetOutOfRange) as e:
            code = "bad_request" if isinstance(e, BadRequest) else "out_of_range"
            # nothing ran: not recorded, so the id may be sent again with a good payload
            self._finish(answer, rid, name, Outcome("rejected", code, str(e)), False)
            return
        if self.device.lost:
            self._finish(
                answer,
                rid,
                name,
                Outcome("rejected", "device_lost", f"device lost: {self.device.lost_reason}"),
                False,
            )
            return
        if name == "stop":
            queued = self._stop_pool.submit(self._run_stop, answer, rid)
        elif cmd.motion:
            if not self._claim(rid, cmd):
                a = self.active
                why = f"busy with {a.command} {a.id}" if a else "busy with another motion"
                self._finish(answer, rid, name, Outcome("rejected", "busy", why), False)
                return
            queued = self._motion_pool.submit(self._run_motion, answer, rid, cmd, time.monotonic())
            if not queued:
                with self._active_lock:
                    self._active = None
        else:
            queued = self._misc_pool.submit(self._run_misc, answer, rid, cmd)
        if not queued:
            self._finish(
                answer,
                rid,
                name,
                Outcome("rejected", "busy", "busy: too many commands in flight"),
                False,
            )

    def _claim(self, rid: str, cmd: ArmCommand) -> bool:
        with self._active_lock:
            if self._active is not None:
                return False
            self._active = Active(rid, cmd.command, cmd.client)
            self._abort_reason = None
            return True

    def _run_motion(self, answer: Answer, rid: str, cmd: ArmCommand, since: float) -> None:
        t0 = time.monotonic()
        try:
            if not self.watchdog.link_alive(cmd.client):
                outcome = Outcome(
                    "rejected",
                    "no_heartbeat",
                    f"command link silent: no heartbeat from client {cmd.client} on "
                    f"{self.keys.heartbeat} within {self.config.heartbeat_timeout} s",
                )
                self._finish(answer, rid, cmd.command, outcome, False)
                return
            self.watchdog.bind(cmd.client)
            reader = self.device.cache.reader(self.arm, since, self.config.stall_timeout)
            outcome = self.executor.run(cmd, reader)
        finally:
            self.watchdog.release(cmd.client)
            with self._active_lock:
                self._active = None
        self._note_lost(outcome)
        self._finish(answer, rid, cmd.command, outcome, duration=time.monotonic() - t0)

    def _run_misc(self, answer: Answer, rid: str, cmd: ArmCommand) -> None:
        t0 = time.monotonic()
        outcome = self.executor.run(cmd)
        self._note_lost(outcome)
        self._finish(answer, rid, cmd.command, outcome, duration=time.monotonic() - t0)

    def _run_stop(self, answer: Answer, rid: str) -> None:
        t0 = time.monotonic()
        try:
            self._stop_arm("stop requested")
            outcome = Outcome("succeeded")
        except Exception as e:  # noqa: BLE001 - named in the reply
            outcome = outcome_of(e)
        self._note_lost(outcome)
        self._finish(answer, rid, "stop", outcome, duration=time.monotonic() - t0)

    def _stop_arm(self, reason: str) -> None:
        self._abort_reason = reason
        self.arm.stop()

    def _note_lost(self, outcome: Outcome) -> None:
        if outcome.code == "device_lost":
            self.device.mark_lost(outcome.error or "device lost")

    # ---- replies ---------------------------------------------------------------------

    def _body(self, rid: str, name: str, outcome: Outcome, duration: float = 0.0) -> dict[str, Any]:
        body: dict[str, Any] = {
            "id": rid,
            "command": name,
            "status": outcome.status,
            "code": outcome.code,
            "error": outcome.error,
            "duration": duration,
        }
        latest = self.device.cache.latest
        if latest is not None and latest.state is not None:
            body["joints"] = [float(v) for v in latest.state.joints]
        return body

    def _answer(self, answer: Answer, rid: str, name: str, outcome: Outcome) -> None:
        """Answer without recording (the request never entered the ledger)."""
        body = self._body(rid, name, outcome)
        answer(body, outcome.ok)
        self._event(body)

    def _finish(
        self,
        answer: Answer,
        rid: str,
        name: str,
        outcome: Outcome,
        record: bool = True,
        duration: float = 0.0,
    ) -> None:
        """Answer the request and every repeat of its id waiting for it; keep the result
        for later repeats (`record`) or forget the id (a transient rejection)."""
        body = self._body(rid, name, outcome, duration)
        answer(body, outcome.ok)
        self.ledger.finish(rid, body, outcome.ok, record)
        self._event(body)
