"""What the simulated world holds and where (docs/sim.md, "World layout").

Frames: ``map`` is the world frame (REP-103/105, z up, floor z = 0). ``base_link`` is the
base's rotation centre on the floor (x forward). The arm's mounting plate sits at
:data:`ARM_MOUNT` in ``base_link`` with the same axes; the arm frame is
``SHOULDER_HEIGHT`` above the plate (:mod:`sim_stubs.world.arm`). The wrist camera is at
``tool_from_camera`` in the tool (grasp) frame, OpenCV axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from grasp.config import HandGeometry
from perception.geometry import CameraIntrinsics, rotation_about

from .objects import WorldObject, world_object

BASE_SIZE = (0.455, 0.381, 0.237)
"""Pioneer-3-DX-like base body: length, width, height of the top plate above the floor (m)."""
WHEEL_RADIUS = 0.0975
"""m."""
WHEEL_TRACK = 0.330
"""m, distance between the wheel centres."""
ARM_MOUNT = (0.10, 0.0, BASE_SIZE[2])
"""Position of the arm's mounting plate in base_link (m); same axes as base_link."""


def default_tool_from_camera() -> NDArray[np.float64]:
    """The wrist camera in the tool frame (4×4, OpenCV axes): beside the palm, 45 mm along
    −y and 70 mm behind the pad centres, looking along the approach and tilted 8° towards
    it; image x along the closing axis."""
    pose = np.eye(4)
    pose[:3, :3] = rotation_about((1.0, 0.0, 0.0), -math.radians(8.0))
    pose[:3, 3] = (0.0, -0.045, -0.070)
    return pose


@dataclass(frozen=True)
class TableSpec:
    """A table: top centre in map (m) and its extent along map x and y (m)."""

    center: tuple[float, float, float] = (1.0, 0.0, 0.40)
    size: tuple[float, float] = (0.6, 0.8)
    thickness: float = 0.03


@dataclass(frozen=True, eq=False)
class WorldConfig:
    """Everything that makes one world: the object (a name of :data:`OBJECT_NAMES` or a
    :class:`WorldObject`), the seed (object placement on the table, textures), the table,
    the base's start pose (x, y, θ in map), the hand (METHOD §6 geometry, each finger's
    force limit ``squeeze`` in N, the pads' friction µ), the wrist camera and its
    intrinsics, the physics time step (s) and the texture resolution (texels), where the
    seed may put the object (:meth:`placement`). Errors a
    real robot has: ``mount_error`` (the arm's plate off its nominal place, m and rad) and
    ``camera_error`` (the camera off its calibration), zero by default."""

    obj: str | WorldObject = "box"
    seed: int = 0
    table: TableSpec = TableSpec()
    base_start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    hand: HandGeometry = HandGeometry()
    squeeze: float = 10.0
    pad_friction: float = 0.5
    tool_from_camera: NDArray[np.float64] = field(default_factory=default_tool_from_camera)
    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics.default)
    timestep: float = 0.002
    texture_size: int = 1024
    object_margin: float = 0.15
    object_band: tuple[float, float] = (0.08, 0.22)
    object_pose: tuple[float, float, float] | None = None
    mount_error: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    camera_error: tuple[float, float, float, float, float, float] = (0.0,) * 6

    def true_mount(self) -> tuple[NDArray[np.float64], float]:
        """Where the arm's plate really is in base_link: position (m) and yaw (rad), the
        nominal :data:`ARM_MOUNT` plus ``mount_error`` (dx, dy, dz, dyaw)."""
        dx, dy, dz, dyaw = self.mount_error
        return np.array(ARM_MOUNT) + (dx, dy, dz), float(dyaw)

    def true_tool_from_camera(self) -> NDArray[np.float64]:
        """Where the wrist camera really is in the tool frame: ``tool_from_camera`` (the
        calibration the robot is told) moved by ``camera_error`` (dx, dy, dz in m, then a
        rotation vector in rad, both in the camera frame)."""
        err = np.asarray(self.camera_error, dtype=float)
        delta = np.eye(4)
        angle = float(np.linalg.norm(err[3:]))
        if angle > 0:
            delta[:3, :3] = rotation_about(err[3:], angle)
        delta[:3, 3] = err[:3]
        return np.asarray(self.tool_from_camera, dtype=float) @ delta

    def world_object(self) -> WorldObject:
        """The object, built if given by name."""
        if isinstance(self.obj, WorldObject):
            return self.obj
        return world_object(self.obj)

    def placement(self) -> tuple[float, float, float]:
        """The object's start (x, y, yaw) on the table (map, m, rad): ``object_pose`` if
        given, else drawn from the seed: ``object_band`` (m) in from the table edge that
        faces the base's start (where the short-armed robot can reach it without its arm
        column meeting the edge), along that edge anywhere but ``object_margin`` from the
        corners, any yaw."""
        if self.object_pose is not None:
            return self.object_pose
        rng = np.random.default_rng(self.seed)
        centre = np.array(self.table.center[:2], dtype=float)
        half = np.array(self.table.size, dtype=float) / 2
        towards = np.array(self.base_start[:2], dtype=float) - centre
        axis = int(np.argmax(np.abs(towards) / half))  # the edge the base looks at
        side = 1.0 if towards[axis] >= 0 else -1.0
        inward = float(rng.uniform(*self.object_band))
        along = float(rng.uniform(-1.0, 1.0)) * max(half[1 - axis] - self.object_margin, 0.0)
        point = centre.copy()
        point[axis] += side * (half[axis] - min(inward, half[axis]))
        point[1 - axis] += along
        return float(point[0]), float(point[1]), float(rng.uniform(-math.pi, math.pi))
