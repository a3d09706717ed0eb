"""Robot names and the key expressions of a node (docs/API.md, "Node conventions").

Every key of the robot starts with ``robot/<name>/``; `check_robot` is the one rule for
`<name>`: a single key chunk of 1–64 printable characters without ``/ * $ ? #`` or
spaces. `NodeKeys` builds the keys every command node has under
``robot/<name>/<DEVICE>/``: ``state``, ``event``, ``heartbeat``, ``info``, ``alive``
and ``cmd/<command>`` for its `COMMANDS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

MAX_ROBOT_CHARS = 64
_FORBIDDEN = "/*$?# "


def check_robot(name: object) -> str:
    """`name` if it is a valid robot name (one key chunk), else ValueError naming it."""
    if (
        not isinstance(name, str)
        or not 0 < len(name) <= MAX_ROBOT_CHARS
        or not name.isprintable()
        or any(c in name for c in _FORBIDDEN)
    ):
        raise ValueError(
            f"robot name {name!r} must be one key chunk of 1–{MAX_ROBOT_CHARS} "
            "printable characters without / * $ ? # or spaces"
        )
    return name


@dataclass(frozen=True)
class NodeKeys:
    """Key expressions of one robot's node ``robot/<robot>/<DEVICE>/...``; a subclass
    names its `DEVICE` and its `COMMANDS` (the ``cmd/<name>`` queryables)."""

    robot: str
    DEVICE: ClassVar[str] = ""
    COMMANDS: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        check_robot(self.robot)

    @property
    def prefix(self) -> str:
        return f"robot/{self.robot}/{self.DEVICE}"

    def key(self, leaf: str) -> str:
        """``<prefix>/<leaf>``."""
        return f"{self.prefix}/{leaf}"

    @property
    def state(self) -> str:
        return self.key("state")

    @property
    def event(self) -> str:
        return self.key("event")

    @property
    def heartbeat(self) -> str:
        return self.key("heartbeat")

    @property
    def info(self) -> str:
        return self.key("info")

    @property
    def alive(self) -> str:
        return self.key("alive")

    def cmd(self, name: str) -> str:
        """The queryable of command `name` (ValueError for a command the node lacks)."""
        if name not in self.COMMANDS:
            raise ValueError(
                f"unknown {self.DEVICE} command {name!r}; one of {', '.join(self.COMMANDS)}"
            )
        return self.key(f"cmd/{name}")
