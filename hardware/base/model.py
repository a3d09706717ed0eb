"""The base models the driver knows (pioneer.toml): per ARCOS subclass the
DistConvFactor, the speed limits and the wheel geometry, and the pose EKF's motion
noise. SI units except `dist_conv` (mm per XPOS unit) and `diff_conv` (rad/s per mm/s)."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from .errors import SpeedOutOfRange
from .noise import NOISE_FILE, MotionNoise

DEFAULT_SUBCLASS = "p3dx"


@dataclass(frozen=True)
class BaseModel:
    subclass: str
    dist_conv: float
    max_speed: float  # m/s
    max_turn_rate: float  # rad/s
    diff_conv: float
    noise: MotionNoise

    def check_speed(self, v: float, w: float) -> None:
        """SpeedOutOfRange (naming the value and the limit) unless |v|, |w| are within."""
        if not (math.isfinite(v) and math.isfinite(w)):
            raise SpeedOutOfRange(f"speeds must be finite, got v={v} w={w}")
        if abs(v) > self.max_speed:
            raise SpeedOutOfRange(
                f"v = {v:g} m/s is outside the {self.subclass}'s ±{self.max_speed:g} m/s"
            )
        if abs(w) > self.max_turn_rate:
            raise SpeedOutOfRange(
                f"w = {w:g} rad/s is outside the {self.subclass}'s ±{self.max_turn_rate:g} rad/s"
            )

    def clamp(self, v: float, w: float) -> tuple[float, float]:
        return (
            max(-self.max_speed, min(self.max_speed, v)),
            max(-self.max_turn_rate, min(self.max_turn_rate, w)),
        )


def known_subclasses(path: str | Path | None = None) -> tuple[str, ...]:
    with open(path or NOISE_FILE, "rb") as f:
        return tuple(tomllib.load(f))


def load_model(subclass: str = DEFAULT_SUBCLASS, path: str | Path | None = None) -> BaseModel:
    """The model for an ARCOS `subclass` (case-insensitive); ValueError names an unknown
    one. Subclasses without their own noise table use the p3dx's."""
    with open(path or NOISE_FILE, "rb") as f:
        data = tomllib.load(f)
    key = subclass.lower()
    if key not in data:
        raise ValueError(f"unknown base subclass {subclass!r}; known: {', '.join(data)}")
    entry = data[key]
    noise = entry.get("noise") or data[DEFAULT_SUBCLASS]["noise"]
    return BaseModel(
        key,
        float(entry["dist_conv"]),
        float(entry["max_speed"]),
        float(entry["max_turn_rate"]),
        float(entry["diff_conv"]),
        MotionNoise.from_mapping(noise),
    )
