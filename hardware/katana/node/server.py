"""`ArmNode`: one Katana on a Zenoh session (docs/API.md, "Zenoh interface").

Wiring only; the jobs live in their own modules: `requests` (payload validation),
`execution` (running a command, naming its outcome), `device` (the state loop, a lost
device and its reopening); nodekit's `CommandServer` supplies the request path shared by
every node (payload bounds, idempotency by request id, the bounded lanes, the
commander's heartbeat watchdog, the replies and their events).

Threads: the Zenoh callbacks only validate and queue. Motion commands (`MOTION`) run one
at a time in the motion worker (a second one is `busy`); `stop` has its own worker so it
is always served; `recover`, `motors` share a small pool. A full pool answers `busy`.
While the device is lost every command is rejected with `device_lost`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import zenoh

from common.payload import BadRequest
from hardware.nodekit.server import (
    MISC,
    MOTION,
    STOP,
    SUCCEEDED,
    Active,
    Answer,
    CommandServer,
    Lanes,
    Outcome,
)

from ..arm import Katana
from ..errors import KatanaError, TargetOutOfRange
from ..keys import ArmKeys
from ..model import GRIPPER
from .device import DeviceLoop, Sample
from .execution import Executor, outcome_of
from .requests import ArmCommand, parse

log = logging.getLogger("hardware.katana.node")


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
        self.server = CommandServer(
            "katana",
            "arm",
            self.keys,
            config.heartbeat_timeout,
            config.history,
            Lanes(motion_backlog=1, workers=config.workers, backlog=config.backlog),
            dispatch=self._dispatch,
            annotate=self._annotate,
            halt=self._halt,
            settle=self._note_lost,
            logger=log,
        )
        self.watchdog, self.ledger = self.server.watchdog, self.server.ledger
        self.executor = Executor(arm, lambda: self.server.abort_reason)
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
        self.server.open(self.session, lambda: self._info)
        self._publisher = self.server.publisher(self.keys.state)
        self.device.start()
        self.server.announce()
        log.info("katana node %s serving %s", self.keys.prefix, info)

    def close(self) -> None:
        """Stop serving; stops the arm if a motion command is active. Commands still
        running reply and publish their event before the publishers go."""
        if not self.server.running:
            return
        active = self.active
        if active is not None:
            try:
                self._stop_arm(f"node shutting down during {active.command} {active.id}")
            except KatanaError as e:
                log.error("could not stop the arm on shutdown: %s", e)
        self.server.drain()  # running commands (the stopped one too) finish and reply
        self.device.close()
        self.server.close()

    @property
    def active(self) -> Active | None:
        return self.server.active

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
        self.server.put(self._publisher, msg, "state")

    def _on_lost(self, reason: str) -> None:
        self.server.event(
            {
                "id": None,
                "command": "device",
                "status": "lost",
                "code": "device_lost",
                "error": reason,
            }
        )

    def _on_restored(self) -> None:
        self.server.event(
            {"id": None, "command": "device", "status": "restored", "code": None, "error": None}
        )

    def _halt(self, reason: str) -> str:
        """The watchdog's action: stop the arm; the reason its event gives."""
        try:
            self._stop_arm(reason)
        except KatanaError as e:
            reason = f"{reason}; the stop failed: {type(e).__name__}: {e}"
            log.error(reason)
        return reason

    # ---- commands --------------------------------------------------------------------

    def _dispatch(self, name: str, req: dict[str, Any], rid: str, answer: Answer) -> None:
        """Validate a new request and queue it (or answer its rejection)."""
        try:
            cmd = parse(name, req, self.arm.model, require_client=self.watchdog.enabled)
        except (BadRequest, TargetOutOfRange) as e:
            code = "bad_request" if isinstance(e, BadRequest) else "out_of_range"
            # nothing ran: not recorded, so the id may be sent again with a good payload
            self.server.finish(answer, rid, name, Outcome("rejected", code, str(e)), False)
            return
        if self.device.lost:
            why = f"device lost: {self.device.lost_reason}"
            self.server.finish(answer, rid, name, Outcome("rejected", "device_lost", why), False)
            return
        if name == "stop":
            lane, job = STOP, self._run_stop
        elif cmd.motion:
            since = time.monotonic()  # flags read before the command do not count
            lane, job = MOTION, lambda: self._run_motion(cmd, since)
        else:
            lane, job = MISC, lambda: self.executor.run(cmd)
        self.server.submit(answer, rid, cmd.command, cmd.client, lane, job)

    def _run_motion(self, cmd: ArmCommand, since: float) -> Outcome:
        """In the motion lane, bound to the commander: waits on the state loop's samples."""
        reader = self.device.cache.reader(self.arm, since, self.config.stall_timeout)
        return self.executor.run(cmd, reader)

    def _run_stop(self) -> Outcome:
        try:
            self._stop_arm("stop requested")
        except Exception as e:  # noqa: BLE001 - named in the reply
            return outcome_of(e)
        return SUCCEEDED

    def _stop_arm(self, reason: str) -> None:
        self.server.abort_motion(reason)
        self.arm.stop()

    def _note_lost(self, outcome: Outcome) -> None:
        if outcome.code == "device_lost":
            self.device.mark_lost(outcome.error or "device lost")

    def _annotate(self, body: dict[str, Any]) -> None:
        """Every reply carries the latest joints (rad) when there are any."""
        latest = self.device.cache.latest
        if latest is not None and latest.state is not None:
            body["joints"] = [float(v) for v in latest.state.joints]
