"""`BaseNode`: one Pioneer base on a Zenoh session (docs/base.md, "Zenoh node").

Wiring only: `requests` validates, `execution` runs commands, `watchdog` holds the
cmd_vel timeout and the goto's heartbeat watchdog; nodekit supplies the payload bounds,
the bounded pools and idempotency by request id.

Threads: Zenoh callbacks validate and queue. goto runs alone in the motion worker (a
second one is `busy`); stop / estop have their own worker so they are always served;
motors uses a small pool. cmd_vel (a put, not a query) goes to the driver at once and
preempts a running goto. Odometry is published from the driver's reader thread at most
`odom_rate` times a second, its increment accumulated over the skipped SIPs.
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

import numpy as np
import zenoh

from hardware.nodekit.commands import Begin, RequestLedger, WorkerPool, query_payload, reply_json
from hardware.nodekit.payload import BadRequest, decode_object, optional_id

from ..driver import BaseState, Odometry, PioneerBase
from ..ekf import BasePoseEKF
from ..errors import BaseError
from ..geometry import relative
from ..keys import COMMANDS, BaseKeys
from .execution import Executor, Outcome, outcome_of
from .requests import BaseCommand, parse, parse_cmd_vel
from .watchdog import CmdVelTimeout, CommandWatchdog

log = logging.getLogger("hardware.base.node")
JSON = zenoh.Encoding.APPLICATION_JSON
Answer = Callable[[dict[str, Any], bool], None]


@dataclass(frozen=True)
class NodeConfig:
    """odom_rate: odometry messages per second (Hz); state_rate: state messages per
    second; cmd_vel_timeout: s a cmd_vel holds (RosAria 0.6); heartbeat_timeout: s of
    silence of the goto's client before the base is stopped (0: off, no client needed);
    history: request ids remembered."""

    robot: str
    odom_rate: float = 10.0
    state_rate: float = 2.0
    cmd_vel_timeout: float = 0.6
    heartbeat_timeout: float = 1.0
    history: int = 256


@dataclass(frozen=True)
class Active:
    id: str
    command: str
    client: str | None


class BaseNode:
    """Serves one `PioneerBase` on a Zenoh session."""

    def __init__(self, base: PioneerBase, session: zenoh.Session, config: NodeConfig) -> None:
        self.base, self.session, self.config = base, session, config
        self.keys = BaseKeys(config.robot)
        self._abort = threading.Event()
        self._abort_reason: str | None = None
        self.executor = Executor(base, self._abort, lambda: self._abort_reason)
        self.cmd_vel_timeout = CmdVelTimeout(config.cmd_vel_timeout, self._on_cmd_vel_timeout)
        self.watchdog = CommandWatchdog(config.heartbeat_timeout, self._on_silent)
        self.ledger = RequestLedger(config.history)
        self._motion_pool = WorkerPool(1, 0, "base-motion")
        self._stop_pool = WorkerPool(1, 16, "base-stop")
        self._misc_pool = WorkerPool(1, 8, "base-command")
        self._active_lock = threading.Lock()
        self._active: Active | None = None
        self._running = threading.Event()
        self._entities: list[Any] = []
        self._odom_lock = threading.Lock()
        self._ekf: BasePoseEKF | None = None
        self._published: Odometry | None = None
        self._last_odom_put = 0.0
        self._state_thread: threading.Thread | None = None
        self._last_flags: tuple[bool, ...] | None = None

    # ---- lifecycle -------------------------------------------------------------------

    def start(self) -> None:
        s, k = self.session, self.keys
        self._running.set()
        self._odom_pub = s.declare_publisher(k.odom, encoding=JSON)
        self._state_pub = s.declare_publisher(k.state, encoding=JSON)
        self._event_pub = s.declare_publisher(k.event, encoding=JSON)
        self._entities += [self._odom_pub, self._state_pub, self._event_pub]
        for name in COMMANDS:
            self._entities.append(s.declare_queryable(k.cmd(name), self._handler(name)))
        self._entities.append(s.declare_queryable(k.info, self._on_info))
        self._entities.append(s.declare_subscriber(k.cmd_vel, self._on_cmd_vel))
        self._entities.append(
            s.declare_subscriber(
                k.heartbeat, lambda sample: self.watchdog.on_heartbeat(sample.payload.to_bytes())
            )
        )
        self.base.add_listener(self._on_sip)
        self.cmd_vel_timeout.start()
        self.watchdog.start()
        self._state_thread = threading.Thread(target=self._state_loop, daemon=True)
        self._state_thread.start()
        self._token = s.liveliness().declare_token(k.alive)
        log.info("base node %s serving %s", k.prefix, self.base.identity)

    def close(self) -> None:
        """Stop serving; the base is stopped if anything drives it."""
        if not self._running.is_set():
            return
        self._abort_all("node shutting down")
        for pool in (self._motion_pool, self._stop_pool, self._misc_pool):
            pool.close()
        self._running.clear()
        self.cmd_vel_timeout.close()
        self.watchdog.close()
        if self._state_thread is not None:
            self._state_thread.join(2.0)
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

    # ---- odometry and state ----------------------------------------------------------

    def _on_sip(self, odom: Odometry, state: BaseState) -> None:
        with self._odom_lock:
            if self._ekf is None or self._published is None:
                self._ekf = BasePoseEKF(odom.pose, np.zeros((3, 3)), self.base.model.noise)
                self._published = odom
                delta = (0.0, 0.0, 0.0)
            else:
                delta = relative(self._published.pose, odom.pose)
                if odom.stamp - self._last_odom_put < 1.0 / self.config.odom_rate:
                    return
                self._ekf.predict(delta)
                self._published = odom
            self._last_odom_put = odom.stamp
            cov = self._ekf.covariance
        msg = {
            "stamp": odom.wall,
            "seq": odom.seq,
            "frame": "odom",
            "child_frame": "base_link",
            "x": odom.x,
            "y": odom.y,
            "theta": odom.theta,
            "v": odom.v,
            "w": odom.w,
            "delta": list(delta),
            "covariance": [float(c) for c in cov.ravel()],
            "stalled": state.stalled,
        }
        self._put(self._odom_pub, msg, "odom")
        flags = (state.stalled, state.motors_enabled, state.connected)
        if flags != self._last_flags:
            self._last_flags = flags
            self._publish_state()

    def _state_message(self) -> dict[str, Any]:
        st = self.base.state()
        active = self.active
        ident = self.base.identity
        return {
            "stamp": time.time(),
            "battery": st.battery,
            "stalled": {"left": st.left_stalled, "right": st.right_stalled},
            "bumpers": st.bumpers,
            "motors": st.motors_enabled,
            "moving": st.moving,
            "device": "ok" if st.connected else "lost",
            "error": st.error,
            "reconnects": st.reconnects,
            "bad_checksums": st.bad_checksums,
            "cmd_vel_active": self.cmd_vel_timeout.active,
            "active": None if active is None else {"id": active.id, "command": active.command},
            "robot": None if ident is None else ident.name,
        }

    def _publish_state(self) -> None:
        self._put(self._state_pub, self._state_message(), "state")

    def _state_loop(self) -> None:
        period = 1.0 / self.config.state_rate
        while self._running.is_set():
            self._publish_state()
            time.sleep(period)

    def _put(self, publisher: Any, body: dict[str, Any], what: str) -> None:
        if not self._running.is_set():
            return
        try:
            publisher.put(json.dumps(body))
        except zenoh.ZError as e:
            log.warning("%s publish failed: %s", what, e)

    def _event(self, body: dict[str, Any]) -> None:
        self._put(self._event_pub, body, "event")

    def _on_info(self, query: zenoh.Query) -> None:
        ident, cfg, m = self.base.identity, self.base.config, self.base.model
        vmax, wmax = self.base.limits()
        info = {
            "name": ident.name if ident else None,
            "class": ident.robot_class if ident else None,
            "subclass": ident.subclass if ident else None,
            "firmware": cfg.firmware if cfg else None,
            "max_speed": vmax,
            "max_turn_rate": wmax,
            "noise": m.noise.__dict__,
            "cmd_vel_timeout": self.config.cmd_vel_timeout,
        }
        reply_json(query, info, True)

    # ---- cmd_vel ---------------------------------------------------------------------

    def _on_cmd_vel(self, sample: zenoh.Sample) -> None:
        try:
            req = decode_object(sample.payload.to_bytes(), max_bytes=1024, max_depth=2)
            cmd = parse_cmd_vel(req, self.base.model)
        except BadRequest as e:
            self._event(
                {"command": "cmd_vel", "status": "rejected", "code": "bad_request", "error": str(e)}
            )
            return
        active = self.active
        if active is not None:
            self._abort_motion(f"preempted by cmd_vel during {active.command} {active.id}")
        try:
            self.base.set_velocity(cmd.v, cmd.w)
            self.cmd_vel_timeout.fed()
        except (BaseError, ValueError) as e:
            out = outcome_of(e)
            self._event(
                {"command": "cmd_vel", "status": out.status, "code": out.code, "error": out.error}
            )

    def _on_cmd_vel_timeout(self, silent_for: float) -> None:
        reason = (
            f"no cmd_vel for {silent_for:.2f} s (timeout {self.config.cmd_vel_timeout} s): "
            "base stopped"
        )
        try:
            self.base.set_velocity(0.0, 0.0)
        except BaseError as e:
            reason += f" (stop failed: {e})"
        self._event(
            {"command": "cmd_vel", "status": "stopped", "code": "cmd_vel_timeout", "error": reason}
        )

    # ---- commands --------------------------------------------------------------------

    def _handler(self, name: str) -> Callable[[zenoh.Query], None]:
        def handle(query: zenoh.Query) -> None:
            try:
                self._on_query(name, query)
            except Exception:  # noqa: BLE001 - a callback must always answer
                log.exception("query %s failed", name)
                body = self._body("", name, Outcome("failed", "internal", "internal error"))
                reply_json(query, body, False)

        return handle

    def _on_query(self, name: str, query: zenoh.Query) -> None:
        answer: Answer = lambda body, ok: reply_json(query, body, ok)  # noqa: E731
        rid = ""
        try:
            req = decode_object(query_payload(query))
            rid = optional_id(req) or uuid.uuid4().hex
        except BadRequest as e:
            body = self._body(rid, name, Outcome("rejected", "bad_request", str(e)))
            answer(body, False)
            self._event(body)
            return
        begin = self.ledger.begin(rid, name, answer)
        if begin in (Begin.DONE, Begin.WAITING):
            return
        if begin is Begin.CONFLICT:
            why = f"id: {rid!r} was already used for another command"
            body = self._body(rid, name, Outcome("rejected", "id_conflict", why))
            answer(body, False)
            return
        try:
            cmd = parse(name, req, require_client=self.watchdog.enabled)
        except BadRequest as e:
            self._finish(answer, rid, name, Outcome("rejected", "bad_request", str(e)))
            return
        if not self.base.connected and name != "stop" and name != "estop":
            why = f"base not connected: {self.base.state().error}"
            self._finish(answer, rid, name, Outcome("rejected", "device_lost", why), False)
            return
        if name in ("stop", "estop"):
            queued = self._stop_pool.submit(self._run_stop, answer, rid, cmd)
        elif cmd.motion:
            if not self._claim(rid, cmd):
                a = self.active
                why = f"busy with {a.command} {a.id}" if a else "busy with another motion"
                self._finish(answer, rid, name, Outcome("rejected", "busy", why), False)
                return
            queued = self._motion_pool.submit(self._run_motion, answer, rid, cmd)
            if not queued:
                with self._active_lock:
                    self._active = None
        else:
            queued = self._misc_pool.submit(self._run_misc, answer, rid, cmd)
        if not queued:
            why = "busy: too many commands in flight"
            self._finish(answer, rid, name, Outcome("rejected", "busy", why), False)

    def _claim(self, rid: str, cmd: BaseCommand) -> bool:
        with self._active_lock:
            if self._active is not None:
                return False
            self._active = Active(rid, cmd.command, cmd.client)
            self._abort.clear()
            self._abort_reason = None
            return True

    def _run_motion(self, answer: Answer, rid: str, cmd: BaseCommand) -> None:
        t0 = time.monotonic()
        try:
            if not self.watchdog.link_alive(cmd.client):
                why = (
                    f"command link silent: no heartbeat from client {cmd.client} on "
                    f"{self.keys.heartbeat} within {self.config.heartbeat_timeout} s"
                )
                self._finish(
                    answer, rid, cmd.command, Outcome("rejected", "no_heartbeat", why), False
                )
                return
            self.cmd_vel_timeout.cancel()
            self.watchdog.bind(cmd.client)

            def progress(p: dict[str, Any]) -> None:
                self._event({"id": rid, "command": cmd.command, "status": "running", **p})

            outcome = self.executor.run(cmd, progress)
        finally:
            self.watchdog.release(cmd.client)
            with self._active_lock:
                self._active = None
        self._finish(answer, rid, cmd.command, outcome, duration=time.monotonic() - t0)

    def _run_misc(self, answer: Answer, rid: str, cmd: BaseCommand) -> None:
        t0 = time.monotonic()
        outcome = self.executor.run(cmd, lambda p: None)
        self._finish(answer, rid, cmd.command, outcome, duration=time.monotonic() - t0)

    def _run_stop(self, answer: Answer, rid: str, cmd: BaseCommand) -> None:
        t0 = time.monotonic()
        self._abort_all(f"{cmd.command} requested")
        outcome = self.executor.run(cmd, lambda p: None)
        self._finish(answer, rid, cmd.command, outcome, duration=time.monotonic() - t0)

    def _abort_motion(self, reason: str) -> None:
        self._abort_reason = reason
        self._abort.set()

    def _abort_all(self, reason: str) -> None:
        self.cmd_vel_timeout.cancel()
        if self.active is not None:
            self._abort_motion(reason)
        try:
            self.base.set_velocity(0.0, 0.0)
        except BaseError:
            pass

    def _on_silent(self, client: str, silent_for: float) -> None:
        active = self.active
        reason = (
            f"command link silent: no heartbeat from client {client} for {silent_for:.1f} s "
            f"(limit {self.config.heartbeat_timeout} s): base stopped"
        )
        log.warning(reason)
        self._abort_motion(reason)
        try:
            self.base.stop()
        except BaseError as e:
            log.error("watchdog stop failed: %s", e)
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

    # ---- replies ---------------------------------------------------------------------

    def _body(self, rid: str, name: str, outcome: Outcome, duration: float = 0.0) -> dict[str, Any]:
        body: dict[str, Any] = {
            "id": rid,
            "command": name,
            "status": outcome.status,
            "code": outcome.code,
            "error": outcome.error,
            "duration": duration,
            **outcome.extra,
        }
        odom = self.base.odometry()
        if odom is not None and "pose" not in body:
            body["pose"] = list(odom.pose)
        return body

    def _finish(
        self,
        answer: Answer,
        rid: str,
        name: str,
        outcome: Outcome,
        record: bool = True,
        duration: float = 0.0,
    ) -> None:
        body = self._body(rid, name, outcome, duration)
        answer(body, outcome.ok)
        self.ledger.finish(rid, body, outcome.ok, record)
        self._event(body)
