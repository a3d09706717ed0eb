"""The one place where grasp's entry points (``python -m grasp``, ``python -m grasp.bench``)
reach the arm: the Katana's F3 term from ``hardware.katana.reach``, imported lazily.

The planner itself never imports a higher layer; it takes any :class:`grasp.reach.ReachTerm`.
"""

from __future__ import annotations

from grasp.reach import ReachTerm


def katana_reach(arm_base: tuple[float, float, float, float]) -> ReachTerm:
    """F3 for a Katana whose base frame is at (x, y, z) m turned by yaw rad in the cloud frame."""
    from hardware.katana.reach import KatanaReach, base_pose

    return KatanaReach(base_pose(*arm_base))
