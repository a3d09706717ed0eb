"""Validation of the base node's requests (nodekit payload rules): every problem is one
`BadRequest(field, message)`; nothing reaches the driver unless it is valid."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from common.payload import BadRequest, boolean, number, optional_id

from ..model import BaseModel

MAX_GOTO_DISTANCE = 20.0  # m


@dataclass(frozen=True)
class CmdVel:
    """A velocity command (m/s, rad/s) put on cmd_vel; clamped to the base's limits."""

    v: float
    w: float
    client: str | None


@dataclass(frozen=True)
class BaseCommand:
    """One validated queryable command. goto: the goal (x, y, theta) relative to the
    pose at the start (m, rad, base_link at start), `timeout` s (None: from the
    distance); motors: `on`."""

    command: str
    client: str | None = None
    goal: tuple[float, float, float] | None = None
    timeout: float | None = None
    on: bool | None = None

    @property
    def motion(self) -> bool:
        return self.command == "goto"


def parse_cmd_vel(req: dict[str, Any], model: BaseModel) -> CmdVel:
    v = number(req, "v", -math.inf, math.inf)
    w = number(req, "w", -math.inf, math.inf)
    assert v is not None and w is not None
    v, w = model.clamp(v, w)
    return CmdVel(v, w, optional_id(req, "client"))


def parse(name: str, req: dict[str, Any], require_client: bool) -> BaseCommand:
    client = optional_id(req, "client")
    if name == "goto":
        if require_client and client is None:
            raise BadRequest(
                "client",
                "missing: goto names its heartbeat client (the 'client' of its heartbeats)",
            )
        x = number(req, "x", -MAX_GOTO_DISTANCE, MAX_GOTO_DISTANCE)
        y = number(req, "y", -MAX_GOTO_DISTANCE, MAX_GOTO_DISTANCE)
        th = number(req, "theta", -math.pi - 1e-9, math.pi, default=0.0)
        assert x is not None and y is not None and th is not None
        timeout = number(req, "timeout", 0.0, 3600.0, required=False)
        return BaseCommand("goto", client, (x, y, th), timeout)
    if name == "motors":
        return BaseCommand("motors", client, on=boolean(req, "on"))
    return BaseCommand(name, client)
