"""Zenoh key expressions of the base's node and client (docs/base.md, docs/API.md):
``robot/<name>/base/...``. Payloads JSON, SI units (m, rad, s)."""

from __future__ import annotations

from dataclasses import dataclass

COMMANDS = ("stop", "estop", "motors", "goto")
MAX_ROBOT_CHARS = 64


@dataclass(frozen=True)
class BaseKeys:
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
        return f"robot/{self.robot}/base"

    def _key(self, leaf: str) -> str:
        return f"{self.prefix}/{leaf}"

    @property
    def cmd_vel(self) -> str:
        return self._key("cmd_vel")

    @property
    def odom(self) -> str:
        return self._key("odom")

    @property
    def state(self) -> str:
        return self._key("state")

    @property
    def event(self) -> str:
        return self._key("event")

    @property
    def heartbeat(self) -> str:
        return self._key("heartbeat")

    @property
    def info(self) -> str:
        return self._key("info")

    @property
    def alive(self) -> str:
        return self._key("alive")

    def cmd(self, name: str) -> str:
        if name not in COMMANDS:
            raise ValueError(f"unknown base command {name!r}; one of {', '.join(COMMANDS)}")
        return self._key(f"cmd/{name}")
