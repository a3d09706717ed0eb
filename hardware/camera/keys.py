"""Key expressions and the capture reply's attachment (docs/app.md "Wrist camera")."""

from __future__ import annotations

from dataclasses import dataclass

from hardware.nodekit.keys import check_robot
from perception.geometry import CameraIntrinsics


@dataclass(frozen=True)
class CameraKeys:
    """``robot/<name>/camera/...``."""

    robot: str

    def __post_init__(self) -> None:
        check_robot(self.robot)

    @property
    def capture(self) -> str:
        return f"robot/{self.robot}/camera/capture"

    @property
    def alive(self) -> str:
        return f"robot/{self.robot}/camera/alive"


Intrinsics = CameraIntrinsics
"""OpenCV pinhole intrinsics (pixels; first pixel centre at (0, 0)), validated."""


def intrinsics_dict(intr: CameraIntrinsics) -> dict[str, float]:
    """The attachment's fields of `intr`."""
    return {"width": intr.width, "height": intr.height, "fx": intr.fx, "fy": intr.fy,
            "cx": intr.cx, "cy": intr.cy}
