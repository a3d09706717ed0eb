"""Validation of the arm node's command payloads (pure: no I/O).

`parse(command, req, model, require_client)` turns a decoded JSON object into a frozen
`ArmCommand` or raises `BadRequest(field, message)` (nodekit) naming the field; targets
outside the arm model's limits raise `TargetOutOfRange`. Every number must be a JSON
number (no strings, no booleans, finite); ids and client ids are 1–64 printable ASCII
characters; times are bounded. docs/API.md, "Zenoh interface".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.payload import (
    BadRequest,
    boolean,
    choice,
    number,
    numbers,
    optional_id,
)

from ..keys import COMMANDS
from ..model import NUM_JOINTS, ArmModel

MOTION = frozenset({"move", "trajectory", "gripper", "calibrate"})
MAX_TIMEOUT = 3600.0  # s, the longest a command may be given
MAX_TRAJECTORY_TIME = 600.0  # s, the last waypoint of a trajectory
MIN_SPAN = 0.01  # s between waypoints (the firmware's time unit)


@dataclass(frozen=True)
class ArmCommand:
    """One validated command: `command` (COMMANDS), the issuing `client` (heartbeat id,
    None when not required), an optional `timeout` (s) and the command's parameters:
    joints (5, rad) for move; times (K, s from now), points (K × 5 rad), velocities
    (K × 5 rad/s | None) for trajectory; close for gripper; on for motors."""

    command: str
    client: str | None = None
    timeout: float | None = None
    joints: np.ndarray | None = field(default=None, compare=False)
    times: np.ndarray | None = field(default=None, compare=False)
    points: np.ndarray | None = field(default=None, compare=False)
    velocities: np.ndarray | None = field(default=None, compare=False)
    close: bool = False
    on: bool = False

    @property
    def motion(self) -> bool:
        return self.command in MOTION


def parse(
    command: str, req: dict[str, Any], model: ArmModel, require_client: bool = False
) -> ArmCommand:
    """The validated `command` for request `req` (BadRequest, TargetOutOfRange)."""
    if command not in COMMANDS:
        raise BadRequest("command", f"unknown command {command!r}")
    client = optional_id(req, "client")
    if require_client and command in MOTION and client is None:
        raise BadRequest(
            "client",
            "missing: a motion command names its heartbeat client (the 'client' of its "
            "heartbeats), so that the watchdog follows the commander",
        )
    timeout = number(req, "timeout", 0.0, MAX_TIMEOUT, required=False)
    base = {"command": command, "client": client, "timeout": timeout}
    if command == "move":
        q = numbers(req, "joints", (NUM_JOINTS,))
        model.encoders_from_joints(q)  # TargetOutOfRange names the joint
        return ArmCommand(**base, joints=q)
    if command == "trajectory":
        return ArmCommand(**base, **_trajectory(req, model))
    if command == "gripper":
        return ArmCommand(**base, close=choice(req, "action", ("open", "close")) == "close")
    if command == "motors":
        return ArmCommand(**base, on=boolean(req, "on"))
    return ArmCommand(**base)


def _trajectory(req: dict[str, Any], model: ArmModel) -> dict[str, Any]:
    times = numbers(req, "times", (None,))
    assert times is not None
    k = len(times)
    if not 1 <= k <= model.max_segments:
        raise BadRequest("times", f"must hold 1…{model.max_segments} waypoint times, got {k}")
    if times[0] < 0 or np.any(np.diff(times) < MIN_SPAN):
        raise BadRequest(
            "times", f"must be ≥ 0 s and increase by at least {MIN_SPAN} s from one to the next"
        )
    if times[-1] > MAX_TRAJECTORY_TIME:
        raise BadRequest(
            "times",
            f"last waypoint at {times[-1]:g} s, beyond the limit of {MAX_TRAJECTORY_TIME} s",
        )
    points = numbers(req, "points", (k, NUM_JOINTS))
    velocities = numbers(req, "velocities", (k, NUM_JOINTS), required=False)
    model.check_joints(points)
    return {"times": times, "points": points, "velocities": velocities}
