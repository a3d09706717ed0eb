"""A small client of the arm's Zenoh node (`hardware.katana.node`), for behaviours and
tools: the latest state, commands (blocking or pending), the heartbeat that keeps the
node's watchdog satisfied, and the node's liveliness.

    with KatanaClient(session, "r1") as arm:
        result = arm.move([0.0, 1.0, 0.0, 0.0, 0.0])
        if not result.ok: ...

A pending command (`send_async`) never blocks: `done()` polls, `result(timeout)` waits.
Every command carries this client's heartbeat id (`client`), so the node's watchdog
follows the client that issued the active command (docs/API.md). The command link
(queries, heartbeat, liveliness) is nodekit's `NodeClient`; this module adds the arm's
result type and commands.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from hardware.nodekit.client import JSON, REPLY_MARGIN, NodeClient, Pending

from .keys import ArmKeys

__all__ = ["JSON", "REPLY_MARGIN", "CommandResult", "KatanaClient", "PendingCommand"]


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

    @classmethod
    def timeout(cls, rid: str, command: str, error: str) -> CommandResult:
        """No answer (yet): status "timeout", no code."""
        return cls(rid, command, "timeout", error)


class PendingCommand(Pending[CommandResult]):
    """A command sent and not yet answered."""

    result_type = CommandResult


class KatanaClient(NodeClient[CommandResult]):
    """Client of one robot's arm node on an open Zenoh session:
    `KatanaClient(session, robot, heartbeat_period=0.2, heartbeat=True)`."""

    keys_type = ArmKeys
    keys: ArmKeys
    pending_type = PendingCommand
    no_reply = "no reply from the arm node"
    heartbeat_name = "katana-heartbeat"

    def _declare(self) -> None:
        self._state = self._stream(self.keys.state)

    def __enter__(self) -> KatanaClient:
        return self

    def state(self, timeout: float = 1.0) -> dict[str, Any] | None:
        """The latest state message (docs/API.md), waiting up to `timeout` s for the
        first; None if none came."""
        return self._state.get(timeout)

    # ---- commands --------------------------------------------------------------------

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
