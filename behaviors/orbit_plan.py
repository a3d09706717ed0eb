"""Where the base stands for the orbit: stances around the known table chosen so that
together their reachable wrist views see the target from as many sides as possible
(docs/app.md "Orbit").

Why: the 5-DOF arm's wrist camera sees the target only over about ±15° of bearing from
one stance (the views `geometry.views_in_reach` finds), and three stances a few tens of
degrees apart on the robot's side of the table see two faces of a box at best: the model
then lacks the far sides a two-finger grasp closes on. A free-standing table can be
driven around: every side from which the arm still reaches is a candidate, and a greedy
set cover over the azimuths the views see picks the few that see most.

Frames: map (REP-105, z up); base poses (x, y, θ) m and rad; azimuths are the bearing of
the camera as seen from the target, rad, counter-clockwise from map x.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hardware.katana.model import ArmModel

from . import geometry as geo

AZIMUTH_BIN = math.radians(10.0)
"""Width of the azimuth bins the views are counted in (rad)."""
VIEW_SPAN = math.radians(10.0)
"""A view counts for the bins within this much azimuth of its own (rad): a surface is
seen well over a spread of bearings, not only head-on."""


BASE_CLEARANCE = 0.36
"""m from base_link to the table's footprint at an orbit stance: the disc the base's body
sweeps turning in place (0.30 m) and its stop error after the drives around the table."""


def facing_stance(target: NDArray[np.float64], bearing: float, table: object,
                  clearance: float = BASE_CLEARANCE, step: float = 0.01,
                  farthest: float = 3.0) -> tuple[float, float, float] | None:
    """The base pose nearest `target` on the ray at `bearing` (rad, map) from it whose
    base_link is `clearance` m off the footprint of `table` (behaviors.work.TableSpec:
    a rectangle grown by `clearance`, corners included), facing the target; None past
    `farthest` m."""
    c, s = math.cos(bearing), math.sin(bearing)
    d = np.arange(0.0, farthest, step)
    xy = target[:2] + d[:, None] * (c, s)
    half = np.asarray(table.size, dtype=np.float64) / 2  # type: ignore[attr-defined]
    gap = np.maximum(np.abs(xy - np.asarray(table.center[:2], float)) - half, 0.0)  # type: ignore[attr-defined]
    clear = np.flatnonzero(np.linalg.norm(gap, axis=1) >= clearance)
    if not len(clear):
        return None
    x, y = xy[clear[0]]
    return (float(x), float(y), math.atan2(target[1] - y, target[0] - x))


@dataclass(frozen=True)
class OrbitStance:
    """One chosen stance (map, m and rad) and the camera azimuths its views see (rad)."""

    pose: tuple[float, float, float]
    azimuths: tuple[float, ...]


def _bins(azimuths: NDArray[np.float64]) -> set[int]:
    n = int(round(2 * math.pi / AZIMUTH_BIN))
    half = int(round(VIEW_SPAN / AZIMUTH_BIN))
    centre = np.floor(np.mod(azimuths, 2 * math.pi) / AZIMUTH_BIN).astype(int)
    return {int(b) % n for c in centre for b in range(c - half, c + half + 1)}


def plan_orbit(target: Sequence[float], start: Sequence[float], table: object,
               base_from_plate: NDArray[np.float64], tool_from_camera: NDArray[np.float64],
               model: ArmModel, distance: tuple[float, float], floor: float,
               home: Sequence[float], max_stances: int = 4,
               progress: Callable[[float, str], None] | None = None, *,
               bearing_step: float = math.radians(15.0), max_reach: float = 0.85,
               min_gain: int = 3, steps: int = 9) -> list[OrbitStance]:
    """The stances to orbit from, in the order to drive them from `start`.

    Candidates: every `bearing_step` about the target, the nearest base pose facing it
    whose sweep clears the table (`stances.facing_stance`), if no farther than
    `max_reach` m; each one's views as `geometry.views_in_reach` finds them (same
    `distance`, `floor`, `table` and `home` as the orbit flies them). Greedy cover: the
    candidate adding the most azimuth bins (`AZIMUTH_BIN`, each view widened by
    `VIEW_SPAN`; ties: more views, then nearer the last stance) until `max_stances` or a
    gain below `min_gain` bins; then ordered as a chain from `start` (nearest next).
    Empty when no candidate sees the target (e.g. it is beyond reach from every side)."""
    target = np.asarray(target, dtype=np.float64)
    candidates: list[tuple[tuple[float, float, float], set[int], int]] = []
    bearings = np.arange(0.0, 2 * math.pi - 1e-9, bearing_step)
    for i, bearing in enumerate(bearings):
        if progress is not None:
            progress(i / len(bearings), f"stance candidate {i + 1}/{len(bearings)}")
        pose = facing_stance(target, float(bearing), table)
        if pose is None or math.hypot(pose[0] - target[0], pose[1] - target[1]) > max_reach:
            continue
        arm = geo.map_from_arm(pose, base_from_plate, model)
        views = geo.views_in_reach(target, arm, tool_from_camera, model, 40, distance,
                                   floor=floor, table=table, path_from=home, steps=steps)
        if not views:
            continue
        eyes = np.array([v.camera_in_map[:3, 3] for v in views]) - target
        candidates.append((pose, _bins(np.arctan2(eyes[:, 1], eyes[:, 0])), len(views)))
    chosen: list[tuple[tuple[float, float, float], set[int], int]] = []
    covered: set[int] = set()
    last = tuple(float(v) for v in start[:2])
    while candidates and len(chosen) < max_stances:
        best = max(candidates, key=lambda c: (len(c[1] - covered), c[2],
                                              -math.dist(c[0][:2], last)))
        if chosen and len(best[1] - covered) < min_gain:
            break
        chosen.append(best)
        candidates.remove(best)
        covered |= best[1]
        last = best[0][:2]
    order: list[tuple[tuple[float, float, float], set[int], int]] = []
    here = tuple(float(v) for v in start[:2])
    while chosen:
        nxt = min(chosen, key=lambda c: math.dist(c[0][:2], here))
        chosen.remove(nxt)
        order.append(nxt)
        here = nxt[0][:2]
    return [OrbitStance(pose, tuple(sorted((b + 0.5) * AZIMUTH_BIN for b in bins)))
            for pose, bins, _ in order]
