"""Zenoh key expressions shared by the arm's node and client (docs/API.md). All payloads
are JSON in SI units (m, rad, s). Session configuration: `hardware.nodekit.zenoh_config`;
the robot-name rule and the common keys: `hardware.nodekit.keys`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from hardware.nodekit.keys import MAX_ROBOT_CHARS, NodeKeys

__all__ = ["COMMANDS", "MAX_ROBOT_CHARS", "ArmKeys"]

COMMANDS = ("move", "trajectory", "gripper", "calibrate", "stop", "recover", "motors")


@dataclass(frozen=True)
class ArmKeys(NodeKeys):
    """Key expressions of one robot's arm: ``robot/<name>/arm/...`` (state, event,
    heartbeat, info, alive, cmd/<COMMANDS>)."""

    DEVICE: ClassVar[str] = "arm"
    COMMANDS: ClassVar[tuple[str, ...]] = COMMANDS
