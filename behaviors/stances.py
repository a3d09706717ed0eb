"""Where the base stands to look at or reach a target on the table: pure geometry over
base poses (x, y, θ) in map (m, rad; REP-105) and the known table (behaviors.work.TableSpec)."""

from __future__ import annotations

import math

import numpy as np


def stance_around(target: np.ndarray, base_pose: tuple[float, float, float],
                  standoff: float, angle: float = 0.0, table: object = None,
                  radius: float = 0.33) -> tuple[float, float, float]:
    """The stance `standoff` m from the target, facing it, turned by `angle` rad about
    the target from the line to the base's current position (map). With a known `table`
    (behaviors.work.TableSpec) the stance moves out along that line until the base's
    disc (`radius` m, with clearance) is off the table."""
    x, y, _ = base_pose
    bearing = math.atan2(y - target[1], x - target[0]) + angle
    c, s = math.cos(bearing), math.sin(bearing)
    d = standoff
    if table is not None:
        cx, cy = table.center[0], table.center[1]
        hx, hy = table.size[0] / 2 + radius, table.size[1] / 2 + radius
        while d < standoff + 3.0 and abs(target[0] + d * c - cx) < hx and \
                abs(target[1] + d * s - cy) < hy:
            d += 0.01
    bx, by = target[0] + d * c, target[1] + d * s
    return (float(bx), float(by), math.atan2(target[1] - by, target[0] - bx))


def stance_for(target: np.ndarray, base_pose: tuple[float, float, float],
               standoff: float) -> tuple[float, float, float]:
    """Where the base stops: `standoff` m from the target on the line from the base's
    current position, facing it (map)."""
    x, y, _ = base_pose
    d = np.array([target[0] - x, target[1] - y])
    dist = float(np.linalg.norm(d))
    if dist < 1e-6:
        return base_pose
    u = d / dist
    theta = math.atan2(u[1], u[0])
    return (float(target[0] - standoff * u[0]), float(target[1] - standoff * u[1]), theta)
