"""Pure frame arithmetic of the pick: where the arm's base frame is in `map`, tool poses
for approach / lift / place, and orbit views the 5-DOF Katana can actually fly.

Frames (REP-105): `map`; `base_link` (the mobile base, pose (x, y, θ) in map); the arm's
base frame `B` (docs/API.md: on the joint-1 axis at the shoulder height); the tool frame
`T` (METHOD.md §5 grasp frame: x closing, z approach); the camera frame `C` (OpenCV: z
forward, x right, y down) with `tool_from_camera` from the hand-eye calibration. Poses
are 4×4 homogeneous transforms `a_from_b`; lengths in m, angles in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hardware.katana.kinematics import (
    approach_plane_normal,
    forward,
    inverse,
    inverse_batch,
    mount_pose,
)
from hardware.katana.model import ArmModel

F = NDArray[np.float64]


def se2(x: float, y: float, theta: float) -> F:
    """4×4 of a planar pose (m, rad) about z."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def xyz_yaw(values: ArrayLike) -> F:
    """4×4 of (x, y, z, yaw) m, rad."""
    x, y, z, yaw = (float(v) for v in values)
    t = se2(x, y, yaw)
    t[2, 3] = z
    return t


def map_from_arm(base_pose: ArrayLike, base_from_plate: F, model: ArmModel) -> F:
    """The arm's base frame B in map, for the base at (x, y, θ) in map and the arm's
    mounting plate at `base_from_plate` in base_link."""
    x, y, theta = (float(v) for v in base_pose)
    return se2(x, y, theta) @ base_from_plate @ mount_pose(model)


def backed_off(pose: F, distance: float) -> F:
    """`pose` moved back along its own approach axis (z) by `distance` m."""
    out = np.array(pose, dtype=np.float64)
    out[:3, 3] -= distance * out[:3, 2]
    return out


def raised(pose: F, height: float) -> F:
    """`pose` moved up (+z of its parent frame) by `height` m."""
    out = np.array(pose, dtype=np.float64)
    out[2, 3] += height
    return out


def solve(tool_in_map: F, arm_in_map: F, model: ArmModel, q_current: ArrayLike | None = None
          ) -> F | None:
    """Joints (5, rad) putting the tool at `tool_in_map`, or None (out of reach, against
    the 5-DOF constraint, outside the joint limits)."""
    return inverse(np.linalg.inv(arm_in_map) @ tool_in_map, q_current, model)


def placed(grasp_in_map: F, object_at: ArrayLike, place_at: ArrayLike) -> F:
    """The tool pose that sets the object held with `grasp_in_map` (object reference at
    `object_at`) down with its reference at `place_at` (pure translation, m)."""
    out = np.array(grasp_in_map, dtype=np.float64)
    out[:3, 3] += np.asarray(place_at, dtype=np.float64) - np.asarray(object_at, dtype=np.float64)
    return out


@dataclass(frozen=True)
class View:
    """An orbit view the arm can fly: joints (rad) and the camera pose it gives (map)."""

    joints: tuple[float, ...]
    camera_in_map: F


def _projected_tool(tool: F) -> F | None:
    """The closest tool pose that satisfies the 5-DOF constraint (approach in the vertical
    plane through the base axis and the tool point, base frame), keeping the position."""
    n = approach_plane_normal(tool[:3, 3])
    if not np.isfinite(n).all():
        return None
    z = tool[:3, 2] - (tool[:3, 2] @ n) * n
    if np.linalg.norm(z) < 1e-6:
        return None
    z /= np.linalg.norm(z)
    x = tool[:3, 0] - (tool[:3, 0] @ z) * z
    if np.linalg.norm(x) < 1e-6:
        return None
    x /= np.linalg.norm(x)
    out = np.eye(4)
    out[:3, 0], out[:3, 1], out[:3, 2], out[:3, 3] = x, np.cross(z, x), z, tool[:3, 3]
    return out


def flyable_views(cameras_in_map: F, target: ArrayLike, arm_in_map: F, tool_from_camera: F,
                  model: ArmModel, max_off_axis: float = math.radians(12.0)) -> list[View]:
    """Of the wanted camera poses (N×4×4, map), those the arm can take: each tool pose is
    projected onto the 5-DOF constraint and solved; a view is kept when the camera it
    really gives (forward kinematics) still looks within `max_off_axis` rad of `target`."""
    target = np.asarray(target, dtype=np.float64)
    arm_from_map = np.linalg.inv(arm_in_map)
    camera_from_tool = np.linalg.inv(tool_from_camera)
    wanted = [_projected_tool(arm_from_map @ c @ camera_from_tool) for c in cameras_in_map]
    idx = [i for i, t in enumerate(wanted) if t is not None]
    if not idx:
        return []
    q, ok = inverse_batch(np.stack([wanted[i] for i in idx]), None, model)
    views = []
    for row, good in zip(q, ok, strict=True):
        if not good:
            continue
        cam = arm_in_map @ forward(row, model) @ tool_from_camera
        look = target - cam[:3, 3]
        cos = float(look @ cam[:3, 2]) / max(float(np.linalg.norm(look)), 1e-9)
        if math.acos(min(max(cos, -1.0), 1.0)) <= max_off_axis:
            views.append(View(tuple(float(v) for v in row), cam))
    return views


def camera_pose(joints: ArrayLike, arm_in_map: F, tool_from_camera: F, model: ArmModel) -> F:
    """The camera in map for arm joints (rad): what the images are tagged with."""
    return arm_in_map @ forward(np.asarray(joints, dtype=np.float64), model) @ tool_from_camera


def same_grasp(a: F, b: F, distance: float = 0.01, angle: float = math.radians(15.0)) -> bool:
    """Whether two grasp poses are the same grasp (origins within `distance` m, approach
    axes within `angle` rad): used to exclude a grasp that failed from re-planning."""
    a, b = np.asarray(a), np.asarray(b)
    if np.linalg.norm(a[:3, 3] - b[:3, 3]) > distance:
        return False
    return float(a[:3, 2] @ b[:3, 2]) >= math.cos(angle)
