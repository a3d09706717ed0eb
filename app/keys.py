"""The task interface's key expressions (docs/app.md "Task interface")."""

from __future__ import annotations

from dataclasses import dataclass

from hardware.nodekit.keys import check_robot


@dataclass(frozen=True)
class TaskKeys:
    robot: str

    def __post_init__(self) -> None:
        check_robot(self.robot)

    @property
    def root(self) -> str:
        return f"robot/{self.robot}"

    pick = property(lambda self: f"{self.root}/task/pick")
    cancel = property(lambda self: f"{self.root}/task/cancel")
    status_all = property(lambda self: f"{self.root}/task/status/*")
    estop = property(lambda self: f"{self.root}/estop")
    state = property(lambda self: f"{self.root}/state")
    pose = property(lambda self: f"{self.root}/pose")
    alive = property(lambda self: f"{self.root}/app/alive")
    tree = property(lambda self: f"{self.root}/tree")
    history = property(lambda self: f"{self.root}/task/history")
    map = property(lambda self: f"{self.root}/map")
    camera_image = property(lambda self: f"{self.root}/camera/image")  # orbit images, for a UI
    camera_view = property(lambda self: f"{self.root}/camera/view")  # a fresh image + its pose

    def model(self, task: str) -> str:
        return f"{self.root}/task/model/{task}"

    def status(self, task: str) -> str:
        return f"{self.root}/task/status/{task}"
