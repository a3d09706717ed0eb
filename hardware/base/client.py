"""A client of the base's Zenoh node (`hardware.base.node`) for the daemon, behaviours
and tools: the latest odometry and state, cmd_vel, commands (blocking or pending), the
heartbeat that keeps a goto alive, and the node's liveliness.

    with BaseClient(session, "r1") as base:
        base.motors(True)
        result = base.goto(1.0, 0.0, 0.0)       # relative goal in base_link (m, rad)
        base.cmd_vel(0.2, 0.0)                  # holds 0.6 s unless repeated
        base.odom()                             # {"x", "y", "theta", "covariance", ...}

A pending command (`send_async`) never blocks: `done()` polls, `result(timeout)` waits.
The command link (queries, heartbeat, liveliness) is nodekit's `NodeClient`; this module
adds the base's result type, its streams and commands.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from hardware.nodekit.client import DEFAULT_TIMEOUT, JSON, REPLY_MARGIN, NodeClient, Pending

from .keys import BaseKeys

__all__ = [
    "DEFAULT_TIMEOUT",
    "JSON",
    "REPLY_MARGIN",
    "BaseClient",
    "CommandResult",
    "PendingCommand",
]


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

    @classmethod
    def timeout(cls, rid: str, command: str, error: str) -> CommandResult:
        """No answer (yet): status and code "timeout"."""
        return cls(rid, command, "timeout", "timeout", error)


class PendingCommand(Pending[CommandResult]):
    """A command sent and not yet answered."""

    result_type = CommandResult


class BaseClient(NodeClient[CommandResult]):
    """Client of one robot's base node on an open Zenoh session:
    `BaseClient(session, robot, heartbeat_period=0.2, heartbeat=True)`."""

    keys_type = BaseKeys
    keys: BaseKeys
    pending_type = PendingCommand
    no_reply = "no reply"
    heartbeat_name = "base-heartbeat"

    def _declare(self) -> None:
        self._odom = self._stream(self.keys.odom)
        self._state = self._stream(self.keys.state)
        self._cmd_vel_pub = self.session.declare_publisher(self.keys.cmd_vel, encoding=JSON)
        self._entities.append(self._cmd_vel_pub)

    def __enter__(self) -> BaseClient:
        return self

    # ---- streams ---------------------------------------------------------------------

    def odom(self, timeout: float = 1.0) -> dict[str, Any] | None:
        """The latest odometry message (pose, velocities, `delta`, covariance in odom),
        waiting up to `timeout` s for the first."""
        return self._odom.get(timeout)

    def state(self, timeout: float = 1.0) -> dict[str, Any] | None:
        return self._state.get(timeout)

    def on_odom(self, listener: Callable[[dict[str, Any]], None]) -> None:
        """Call `listener(message)` on every odometry message (e.g. to feed an EKF)."""
        self._odom.listen(listener)

    # ---- commands --------------------------------------------------------------------

    def cmd_vel(self, v: float, w: float) -> None:
        """Put a velocity (m/s, rad/s); the node stops the base unless it is repeated
        within its cmd_vel timeout (0.6 s)."""
        self._cmd_vel_pub.put(json.dumps({"v": float(v), "w": float(w), "client": self.client_id}))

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
