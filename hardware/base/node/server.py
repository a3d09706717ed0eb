"""`BaseNode`: one Pioneer base on a Zenoh session (docs/base.md, "Zenoh node").

Wiring only: `requests` validates, `execution` runs commands, `watchdog` holds the
cmd_vel timeout; nodekit's `CommandServer` supplies the request path shared by every
node (payload bounds, idempotency by request id, the bounded lanes, the goto's heartbeat
watchdog, the replies and their events).

Threads: Zenoh callbacks validate and queue. goto runs alone in the motion worker (a
second one is `busy`); stop / estop have their own worker so they are always served;
motors uses a small pool. cmd_vel (a put, not a query) goes to the driver at once and
preempts a running goto. Odometry is published from the driver's reader thread at most
`odom_rate` times a second, its increment accumulated over the skipped SIPs.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from common.payload import BadRequest, decode_object
from hardware.nodekit.server import (
    MISC,
    MOTION,
    STOP,
    Active,
    Answer,
    CommandServer,
    Lanes,
    Outcome,
)

from ..driver import BaseState, Odometry, PioneerBase
from ..ekf import BasePoseEKF
from ..errors import BaseError
from ..geometry import relative
from ..keys import BaseKeys
from .execution import Executor, outcome_of
from .requests import BaseCommand, parse, parse_cmd_vel
from .watchdog import CmdVelTimeout

log = logging.getLogger("hardware.base.node")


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


class BaseNode:
    """Serves one `PioneerBase` on a Zenoh session."""

    def __init__(self, base: PioneerBase, session: zenoh.Session, config: NodeConfig) -> None:
        self.base, self.session, self.config = base, session, config
        self.keys = BaseKeys(config.robot)
        self.server = CommandServer(
            "base",
            "base",
            self.keys,
            config.heartbeat_timeout,
            config.history,
            Lanes(motion_backlog=0, workers=1, backlog=8),
            dispatch=self._dispatch,
            annotate=self._annotate,
            halt=self._halt,
            logger=log,
            event_on_conflict=False,  # as it always was (docs/base.md: every reply)
        )
        self.watchdog, self.ledger = self.server.watchdog, self.server.ledger
        self.executor = Executor(base, self.server.abort, lambda: self.server.abort_reason)
        self.cmd_vel_timeout = CmdVelTimeout(config.cmd_vel_timeout, self._on_cmd_vel_timeout)
        self._odom_lock = threading.Lock()
        self._ekf: BasePoseEKF | None = None
        self._published: Odometry | None = None
        self._last_odom_put = 0.0
        self._state_thread: threading.Thread | None = None
        self._last_flags: tuple[bool, ...] | None = None

    # ---- lifecycle -------------------------------------------------------------------

    def start(self) -> None:
        k = self.keys
        self.server.open(self.session, self._info)
        self._odom_pub = self.server.publisher(k.odom)
        self._state_pub = self.server.publisher(k.state)
        self.server.subscriber(k.cmd_vel, self._on_cmd_vel)
        self.base.add_listener(self._on_sip)
        self.cmd_vel_timeout.start()
        self._state_thread = threading.Thread(target=self._state_loop, daemon=True)
        self._state_thread.start()
        self.server.announce()
        log.info("base node %s serving %s", k.prefix, self.base.identity)

    def close(self) -> None:
        """Stop serving; the base is stopped if anything drives it."""
        if not self.server.running:
            return
        self._abort_all("node shutting down")
        self.server.drain()
        self.cmd_vel_timeout.close()
        if self._state_thread is not None:
            self._state_thread.join(2.0)
        self.server.close()

    @property
    def active(self) -> Active | None:
        return self.server.active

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
        self.server.put(self._odom_pub, msg, "odom")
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
        self.server.put(self._state_pub, self._state_message(), "state")

    def _state_loop(self) -> None:
        period = 1.0 / self.config.state_rate
        while self.server.running:
            self._publish_state()
            time.sleep(period)

    def _info(self) -> dict[str, Any]:
        ident, cfg, m = self.base.identity, self.base.config, self.base.model
        vmax, wmax = self.base.limits()
        return {
            "name": ident.name if ident else None,
            "class": ident.robot_class if ident else None,
            "subclass": ident.subclass if ident else None,
            "firmware": cfg.firmware if cfg else None,
            "max_speed": vmax,
            "max_turn_rate": wmax,
            "noise": m.noise.__dict__,
            "cmd_vel_timeout": self.config.cmd_vel_timeout,
        }

    # ---- cmd_vel ---------------------------------------------------------------------

    def _on_cmd_vel(self, sample: zenoh.Sample) -> None:
        try:
            req = decode_object(sample.payload.to_bytes(), max_bytes=1024, max_depth=2)
            cmd = parse_cmd_vel(req, self.base.model)
        except BadRequest as e:
            self.server.event(
                {"command": "cmd_vel", "status": "rejected", "code": "bad_request", "error": str(e)}
            )
            return
        active = self.active
        if active is not None:
            self.server.abort_motion(f"preempted by cmd_vel during {active.command} {active.id}")
        try:
            self.base.set_velocity(cmd.v, cmd.w)
            self.cmd_vel_timeout.fed()
        except (BaseError, ValueError) as e:
            out = outcome_of(e)
            self.server.event(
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
        self.server.event(
            {"command": "cmd_vel", "status": "stopped", "code": "cmd_vel_timeout", "error": reason}
        )

    # ---- commands --------------------------------------------------------------------

    def _dispatch(self, name: str, req: dict[str, Any], rid: str, answer: Answer) -> None:
        """Validate a new request and queue it (or answer its rejection)."""
        try:
            cmd = parse(name, req, require_client=self.watchdog.enabled)
        except BadRequest as e:  # recorded under its id, as the base node always did
            self.server.finish(answer, rid, name, Outcome("rejected", "bad_request", str(e)))
            return
        if not self.base.connected and name != "stop" and name != "estop":
            why = f"base not connected: {self.base.state().error}"
            self.server.finish(answer, rid, name, Outcome("rejected", "device_lost", why), False)
            return
        if name in ("stop", "estop"):
            lane, job = STOP, lambda: self._run_stop(cmd)
        elif cmd.motion:
            lane, job = MOTION, lambda: self._run_goto(rid, cmd)
        else:
            lane, job = MISC, lambda: self.executor.run(cmd, lambda p: None)
        self.server.submit(answer, rid, cmd.command, cmd.client, lane, job)

    def _run_goto(self, rid: str, cmd: BaseCommand) -> Outcome:
        """In the motion lane, bound to the goto's client: drives, reporting progress."""
        self.cmd_vel_timeout.cancel()

        def progress(p: dict[str, Any]) -> None:
            self.server.event({"id": rid, "command": cmd.command, "status": "running", **p})

        return self.executor.run(cmd, progress)

    def _run_stop(self, cmd: BaseCommand) -> Outcome:
        self._abort_all(f"{cmd.command} requested")
        return self.executor.run(cmd, lambda p: None)

    def _abort_all(self, reason: str) -> None:
        self.cmd_vel_timeout.cancel()
        if self.active is not None:
            self.server.abort_motion(reason)
        try:
            self.base.set_velocity(0.0, 0.0)
        except BaseError:
            pass

    def _halt(self, reason: str) -> str:
        """The watchdog's action: end the goto and stop the base."""
        self.server.abort_motion(reason)
        try:
            self.base.stop()
        except BaseError as e:
            log.error("watchdog stop failed: %s", e)
        return reason

    def _annotate(self, body: dict[str, Any]) -> None:
        """Every reply carries the odometry pose (odom) unless the outcome gave one."""
        odom = self.base.odometry()
        if odom is not None and "pose" not in body:
            body["pose"] = list(odom.pose)
