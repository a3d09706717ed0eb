"""Zenoh key expressions shared by the arm's node and client (docs/API.md). All payloads
are JSON in SI units (m, rad, s). Session configuration: `hardware.nodekit.zenoh_config`."""

from __future__ import annotations

from dataclasses import dataclass

COMMANDS = ("move", "trajectory", "gripper", "calibrate", "stop", "recover", "motors")
MAX_ROBOT_CHARS = 64


@dataclass(frozen=True)
class ArmKeys:
    """Key expressions of one robot's arm: ``robot/<name>/arm/...``."""

    robot: str

    def __post_init__(self) -> None:
        if (
            not isinstance(self.robot, str)
            or not 0 < len(self.robot) <= MAX_ROBOT_CHARS
            or not self.robot.isprintable()
            or any(c in self.robot for c in "/*$?# ")
        ):
            raise ValueError(
                f"robot name {self.robot!r} must be one key chunk of 1–{MAX_ROBOT_CHARS} "
                "printable characters without / * $ ? # or spaces"
            )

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
