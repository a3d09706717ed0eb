"""Zenoh key expressions and session configuration shared by the arm's node and client
(documented in docs/API.md). All payloads are JSON in SI units (m, rad, s)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

import zenoh

COMMANDS = ("move", "trajectory", "gripper", "calibrate", "stop", "recover", "motors")


@dataclass(frozen=True)
class ArmKeys:
    """Key expressions of one robot's arm: ``robot/<name>/arm/...``."""

    robot: str

    def __post_init__(self) -> None:
        if not self.robot or any(c in self.robot for c in "/*$?#"):
            raise ValueError(f"robot name {self.robot!r} must be one non-empty key chunk")

    @property
    def prefix(self) -> str:
        return f"robot/{self.robot}/arm"

    @property
    def state(self) -> str:
        return f"{self.prefix}/state"

    @property
    def event(self) -> str:
        return f"{self.prefix}/event"

    @property
    def heartbeat(self) -> str:
        return f"{self.prefix}/heartbeat"

    @property
    def info(self) -> str:
        return f"{self.prefix}/info"

    @property
    def alive(self) -> str:
        return f"{self.prefix}/alive"

    def cmd(self, name: str) -> str:
        if name not in COMMANDS:
            raise ValueError(f"unknown arm command {name!r}; one of {', '.join(COMMANDS)}")
        return f"{self.prefix}/cmd/{name}"


def session_config(
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    multicast: bool = True,
    mode: str = "peer",
) -> zenoh.Config:
    """A Zenoh config with explicit endpoints (e.g. ``tcp/127.0.0.1:7447``) and multicast
    scouting on or off."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    if connect:
        cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast)))
    return cfg
