"""The arm model: motors, encoder conversion, joint limits, segment lengths and gripper,
as frozen data loaded from a TOML file (`katana_6m180.toml` ships with the package).

Angles: `kni` = the KNI angle of a motor (rad); `ros` (the `q` everywhere else) = the ROS
convention of katana_description: KNI − π for motors 1, 3, 4, 5, wrapped to [−π, π).
Encoders: signed ticks. Conversion (KNI kmlFactories):
``kni = angle_offset − (enc − encoder_offset) · 2π / (ticks_per_rev · direction)``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import TargetOutOfRange

NUM_JOINTS = 5
NUM_MOTORS = 6
GRIPPER = 6  # SID of the gripper motor


def wrap_angle(a: ArrayLike) -> NDArray[np.float64]:
    """Angles wrapped to [−π, π)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class Motor:
    """One motor: encoder geometry and limits (ticks), KNI angle offset (rad)."""

    name: str
    ticks_per_rev: int
    encoder_offset: int
    angle_offset: float  # rad
    direction: int  # +1 / −1
    encoder_min: int
    encoder_max: int
    calibration_park: int
    ros_shift: bool

    @property
    def ticks_per_rad(self) -> float:
        return self.ticks_per_rev / (2 * math.pi)

    def kni_angle(self, enc: ArrayLike) -> NDArray[np.float64]:
        """KNI angle (rad) of encoder value(s) `enc` (ticks)."""
        e = np.asarray(enc, dtype=float)
        return self.angle_offset - (e - self.encoder_offset) / (self.ticks_per_rad * self.direction)

    def encoder_of_kni(self, angle: ArrayLike) -> NDArray[np.float64]:
        """Encoder value (ticks, unrounded) of KNI angle(s) `angle` (rad)."""
        a = np.asarray(angle, dtype=float)
        return self.encoder_offset + (self.angle_offset - a) * self.ticks_per_rad * self.direction

    def ros_angle(self, enc: ArrayLike) -> NDArray[np.float64]:
        """ROS angle (rad) of encoder value(s)."""
        kni = self.kni_angle(enc)
        return wrap_angle(kni - np.pi) if self.ros_shift else kni

    def encoder_of_ros(self, q: ArrayLike) -> NDArray[np.float64]:
        """Encoder value (ticks, unrounded) of ROS angle(s) `q`, taking the 2π branch that
        lies within (or nearest to) the encoder range."""
        kni = np.asarray(q, dtype=float) + (np.pi if self.ros_shift else 0.0)
        centre = 0.5 * (self.encoder_min + self.encoder_max)
        best = self.encoder_of_kni(kni)
        for k in (-1, 1):
            alt = self.encoder_of_kni(kni + 2 * np.pi * k)
            best = np.where(np.abs(alt - centre) < np.abs(best - centre), alt, best)
        return best

    def in_range(self, enc: int) -> bool:
        return self.encoder_min <= enc <= self.encoder_max


@dataclass(frozen=True)
class Gripper:
    """Gripper motor (6) encoder values and hand geometry (m)."""

    open_encoder: int
    closed_encoder: int
    max_opening: float
    pad_length: float
    pad_width: float

    def open_fraction(self, enc: float) -> float:
        """0 closed … 1 open, from the gripper encoder (linear; an approximation)."""
        span = self.open_encoder - self.closed_encoder
        return float(min(max((enc - self.closed_encoder) / span, 0.0), 1.0))


@dataclass(frozen=True)
class ArmModel:
    """The arm model. Lengths in m, limits in rad (ROS convention), encoders in ticks."""

    name: str
    motors: tuple[Motor, ...]
    joint_lower: tuple[float, ...]
    joint_upper: tuple[float, ...]
    segment_lengths: tuple[float, float, float, float]
    tool_length: float
    base_height: float
    velocity_limit: int  # ticks per 10 ms
    move_tolerance: int  # ticks
    calibration: str  # "400" | "300"
    calibration_order: tuple[int, ...]
    trajectory: str  # "H" | "G"
    max_segments: int
    gripper: Gripper

    @property
    def lower(self) -> NDArray[np.float64]:
        return np.array(self.joint_lower)

    @property
    def upper(self) -> NDArray[np.float64]:
        return np.array(self.joint_upper)

    @property
    def ticks_per_rad(self) -> NDArray[np.float64]:
        """Ticks per radian of the five arm joints."""
        return np.array([m.ticks_per_rad for m in self.motors[:NUM_JOINTS]])

    @property
    def joint_velocity_limit(self) -> NDArray[np.float64]:
        """rad/s of the five arm joints at the firmware's speed limit."""
        return self.velocity_limit * 100.0 / self.ticks_per_rad

    def joints_from_encoders(self, enc: ArrayLike) -> NDArray[np.float64]:
        """ROS joint angles (…, 5) in rad from encoder values (…, ≥5)."""
        e = np.asarray(enc, dtype=float)
        return np.stack(
            [m.ros_angle(e[..., i]) for i, m in enumerate(self.motors[:NUM_JOINTS])], axis=-1
        )

    def check_joints(self, q: ArrayLike) -> NDArray[np.float64]:
        """`q` as a float array (5,) or (N, 5); TargetOutOfRange (naming the joint) if any
        value is not finite or lies outside the joint limits."""
        a = np.asarray(q, dtype=float)
        if a.shape[-1:] != (NUM_JOINTS,):
            raise TargetOutOfRange(f"expected {NUM_JOINTS} joint angles, got shape {a.shape}")
        bad = ~np.isfinite(a) | (a < self.lower) | (a > self.upper)
        if bad.any():
            j = int(np.argwhere(bad)[0][-1])
            v = a[..., j][bad[..., j]].flat[0]
            raise TargetOutOfRange(
                f"joint {j + 1} target {v:.4f} rad outside "
                f"[{self.joint_lower[j]:.4f}, {self.joint_upper[j]:.4f}]"
            )
        return a

    def encoders_from_joints(self, q: ArrayLike) -> tuple[int, ...]:
        """Encoder targets (ticks) of ROS joint angles q (5,), range-checked in both joint
        and encoder space (TargetOutOfRange)."""
        a = self.check_joints(q)
        if a.ndim != 1:
            raise TargetOutOfRange("expected one joint vector")
        out = []
        for i, m in enumerate(self.motors[:NUM_JOINTS]):
            enc = int(round(float(m.encoder_of_ros(a[i]))))
            self.check_encoder(i + 1, enc)
            out.append(enc)
        return tuple(out)

    def check_encoder(self, sid: int, enc: int) -> int:
        m = self.motors[sid - 1]
        if not m.in_range(enc):
            raise TargetOutOfRange(
                f"motor {sid} encoder target {enc} outside [{m.encoder_min}, {m.encoder_max}]"
            )
        return enc


def _motor(t: dict) -> Motor:
    lo, hi = (int(v) for v in t["encoder_limits"])
    return Motor(
        name=str(t["name"]),
        ticks_per_rev=int(t["ticks_per_rev"]),
        encoder_offset=int(t["encoder_offset"]),
        angle_offset=math.radians(float(t["angle_offset_deg"])),
        direction=1 if int(t["direction"]) > 0 else -1,
        encoder_min=lo,
        encoder_max=hi,
        calibration_park=int(t["calibration_park"]),
        ros_shift=bool(t["ros_shift"]),
    )


def model_from_dict(d: dict) -> ArmModel:
    """An ArmModel from the parsed TOML; KeyError/ValueError name what is missing or wrong."""
    motors = tuple(_motor(t) for t in d["motor"])
    if len(motors) != NUM_MOTORS:
        raise ValueError(f"arm model needs {NUM_MOTORS} [[motor]] tables, got {len(motors)}")
    limits = [tuple(float(v) for v in t["limits"]) for t in d["motor"][:NUM_JOINTS]]
    kin, grip = d["kinematics"], d["gripper"]
    lengths = tuple(float(v) for v in kin["segment_lengths"])
    if len(lengths) != 4 or min(lengths) <= 0:
        raise ValueError("kinematics.segment_lengths needs four positive lengths (m)")
    model = ArmModel(
        name=str(d["name"]),
        motors=motors,
        joint_lower=tuple(lo for lo, _ in limits),
        joint_upper=tuple(hi for _, hi in limits),
        segment_lengths=lengths,  # type: ignore[arg-type]
        tool_length=float(kin.get("tool_length", lengths[2] + lengths[3])),
        base_height=float(d["base_height"]),
        velocity_limit=int(d["velocity_limit"]),
        move_tolerance=int(d["move_tolerance"]),
        calibration=str(d["calibration"]),
        calibration_order=tuple(int(v) for v in d["calibration_order"]),
        trajectory=str(d["trajectory"]),
        max_segments=int(d["max_segments"]),
        gripper=Gripper(
            open_encoder=int(grip["open_encoder"]),
            closed_encoder=int(grip["closed_encoder"]),
            max_opening=float(grip["max_opening"]),
            pad_length=float(grip["pad_length"]),
            pad_width=float(grip["pad_width"]),
        ),
    )
    if model.calibration not in ("300", "400"):
        raise ValueError(f"calibration must be '300' or '400', not {model.calibration!r}")
    if model.trajectory not in ("G", "H"):
        raise ValueError(f"trajectory must be 'G' or 'H', not {model.trajectory!r}")
    for i, m in enumerate(motors):
        if not m.encoder_min <= m.calibration_park <= m.encoder_max:
            raise ValueError(f"motor {i + 1} calibration_park outside its encoder limits")
    g = model.gripper
    for enc in (g.open_encoder, g.closed_encoder):
        model.check_encoder(6, enc)
    if sorted(model.calibration_order) != list(range(1, NUM_MOTORS + 1)):
        raise ValueError("calibration_order must name each motor 1…6 once")
    return model


def load_model(path: str | Path | None = None) -> ArmModel:
    """Load an arm model from a TOML file; the packaged 6M180 model when `path` is None."""
    if path is None:
        return default_model()
    with open(path, "rb") as f:
        return model_from_dict(tomllib.load(f))


@lru_cache(maxsize=1)
def default_model() -> ArmModel:
    """The packaged Katana 6M180 model."""
    text = resources.files(__package__).joinpath("katana_6m180.toml").read_text()
    return model_from_dict(tomllib.loads(text))
