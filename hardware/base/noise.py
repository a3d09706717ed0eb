"""The motion-noise model of the base's odometry (used by the pose EKF and the planner's
F3 term): variances of one odometry increment proportional to the distance and the turn
it covers. Pure; its packaged values live in pioneer.toml."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

NOISE_FILE = Path(__file__).with_name("pioneer.toml")


@dataclass(frozen=True)
class MotionNoise:
    """Variances of one odometry increment (dx, dy, dtheta) in the frame it starts from,
    proportional to the distance d = |(dx, dy)| (m) and the turn |dtheta| (rad) it
    covers: var(along) = along_per_m·d + along_per_rad·|dθ|, var(lateral) =
    lateral_per_m·d, var(dθ) = heading_per_m·d + heading_per_rad·|dθ|. Units m²/m,
    m²/rad, rad²/m, rad²/rad. The defaults were identified from the base emulator's drift
    (`python -m hardware.base.bench identify`; docs/base.md)."""

    along_per_m: float = 1.94e-5
    lateral_per_m: float = 0.0
    heading_per_m: float = 1.76e-5
    heading_per_rad: float = 4.13e-4
    along_per_rad: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"MotionNoise.{f.name} must be a finite number, got {v!r}")
            if v < 0:
                raise ValueError(f"MotionNoise.{f.name} must be ≥ 0, got {v}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, float]) -> MotionNoise:
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown motion-noise field(s): {', '.join(sorted(unknown))}")
        return cls(**{k: float(v) for k, v in values.items()})

    @classmethod
    def load(cls, path: str | Path | None = None, model: str = "p3dx") -> MotionNoise:
        """The `[<model>.noise]` table of a TOML file (default: the packaged pioneer.toml)."""
        with open(path or NOISE_FILE, "rb") as f:
            data = tomllib.load(f)
        try:
            return cls.from_mapping(data[model]["noise"])
        except KeyError:
            raise ValueError(f"no [{model}.noise] table in {path or NOISE_FILE}") from None

    def increment_covariance(self, delta: Sequence[float]) -> NDArray[np.float64]:
        """(3, 3) covariance of the increment `delta` in its own start frame."""
        d, turn = math.hypot(delta[0], delta[1]), abs(delta[2])
        return np.diag(
            [
                self.along_per_m * d + self.along_per_rad * turn,
                self.lateral_per_m * d,
                self.heading_per_m * d + self.heading_per_rad * turn,
            ]
        )
