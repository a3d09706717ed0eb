"""F3 for the Katana: the grasp planner's reach term (grasp.reach.ReachTerm) from its IK.

Frames: poses arrive in the cloud frame C; ``cloud_from_base`` is the arm's base frame B
(KATANA.md: on the joint-1 axis at the shoulder height, z up) in C. The 5-DOF hand can only
approach within the vertical plane through the joint-1 axis and the grasp origin, which
the planner is told through ``constraint`` so that it evaluates exactly those rotations.

As in the paper's experiment (the arm on the table beside the object), F3 = 0 where the
analytic IK has a solution within the joint limits and ∞ where it has none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from grasp.reach import ApproachPlane

from .kinematics import inverse_batch
from .model import ArmModel, default_model

F = NDArray[np.float64]


def base_pose(x: float, y: float, z: float, yaw: float) -> F:
    """B in C (4×4) for the arm's base frame at (x, y, z) m, turned by ``yaw`` rad about z."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1.0]])


@dataclass(frozen=True, eq=False)
class KatanaReach:
    """Reachability of grasp poses for a Katana whose base frame is ``cloud_from_base``."""

    cloud_from_base: F
    model: ArmModel = field(default_factory=default_model)
    q_current: F | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.cloud_from_base, dtype=np.float64)
        if t.shape != (4, 4) or not np.isfinite(t).all():
            raise ValueError("cloud_from_base must be a finite 4×4 matrix")
        if not np.allclose(t[:3, :3].T @ t[:3, :3], np.eye(3), atol=1e-9):
            raise ValueError("cloud_from_base must be a rigid transform")
        object.__setattr__(self, "cloud_from_base", t)

    @property
    def constraint(self) -> ApproachPlane:
        return ApproachPlane(
            point=self.cloud_from_base[:3, 3].copy(), direction=self.cloud_from_base[:3, 2].copy()
        )

    def solve(self, poses: ArrayLike) -> tuple[F, NDArray[np.bool_]]:
        """Joint solutions (N×5, rad; NaN rows where none) for grasp poses in C."""
        base_from_cloud = np.linalg.inv(self.cloud_from_base)
        in_base = base_from_cloud @ np.asarray(poses, dtype=np.float64)
        return inverse_batch(in_base, self.q_current, self.model)

    def evaluate(self, poses: ArrayLike) -> F:
        _, ok = self.solve(poses)
        return np.where(ok, 0.0, np.inf)
