"""The emulator's own encoder model of the Katana 6M180: per motor the encoder geometry
(ticks per revolution, the encoder value and KNI angle at the calibration stop, the angle
range, the direction) and the mapping ticks ↔ angle (docs/katana.md, "Emulator").

``kni = angle_offset − (enc − encoder_offset) · 2π / (ticks_per_rev · direction)`` (rad);
the mechanical stops are the encoder offset and ``encoder_offset − direction ·
trunc(ticks_per_rev · range / 2π)``. ROS angles: KNI − π for motors 1, 3, 4, 5, wrapped
to [−π, π)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .constants import NUM_MOTORS, VELOCITY_LIMIT


@dataclass(frozen=True)
class JointSpec:
    """One motor. Encoders in ticks, angles in degrees as the KNI configuration lists them."""

    name: str
    ticks_per_rev: int
    encoder_offset: int  # the encoder value at the calibration stop
    angle_offset_deg: float  # the KNI angle at the calibration stop
    angle_range_deg: float  # signed: from the calibration stop to the other stop
    direction: int  # +1 ("DIR_POSITIVE"), −1
    park: int  # where the motor goes after calibration (ticks)
    ros_shift: bool  # the ROS angle is the KNI angle − π

    @property
    def other_stop(self) -> int:
        """The encoder value of the mechanical stop opposite the calibration stop."""
        return self.encoder_offset - self.direction * int(
            self.ticks_per_rev * self.angle_range_deg / 360.0
        )

    @property
    def encoder_min(self) -> int:
        return min(self.encoder_offset, self.other_stop)

    @property
    def encoder_max(self) -> int:
        return max(self.encoder_offset, self.other_stop)

    def kni_angle(self, enc: float) -> float:
        """The KNI angle (rad) of encoder value `enc` (ticks)."""
        step = 2 * math.pi / (self.ticks_per_rev * self.direction)
        return math.radians(self.angle_offset_deg) - (enc - self.encoder_offset) * step

    def encoder(self, kni: float) -> float:
        """The encoder value (ticks, unrounded) of KNI angle `kni` (rad)."""
        per_rad = self.ticks_per_rev * self.direction / (2 * math.pi)
        return self.encoder_offset + (math.radians(self.angle_offset_deg) - kni) * per_rad

    def ros_angle(self, enc: float) -> float:
        """The ROS (katana_description) angle (rad) of encoder value `enc`."""
        a = self.kni_angle(enc)
        if not self.ros_shift:
            return a
        return (a - math.pi + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class ArmSpec:
    """The emulated arm: six motors (the gripper last), the firmware's speed limit (ticks
    per 10 ms) and how many trajectory segments it buffers."""

    joints: tuple[JointSpec, ...]
    velocity_limit: int = VELOCITY_LIMIT
    max_segments: int = 16
    gripper_open: int = 31000
    gripper_closed: int = -16768

    def __post_init__(self) -> None:
        if len(self.joints) != NUM_MOTORS:
            raise ValueError(f"an arm has {NUM_MOTORS} motors, got {len(self.joints)}")


KATANA_6M180 = ArmSpec(
    (
        JointSpec("base pan", 51200, 31000, 6.65, 346.7, 1, 30000, True),
        JointSpec("shoulder", 94976, -31000, 124.25, -143.0, 1, -30000, False),
        JointSpec("elbow", 81408, -31000, 52.7, 250.0, -1, -30000, True),
        JointSpec("wrist pitch", 51200, 31000, 63.5, 233.0, 1, 30000, True),
        JointSpec("wrist roll", 51200, 31000, 8.5, 344.0, 1, 30000, True),
        JointSpec("gripper", 51200, 31000, -123.2, 337.0, 1, 30000, False),
    )
)
