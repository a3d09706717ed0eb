"""Pure frame arithmetic of the pick: where the arm's base frame is in `map`, tool poses
for approach / lift / place, and orbit views the 5-DOF Katana can actually fly.

Frames (REP-105): `map`; `base_link` (the mobile base, pose (x, y, θ) in map); the arm's
base frame `B` (docs/API.md: on the joint-1 axis at the shoulder height); the tool frame
`T` (docs/method.md §5 grasp frame: x closing, z approach); the camera frame `C` (OpenCV: z
forward, x right, y down) with `tool_from_camera` from the hand-eye calibration. Poses
are 4×4 homogeneous transforms `a_from_b`; lengths in m, angles in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hardware.katana.kinematics import (
    forward,
    inverse,
    mount_pose,
)
from hardware.katana.model import ArmModel

F = NDArray[np.float64]


def se2(x: float, y: float, theta: float) -> F:
    """4×4 of a planar pose (m, rad) about z."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def planar_pose(transform: F) -> tuple[float, float, float]:
    """(x, y, θ) of a planar 4×4 transform (m, rad): the inverse of `se2`."""
    t = np.asarray(transform, dtype=np.float64)
    return (float(t[0, 3]), float(t[1, 3]), math.atan2(float(t[1, 0]), float(t[0, 0])))


def remaining_fix(fit: F, here: tuple[float, float, float],
                  now: tuple[float, float, float]) -> F:
    """What is left of a fit once the base's estimate has taken it: `fit` takes the map
    as believed with the base at `here` to the model's map, so the base stands at
    fit · se2(here) in the model's map; with the estimate now at `now` the fix from the
    map as believed now to the model's map is se2(fit · se2(here)) · se2(now)⁻¹ (the
    fit itself when `now` is `here`; the identity when the estimate took all of it).
    A pose G of the model's map is inv(fix) · G in the map as believed now."""
    measured = se2(*planar_pose(np.asarray(fit, dtype=np.float64) @ se2(*here)))
    return measured @ np.linalg.inv(se2(*now))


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


def solve_line(start: F, end: F, arm_in_map: F, model: ArmModel, q_start: ArrayLike | None,
               step: float = 0.015) -> tuple[list[F], int]:
    """Joints for the tool moved from pose `start` to `end` (map, `end`'s orientation) in
    `n` waypoints at most `step` m apart, each solved on the last one's branch: (the
    joints of the waypoints up to the first without a solution, n)."""
    s, e = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    n = max(1, int(math.ceil(np.linalg.norm(e[:3, 3] - s[:3, 3]) / step)))
    q, out = q_start, []
    for k in range(1, n + 1):
        pose = e.copy()
        pose[:3, 3] = s[:3, 3] + (e[:3, 3] - s[:3, 3]) * k / n
        q = solve(pose, arm_in_map, model, q)
        if q is None:
            break
        out.append(q)
    return out, n


def placed(grasp_in_map: F, object_at: ArrayLike, place_at: ArrayLike) -> F:
    """The tool pose that sets the object held with `grasp_in_map` (object reference at
    `object_at`) down with its reference at `place_at` (pure translation, m)."""
    out = np.array(grasp_in_map, dtype=np.float64)
    out[:3, 3] += np.asarray(place_at, dtype=np.float64) - np.asarray(object_at, dtype=np.float64)
    return out


def turned_about(pose: F, point: ArrayLike, yaw: float) -> F:
    """`pose` (map) turned by `yaw` rad about the vertical line through `point` (map)."""
    p = np.asarray(point, dtype=np.float64)
    turn = se2(0.0, 0.0, yaw)
    turn[:3, 3] = p - turn[:3, :3] @ p
    return turn @ np.asarray(pose, dtype=np.float64)


@dataclass(frozen=True)
class View:
    """An orbit view the arm can fly: joints (rad) and the camera pose it gives (map)."""

    joints: tuple[float, ...]
    camera_in_map: F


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


def views_in_reach(target: ArrayLike, arm_in_map: F, tool_from_camera: F, model: ArmModel,
                   count: int, distance: tuple[float, float] = (0.12, 0.35),
                   max_off_axis: float = math.radians(8.0), steps: int = 13,
                   floor: float | None = None, clearance: float = 0.11,
                   table: object = None, link_radius: float = 0.06,
                   path_from: ArrayLike | None = None) -> list[View]:
    """Up to `count` camera views of `target` (map) that the arm really takes from where
    it stands, spread over the directions it can see the target from.

    The joint space is sampled on a grid (q1 within ±0.35 rad of the target's bearing,
    q2…q4 over their ranges in `steps` steps, four wrist rolls); forward kinematics gives
    each camera pose; those looking within `max_off_axis` rad of the target from a
    distance in `distance` m, with the hand (tool point and fingertips, `hand_points`; the
    fingertips reach 0.10 m ahead of the wrist camera) at least `clearance` m from the
    target, also along the move from `path_from` if given, and camera, tool point, elbow
    and wrist above `floor` z in map (if given; the arm in the ROS convention:
    elevations q2 and q2 + q3), are candidates; then
    with a known `table` (behaviors.work.TableSpec) no point of the upper arm, forearm or
    hand within `link_radius` m of the table's top where it is over the table, also
    along the Katana's moves from `path_from` (e.g. home) and back if given (`move_at`:
    each motor at its own speed); then
    farthest-point sampling on the viewing directions picks `count` of them, the first
    the most frontal; they are returned in a chain of short joint moves (each the one
    nearest the last, largest joint change), so the hand does not sweep across the scene."""
    from hardware.katana.kinematics import forward_batch

    target = np.asarray(target, dtype=np.float64)
    local = np.linalg.inv(arm_in_map) @ np.append(target, 1.0)
    bearing = math.atan2(local[1], local[0])
    lo, hi = np.asarray(model.joint_lower), np.asarray(model.joint_upper)
    axes = [np.linspace(bearing - 0.35, bearing + 0.35, 7)]
    axes += [np.linspace(lo[j] + 1e-3, hi[j] - 1e-3, steps) for j in (1, 2, 3)]
    axes.append(np.linspace(max(lo[4], -math.pi / 2), min(hi[4], math.pi) - 1e-3, 4))
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 5)
    grid = grid[(grid[:, 0] >= lo[0]) & (grid[:, 0] <= hi[0])]
    tools = arm_in_map @ forward_batch(grid, model)
    cams = tools @ tool_from_camera
    look = target - cams[:, :3, 3]
    dist = np.linalg.norm(look, axis=1)
    cos = np.einsum("ij,ij->i", look, cams[:, :3, 2]) / np.maximum(dist, 1e-9)
    keep = (cos >= math.cos(max_off_axis)) & (dist >= distance[0]) & (dist <= distance[1])
    keep &= _hand_distance(tools, target) >= clearance
    if path_from is not None:  # the hand stays clear of the object on the way from home
        start, idx = np.asarray(path_from, dtype=np.float64), np.flatnonzero(keep)
        for f, back, lag in PATHS:
            qs = move_at(grid[idx], start, model, f, lag) if back else move_at(
                start, grid[idx], model, f, lag)
            ts = arm_in_map @ forward_batch(qs, model)
            ok = _hand_distance(ts, target) >= clearance
            keep[idx[~ok]] = False
            idx = idx[ok]
    if floor is not None:  # camera, tool point, elbow and wrist above the floor
        links = arm_points(grid, arm_in_map, tools, model)
        keep &= (cams[:, 2, 3] > floor) & (tools[:, 2, 3] > floor) & \
            (links[:, 1, 2] > floor) & (links[:, 2, 2] > floor)
    if table is not None:  # every link point over the table clears its top
        keep &= _clear_of(table, arm_points(grid, arm_in_map, tools, model, 6), link_radius)
        keep &= _clear_of(table, hand_points(tools), HAND_MARGIN)
        if path_from is not None:  # and so do the moves from `path_from` and back
            start = np.asarray(path_from, dtype=np.float64)
            idx = np.flatnonzero(keep)
            for f, back, lag in PATHS:
                qs = move_at(grid[idx], start, model, f, lag) if back else move_at(
                    start, grid[idx], model, f, lag)
                ts = arm_in_map @ forward_batch(qs, model)
                ok = _clear_of(table, arm_points(qs, arm_in_map, ts, model, 6), link_radius)
                ok &= _clear_of(table, hand_points(ts), HAND_MARGIN)
                keep[idx[~ok]] = False
                idx = idx[ok]
    if not keep.any():
        return []
    q, cams, dirs = grid[keep], cams[keep], -look[keep] / dist[keep, None]
    front = np.array([-math.cos(bearing), -math.sin(bearing), 0.0])
    front = (arm_in_map[:3, :3] @ front)
    chosen = [int(np.argmax(dirs @ front))]
    gap = np.linalg.norm(dirs - dirs[chosen[0]], axis=1)
    while len(chosen) < min(count, len(q)):
        i = int(np.argmax(gap))
        if gap[i] < 1e-3:
            break
        chosen.append(i)
        gap = np.minimum(gap, np.linalg.norm(dirs - dirs[i], axis=1))
    order = [chosen.pop(0)]  # fly them in a chain of short joint moves
    while chosen:
        last = q[order[-1]]
        nearest = min(chosen, key=lambda i: float(np.abs(q[i] - last).max()))
        chosen.remove(nearest)
        order.append(nearest)
    return [View(tuple(float(v) for v in q[i]), cams[i]) for i in order]


HAND_REACH = 0.03  # m: the pads' far ends beyond the tool point, along the approach
HAND_BACK = 0.03  # m: the fingers' roots behind the tool point (pad_length / 2)
PALM_BACK = 0.07  # m: the palm's back face behind the tool point (+ palm_depth)
HAND_SPAN = 0.035  # m: the open fingers' outer faces from the approach axis
HAND_WIDTH = 0.015  # m: half the fingers' and palm's width (pad_width / 2, along y)
HAND_MARGIN = 0.025  # m the hand keeps above the table top


PATH_FRACTIONS = np.linspace(0.0, 1.0, 25)[1:-1]  # instants of a move that are checked
MOTOR_LAGS = (0.0, 0.05)
"""s (arm clock) between the starts of successive motors that a path is checked for: the
driver sends the five targets one after the other (motor 1 first), each an acknowledged
serial exchange (measured 5 ms on the emulator at time scale 8; 0.05 s covers a loaded
machine)."""
TABLE_REACH = 0.05
"""m the table's footprint is grown by (beyond the margin) for the hand and arm not to
pass below its top beside its edge: the base's believed pose (odometry / EKF) is off by
centimetres after the drives to the orbit stances, and the table is known in map."""
# there and back: with every motor at its own speed the way back is another polyline
PATHS = [(float(f), back, lag) for lag in MOTOR_LAGS for back in (False, True)
         for f in PATH_FRACTIONS]


def move_at(start: ArrayLike, goals: ArrayLike, model: ArmModel, fraction: float,
            lag: float = 0.0) -> F:
    """Joints (N, 5) at `fraction` of the duration of the Katana's `move` from `start` to
    `goals` (either may be one (5,) or N (N, 5) joint vectors): every motor runs at its
    own speed limit (`model.joint_velocity_limit`) and stops at its target, so the path
    is a polyline in joint space, not the straight line; motor j (0-based) starts `lag`·j
    s after motor 1 (the driver sends the targets one by one)."""
    start = np.asarray(start, dtype=np.float64)
    delta = np.asarray(goals, dtype=np.float64) - start
    v = np.asarray(model.joint_velocity_limit, dtype=np.float64)
    begin = lag * np.arange(delta.shape[-1], dtype=np.float64)
    need = np.abs(delta) / v
    duration = np.max(np.where(need > 0, begin + need, 0.0), axis=-1, keepdims=True)
    run = np.clip(fraction * duration - begin, 0.0, None)
    return start + np.sign(delta) * np.minimum(run * v, np.abs(delta))


def hand_points(tools: F) -> F:
    """(N, 13, 3) points of the hand for tool poses (N, 4, 4): the tool point, the
    corners of the open fingers (tips and roots, both faces of their width) and of the
    palm's back face (docs/method.md §6 hand: pads 0.06 m long, 0.03 m wide, outer faces
    0.035 m from the axis when open; the palm 0.04 m deep behind them)."""
    corners = [[sx, sy, z, 1.0] for z in (HAND_REACH, -HAND_BACK, -PALM_BACK)
               for sx in (-HAND_SPAN, HAND_SPAN) for sy in (-HAND_WIDTH, HAND_WIDTH)]
    local = np.array([[0.0, 0.0, 0.0, 1.0]] + corners)
    return np.einsum("nij,kj->nki", tools, local)[..., :3]


def _hand_distance(tools: F, target: F) -> NDArray[np.float64]:
    return np.linalg.norm(hand_points(tools) - target, axis=2).min(axis=1)


def arm_points(q: F, arm_in_map: F, tools: F, model: ArmModel, per_segment: int = 1) -> F:
    """Points (N, M, 3, map) along the arm for joints q (N, 5): the shoulder, the elbow,
    the wrist and the tool point, with `per_segment` - 1 more between each pair. Joint 1
    turns the arm's plane; q2 and q2 + q3 are the upper arm's and forearm's elevations
    (docs/API.md)."""
    l1, l2 = model.segment_lengths[:2]
    d = np.stack([np.cos(q[:, 0]), np.sin(q[:, 0])], 1)

    def link(length: float, elevation: F) -> F:
        return np.concatenate([length * np.cos(elevation)[:, None] * d,
                               (length * np.sin(elevation))[:, None]], 1)

    shoulder = np.zeros((len(q), 3))
    elbow = link(l1, q[:, 1])
    wrist = elbow + link(l2, q[:, 1] + q[:, 2])
    tip = (np.linalg.inv(arm_in_map)[None] @ tools)[:, :3, 3]
    joints = [shoulder, elbow, wrist, tip]
    pts = [joints[0][:, None]]
    for a, b in zip(joints, joints[1:], strict=False):
        t = np.linspace(0.0, 1.0, per_segment + 1)[1:]
        pts.append(a[:, None] + t[None, :, None] * (b - a)[:, None])
    local = np.concatenate(pts, 1)
    return local @ arm_in_map[:3, :3].T + arm_in_map[:3, 3]


def _clear_of(table: object, points: F, margin: float) -> NDArray[np.bool_]:
    """(N,) whether none of the points (N, M, 3, map) over the table (its footprint grown
    by `margin` + TABLE_REACH for the base's pose error) is less than `margin` above its
    top."""
    grow = margin + TABLE_REACH
    over = (np.abs(points[..., 0] - table.center[0]) < table.size[0] / 2 + grow) & \
        (np.abs(points[..., 1] - table.center[1]) < table.size[1] / 2 + grow)
    return ~(over & (points[..., 2] < table.center[2] + margin)).any(axis=1)
