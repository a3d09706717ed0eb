"""After the re-correction: re-express the planned grasp for the corrected base pose and
decide whether it still holds or the planner must re-plan (docs/f3.md §3).

The planned grasp G (4×4, map) lies in the approach plane of the arm where the base was
*expected* to stop. With the base at its corrected pose the arm's frame has moved, so G is
fitted into the new approach plane (grasp.uncertainty.to_approach_plane: a small tilt on
the pads or a turn about the closing axis), re-expressed in the arm frame and scored by
the arm's reach term with the posterior covariance. Re-plan when it has no IK solution
or its F3 has grown by more than ``max_increase`` over the planned F3.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from grasp.reach import ReachTerm
from grasp.uncertainty import Stance, to_approach_plane

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Recheck:
    """``pose``: the grasp to execute (4×4, map), ``in_arm``: the same in the arm's base
    frame; ``f3`` at the corrected stance; ``replan`` with a ``reason`` when the planner
    must plan again from the corrected base pose; ``tilt`` / ``reaim`` (rad): how far the
    pose had to turn to fit the arm's plane."""

    pose: Array
    in_arm: Array
    f3: float
    replan: bool
    reason: str | None
    tilt: float
    reaim: float

    def to_json(self) -> dict:
        return {"pose": self.pose.tolist(), "in_arm": self.in_arm.tolist(), "F3": self.f3,
                "replan": self.replan, "reason": self.reason, "tilt": self.tilt,
                "reaim": self.reaim}


def recheck_grasp(grasp: ArrayLike, stance: Stance, reach_at: Callable[[Stance], ReachTerm],
                  planned_f3: float = 0.0, max_increase: float = 1.0,
                  reaim_limit: float = math.radians(15.0),
                  tilt_limit: float = math.radians(5.0)) -> Recheck:
    """Re-check the planned ``grasp`` (4×4, map) with the base at ``stance.eta`` (the
    corrected pose and its posterior covariance); ``reach_at`` builds the arm's reach term
    for a stance (e.g. hardware.katana.reach.KatanaReach.at_stance)."""
    g = np.asarray(grasp, dtype=np.float64)
    if g.shape != (4, 4) or not np.isfinite(g).all():
        raise ValueError("grasp must be a finite 4×4 pose")
    if not (math.isfinite(planned_f3) and planned_f3 >= 0 and max_increase >= 0):
        raise ValueError("planned_f3 must be finite and ≥ 0, max_increase ≥ 0")
    arm = stance.map_from_arm
    fit = to_approach_plane(np.linalg.inv(arm) @ g, reaim_limit, tilt_limit)
    in_arm, pose = fit.poses, arm @ fit.poses
    tilt, reaim = float(fit.tilt), float(fit.reaim)
    if not bool(fit.ok):
        return Recheck(pose, in_arm, math.inf, True,
                       f"the arm's approach plane moved by {math.degrees(tilt):.1f}°: the "
                       f"grasp no longer fits the 5-DOF hand", tilt, reaim)
    f3 = float(np.asarray(reach_at(stance).evaluate(pose[None]))[0])
    if not math.isfinite(f3):
        return Recheck(pose, in_arm, f3, True, "no IK solution for the grasp (or its sigma "
                       "points) from the corrected base pose", tilt, reaim)
    if f3 > planned_f3 + max_increase:
        return Recheck(pose, in_arm, f3, True, f"F3 grew from {planned_f3:.2f} to {f3:.2f} "
                       f"(more than {max_increase:.2f})", tilt, reaim)
    return Recheck(pose, in_arm, f3, False, None, tilt, reaim)
