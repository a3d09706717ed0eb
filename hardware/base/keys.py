"""Zenoh key expressions of the base's node and client (docs/base.md, docs/API.md):
``robot/<name>/base/...``. Payloads JSON, SI units (m, rad, s). The robot-name rule and
the keys every node has: `hardware.nodekit.keys`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from hardware.nodekit.keys import MAX_ROBOT_CHARS, NodeKeys

__all__ = ["COMMANDS", "MAX_ROBOT_CHARS", "BaseKeys"]

COMMANDS = ("stop", "estop", "motors", "goto")


@dataclass(frozen=True)
class BaseKeys(NodeKeys):
    """Key expressions of one robot's base: state, event, heartbeat, info, alive,
    cmd/<COMMANDS> (nodekit) and the streams cmd_vel, odom."""

    DEVICE: ClassVar[str] = "base"
    COMMANDS: ClassVar[tuple[str, ...]] = COMMANDS

    @property
    def cmd_vel(self) -> str:
        return self.key("cmd_vel")

    @property
    def odom(self) -> str:
        return self.key("odom")
