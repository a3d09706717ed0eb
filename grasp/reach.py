"""F3, the arm's reach, as a term the planner takes from outside (docs/method.md §3, F3).

The planner knows nothing of any arm. An arm contributes through this protocol:

- ``constraint``: for a 5-DOF arm like the Katana, the approach direction must lie in the
  vertical plane V through the arm's base axis and the grasp origin. The planner then
  evaluates, for each contact voxel, exactly the rotations whose approach lies in V
  (instead of the fixed rotation steps). ``None`` for an arm without such a constraint.
- ``evaluate(poses)``: F3 for grasp poses (C×4×4, cloud frame): 0 or a finite joint-motion
  cost where the arm reaches the pose, ∞ where it does not.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class ApproachPlane:
    """The approach must lie in the plane through this axis and the grasp origin.

    ``point`` and ``direction`` (unit) give the axis in the cloud frame (m): for the Katana,
    its base (joint 1) axis.
    """

    point: Array
    direction: Array

    def normals(self, origins: Array) -> tuple[Array, NDArray[np.bool_]]:
        """Unit normals of the planes through the axis and each origin, and where defined.

        An origin on the axis itself leaves the plane undefined (any plane contains it).
        """
        offset = origins - self.point
        normal = np.cross(self.direction, offset)
        length = np.linalg.norm(normal, axis=1)
        defined = length > 1e-9
        normal[defined] /= length[defined, None]
        return normal, defined


class ReachTerm(Protocol):
    """What the planner asks of an arm (see the module docstring)."""

    @property
    def constraint(self) -> ApproachPlane | None: ...

    def evaluate(self, poses: Array) -> Array: ...


def plane_angles(
    x: Array, z0: Array, y0: Array, plane_normal: Array
) -> tuple[Array, NDArray[np.bool_]]:
    """The two rotation angles (N×2, rad) whose approach lies in the plane, per candidate.

    z(θ) = cos θ z0 + sin θ y0 lies in the plane when z(θ)·n_V = 0; the solutions are the
    directions ±(x × n_V) normalised. Where x ∥ n_V every rotation qualifies: the second
    value is False there and the caller uses all the rotation steps.
    """
    direction = np.cross(x, plane_normal)
    length = np.linalg.norm(direction, axis=1)
    specific = length > 1e-6
    direction[specific] /= length[specific, None]
    theta = np.arctan2(np.einsum("nk,nk->n", direction, y0), np.einsum("nk,nk->n", direction, z0))
    return np.stack([theta, theta + np.pi], axis=1), specific
