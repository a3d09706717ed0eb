"""The long computations of the pick, as module-level functions that a worker process
(behaviors.pending.ProcessJob) runs, so the tick thread never waits for them. Arguments
and results are plain arrays and tuples (picklable). Frames: map (m, rad)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .pending import Failed, Progress


@dataclass(frozen=True, eq=False)
class PlannedGrasp:
    """A grasp to execute: tool pose in map (docs/method.md §5), opening width (m), score F,
    and the arm joints (rad) that reach it from the planned stance."""

    pose: np.ndarray
    width: float
    score: float
    joints: tuple[float, ...]

    def summary(self) -> dict:
        return {"position": [round(float(v), 4) for v in self.pose[:3, 3]],
                "approach": [round(float(v), 3) for v in self.pose[:3, 2]],
                "width": round(self.width, 4), "F": round(self.score, 3)}


def build_cloud(images: Sequence[np.ndarray], names: Sequence[str], intrinsics: Any,
                poses: np.ndarray, roi_centre: Sequence[float], roi_radius: float,
                min_sectors: int, say: Progress) -> tuple[np.ndarray, np.ndarray]:
    """Orbit images with their camera poses (map) and intrinsics
    (perception.geometry.CameraIntrinsics) → the object's oriented cloud (points, normals
    in map). Failed("model_failed", reason) when the images cannot give one."""
    from perception.cloud import Roi
    from perception.pipeline import PipelineOptions, build_model
    from perception.sfm import ReconstructionError

    steps = iter(np.linspace(0.05, 0.95, 12))

    def progress(message: str) -> None:
        say(float(next(steps, 0.95)), message)

    say(0.0, f"reconstructing from {len(images)} views")
    try:
        result = build_model(list(images), list(names), intrinsics, np.asarray(poses),
                             Roi(tuple(float(v) for v in roi_centre), float(roi_radius)),
                             PipelineOptions(min_sectors=min_sectors), progress=progress)
    except ReconstructionError as exc:
        raise Failed("model_failed", str(exc)) from None
    say(1.0, f"model of {len(result.cloud)} oriented points")
    return np.array(result.cloud.points), np.array(result.cloud.normals)


@dataclass(frozen=True, eq=False)
class StanceSpec:
    """Where the base will stand and how well it will know it: η = (x, y, θ) in map,
    the arm's base frame in base_link (4×4), the base covariance the EKF predicts at η
    and the model's position covariance (3×3 each, map)."""

    eta: tuple[float, float, float]
    base_from_arm: np.ndarray
    base_covariance: np.ndarray
    model_covariance: np.ndarray


def plan_grasps(points: np.ndarray, normals: np.ndarray, table: float | None,
                arm_in_map: np.ndarray, excluded: Sequence[np.ndarray], top: int,
                approach: float, lift: float, stance: StanceSpec | None,
                say: Progress) -> list[PlannedGrasp]:
    """Ranked grasps on the cloud (map) that the arm reaches from `arm_in_map` together
    with their pre-grasp (`approach` m back along the approach) and lift (`lift` m up)
    poses, without those `same_grasp` as an excluded pose. F3: with a `stance`, the full
    term (docs/f3.md: the joint correction the base's and the model's predicted errors
    call for, `KatanaReach.at_stance`); without, the reach alone (a fixed base).
    Failed("no_grasp", the planner's reason) when none is left."""
    from grasp import OrientedCloud, plan
    from grasp.cloud import CloudError
    from grasp.uncertainty import Stance
    from hardware.katana.reach import KatanaReach

    from .geometry import same_grasp

    say(0.05, f"planning on {len(points)} oriented points")
    try:
        cloud = OrientedCloud(np.asarray(points, float), np.asarray(normals, float))
        if stance is None:
            reach = KatanaReach(np.asarray(arm_in_map, float))
        else:
            reach = KatanaReach.at_stance(Stance(np.asarray(stance.eta, float),
                                                 stance.base_from_arm, stance.base_covariance,
                                                 stance.model_covariance))
        result = plan(cloud, table=table, reach=reach, top=4 * top + len(excluded))
    except (CloudError, ValueError) as exc:
        raise Failed("no_grasp", f"the model cannot be planned on: {exc}") from None
    grasps = [g for g in result.grasps if not any(same_grasp(g.pose, e) for e in excluded)]
    if not grasps:
        reason = result.reason or (f"every feasible grasp ({len(result.grasps)}) already "
                                   "failed" if result.grasps else "no feasible grasp")
        raise Failed("no_grasp", reason)
    from .geometry import backed_off, raised

    poses = np.stack([g.pose for g in grasps])
    q, ok = reach.solve(poses)
    for extra in ([backed_off(p, approach) for p in poses], [raised(p, lift) for p in poses]):
        ok &= reach.solve(np.stack(extra))[1]
    out = [PlannedGrasp(np.array(g.pose), float(g.width), float(g.score),
                        tuple(float(v) for v in row))
           for g, row, good in zip(grasps, q, ok, strict=True) if good]
    if not out:
        raise Failed("no_grasp", "no planned grasp is reachable by the arm together with its "
                     "pre-grasp and lift poses")
    say(1.0, f"{len(out)} grasps, best F = {out[0].score:.2f}")
    return out


@dataclass(frozen=True, eq=False)
class TableSpec:
    """The table in map the robot knows of: top centre (x, y, z) m and size (sx, sy) m
    along map x and y."""

    center: tuple[float, float, float]
    size: tuple[float, float]


def drive_clear(start: Sequence[float], goal: Sequence[float], table: TableSpec,
                radius: float = 0.30, step: float = 0.01) -> bool:
    """Whether the base driving straight from `start` to `goal` ((x, y, θ) map) keeps
    base_link at least `radius` m (the disc its body sweeps turning in place) from the
    table's footprint."""
    a, b = np.asarray(start, float)[:2], np.asarray(goal, float)[:2]
    n = max(2, int(np.linalg.norm(b - a) / step) + 1)
    pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    half = np.asarray(table.size, float) / 2
    out = np.maximum(np.abs(pts - np.asarray(table.center[:2], float)) - half, 0.0)
    return bool(np.all(np.linalg.norm(out, axis=1) >= radius))


def drive_route(start: Sequence[float], goal: Sequence[float], table: TableSpec | None,
                radius: float = 0.30, margin: float = 0.08) -> list[tuple[float, float, float]]:
    """The poses (map) the base drives to in turn, in straight lines, to reach `goal`
    from `start` around the table: the goal alone when the line is clear
    (`drive_clear`), else via the corner of the table's footprint grown by `radius` +
    `margin` that clears both legs (the goal alone when none does)."""
    goal = tuple(float(v) for v in goal)
    if table is None or drive_clear(start, goal, table, radius):
        return [goal]  # type: ignore[list-item]
    cx, cy = table.center[0], table.center[1]
    hx, hy = table.size[0] / 2 + radius + margin, table.size[1] / 2 + radius + margin
    corners = [(cx + sx * hx, cy + sy * hy) for sx in (-1, 1) for sy in (-1, 1)]
    corners.sort(key=lambda c: math.dist(c, start[:2]) + math.dist(c, goal[:2]))
    for c in corners:
        via = (c[0], c[1], math.atan2(goal[1] - c[1], goal[0] - c[0]))
        if drive_clear(start, via, table, radius) and drive_clear(via, goal, table, radius):
            return [via, goal]  # type: ignore[list-item]
    return [goal]  # type: ignore[list-item]


def plan_with_stance(points: np.ndarray, normals: np.ndarray, table: TableSpec,
                     start: tuple[float, float, float], start_covariance: np.ndarray,
                     base_from_arm: np.ndarray, target: Sequence[float],
                     model_covariance: np.ndarray, excluded: Sequence[np.ndarray], top: int,
                     approach: float, lift: float, say: Progress
                     ) -> tuple[tuple[float, float, float], list[PlannedGrasp]]:
    """Where the base stops and the grasps from there (docs/f3.md §2): an arm-free plan
    gives the grasp pool; `grasp.stance` scores every stop pose around the table (base
    disc clear of it, arm within reach) with F3 under the covariance the EKF predicts
    there after the drive from `start`; the best η is planned again with the full F3 at
    that stance. Failed("no_grasp", reason) when no stop pose works."""
    from grasp import OrientedCloud, plan
    from grasp.cloud import CloudError
    from grasp.stance import BaseGeometry, TableTop, pool_from_grasps, prepare_stances
    from hardware.base.ekf import predict_covariance
    from hardware.katana.reach import KatanaStanceReach

    say(0.05, "grasp pool (no arm)")
    try:
        cloud = OrientedCloud(np.asarray(points, float), np.asarray(normals, float))
        pool = plan(cloud, table=float(table.center[2]), top=200)
    except (CloudError, ValueError) as exc:
        raise Failed("no_grasp", f"the model cannot be planned on: {exc}") from None
    if not pool.grasps:
        raise Failed("no_grasp", pool.reason or "no grasp on the model")
    top_of_table = TableTop((table.center[0], table.center[1]), tuple(table.size), 0.0,
                            float(table.center[2]))
    say(0.4, f"stop poses around the table for {len(pool.grasps)} grasps")
    search = prepare_stances(*pool_from_grasps(pool.grasps), top_of_table,
                             np.asarray(target, float)[:2], KatanaStanceReach(table=top_of_table),
                             BaseGeometry(base_from_arm=np.asarray(base_from_arm, float)),
                             model_covariance)
    p0 = np.asarray(start_covariance, float)
    choice = search.choose(np.asarray(start, float),
                           lambda s, eta: predict_covariance(p0, s, eta), runner_ups=8)
    if choice.best is None:
        raise Failed("no_grasp", choice.reason or "no stop pose reaches a grasp")
    # the base drives there in a straight line: the first option whose line keeps the
    # base's disc off the table (its legs, the arm's column at its edge) — else the best
    option = next((o for o in (choice.best, *choice.runner_ups)
                   if drive_clear(start, o.stance.eta, table)), choice.best)
    eta = tuple(float(v) for v in option.stance.eta)
    say(0.7, f"stop at ({eta[0]:.2f}, {eta[1]:.2f}, {eta[2]:.2f}); planning there")
    spec = StanceSpec(eta, np.asarray(base_from_arm, float),
                      option.stance.base_covariance, np.asarray(model_covariance, float))
    from behaviors.geometry import se2

    grasps = plan_grasps(points, normals, float(table.center[2]),
                         se2(*eta) @ np.asarray(base_from_arm, float), excluded, top,
                         approach, lift, spec, say)
    return eta, grasps


def reobserve_correction(images: Sequence[np.ndarray], intrinsics: Any, poses: np.ndarray,
                         points: np.ndarray, normals: np.ndarray, table_z: float,
                         centre: Sequence[float], radius: float, say: Progress
                         ) -> tuple[np.ndarray | None, str, tuple[float, ...] | None]:
    """Wrist views taken after the drive (BGR images, camera poses in the map as the robot
    believes it now) → (T, line, seen): the fit T (4×4, observed → model) of their partial
    cloud to the model (docs/f3.md §3: perception.reobserve.partial_cloud,
    perception.register.register), a line saying it, and where the object was seen
    (PartialCloud.object_centre, map m). A grasp planned on the model is reached at
    inv(T) · G in the believed map. When `register` refuses the cloud, T is None and `seen`
    is where a second look should aim. Failed("reobserve", reason) when the views give no
    cloud."""
    from grasp import OrientedCloud
    from perception.cloud import Roi
    from perception.register import register
    from perception.reobserve import partial_cloud
    from perception.sfm import ReconstructionError

    say(0.1, f"partial cloud from {len(images)} views")
    try:
        part = partial_cloud([np.ascontiguousarray(im[..., ::-1]) for im in images], intrinsics,
                             np.asarray(poses, float),
                             Roi(tuple(float(v) for v in centre), float(radius)), float(table_z))
    except (ReconstructionError, ValueError) as exc:
        raise Failed("reobserve", f"no partial cloud: {exc}") from None
    seen = tuple(float(v) for v in np.asarray(part.object_centre, float))
    say(0.6, f"registering {len(part.cloud)} points to the model")
    reg = register(part.cloud, OrientedCloud(np.asarray(points, float),
                                             np.asarray(normals, float)))
    if not reg.ok:
        return None, f"registration refused ({reg.reason}): {reg.message}", seen
    t = np.asarray(reg.transform, float)
    yaw = math.degrees(math.atan2(t[1, 0], t[0, 0]))
    return t, (f"registered {reg.points} points: shift ({t[0, 3] * 1000:.1f}, "
               f"{t[1, 3] * 1000:.1f}) mm, turn {yaw:.2f}°"), seen
