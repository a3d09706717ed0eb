"""Key expressions and the capture reply's attachment (docs/app.md "Wrist camera")."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CameraKeys:
    """``robot/<name>/camera/...``."""

    robot: str

    def __post_init__(self) -> None:
        if not self.robot or any(c in self.robot for c in "/*$?#"):
            raise ValueError(f"robot name {self.robot!r} must be one non-empty key chunk")

    @property
    def capture(self) -> str:
        return f"robot/{self.robot}/camera/capture"

    @property
    def alive(self) -> str:
        return f"robot/{self.robot}/camera/alive"


@dataclass(frozen=True)
class Intrinsics:
    """OpenCV pinhole intrinsics (pixels; first pixel centre at (0, 0))."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def as_dict(self) -> dict[str, float]:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
                "cx": self.cx, "cy": self.cy}
