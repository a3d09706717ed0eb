"""F3 benchmarks: ``python -m hardware.katana.f3_bench stance|correct [--json]``.

- ``stance``: choose the base stop pose η for one object on the table from 10 drive starts
  (the EKF's predicted covariance per start and η), timing the start-dependent part.
- ``correct``: the re-correction after the drive on rendered wrist views (sim_stubs.scene)
  with known base errors of 1, 3 and 5 cm (and as many degrees): hand error before/after,
  how many planned grasps stay feasible without re-planning, refusals, seconds per step.
  ``--source views`` (default): the model registered to the RGB views themselves
  (:func:`perception.view_register.register_views`); ``--source stereo``: the partial
  cloud from the RGB views through :func:`perception.reobserve.partial_cloud` registered
  by :func:`perception.register.register`; ``--source depth``: from the rendered depth
  (the comparison). ``--pattern reachable`` (default): views the arm takes from one
  stance (:func:`reachable_views`); ``--pattern wide``: the earlier 100° pattern.

The simulated set-up (docs/f3.md §5): the map's z = 0 is the floor, the table top is at
``TABLE_HEIGHT``; the scene's world is the map lowered by it. Everything is composed here
(an entry point): the library modules stay pure.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import NDArray

from common.cli import OneLineParser, float_list
from grasp.uncertainty import Stance, planar_pose, rotation_angle

F = NDArray[np.float64]
TABLE_HEIGHT = 0.35
"""m, the simulated table top above the floor (map z = 0)."""
OBJECT_AT = (0.0, 0.28)
"""(x, y) m of the object on the scene's 0.8 m table, 0.12 m from its +y edge; the box's
long side runs along the edge, so the arm reaches it from that edge with tilted
approaches (straight down is beyond the Katana's reach from a base at the table)."""
START_COVARIANCE = np.diag([0.01**2, 0.01**2, math.radians(1.0) ** 2])
"""The base's covariance at the drive start (1 cm, 1°)."""
MODEL_COVARIANCE = np.eye(3) * 0.002**2
"""The model's position error in map (2 mm per axis)."""
PRIOR_COVARIANCE = np.diag([0.05**2, 0.05**2, math.radians(5.0) ** 2])
"""The base's covariance on arrival in the re-correction benchmark (5 cm, 5°)."""
ROI_RADIUS = 0.15
"""m, the region of interest around the model's centre for the re-observation: the object
plus the largest base error benchmarked (5 cm / 5° moves it by up to ≈ 8 cm)."""
FK_NOISE = (0.0005, math.radians(0.1))
"""Each wrist view's own arm error in the stereo path (1σ m, rad): the views' poses differ
from the truth by the base's common error and by this."""
SOURCES = ("views", "stereo", "depth")


def table_top():
    """The scene's 0.8 m table in map (grasp.stance.TableTop)."""
    from grasp.stance import TableTop

    return TableTop((0.0, 0.0), (0.8, 0.8), 0.0, TABLE_HEIGHT)


def predictor(p0: F = START_COVARIANCE):
    """(start, goal) → covariance at the goal from the base's EKF model (coarse steps)."""
    from hardware.base.ekf import MotionNoise, planned_poses, propagate_covariance

    noise = MotionNoise()
    return lambda start, goal: propagate_covariance(
        p0, planned_poses(start, goal, 0.1, math.radians(10.0)), noise
    )


def _scene_objects(name: str):
    from grasp.cloud import OrientedCloud
    from sim_stubs.objects import ObjectMesh, builtin_object

    mesh = builtin_object(name)
    shift = np.array([OBJECT_AT[0], OBJECT_AT[1], 0.0])
    moved = ObjectMesh(mesh.name, mesh.vertices + shift, mesh.faces, mesh.uv)
    truth = moved.surface(20000, 0)
    model = OrientedCloud(truth.points + [0.0, 0.0, TABLE_HEIGHT], truth.normals)
    return moved, model


def home_stance() -> Stance:
    """The base's nominal stop pose facing the table's +y edge, in front of the object."""
    from grasp.stance import BaseGeometry

    geometry = BaseGeometry()
    y = 0.4 + geometry.radius + geometry.clearance
    return Stance(np.array([OBJECT_AT[0], y, -math.pi / 2]), geometry.base_from_arm)


def wrist_views(
    stance: Stance,
    target: F,
    count: int = 4,
    distance: float = 0.22,
    elevation: float = math.radians(40.0),
    spread: float = math.radians(100.0),
) -> F:
    """``count`` camera poses (world_from_camera, OpenCV axes, map) looking at ``target``
    from the arm's side, planned in the arm's frame at ``stance.eta`` (the estimate)."""
    from perception.geometry import look_at

    arm = stance.map_from_arm[:3, 3]
    toward = math.atan2(arm[1] - target[1], arm[0] - target[0])
    az = toward + np.linspace(-spread / 2, spread / 2, count)
    eye = target + distance * np.column_stack(
        [
            np.cos(elevation) * np.cos(az),
            np.cos(elevation) * np.sin(az),
            np.full(count, np.sin(elevation)),
        ]
    )
    return look_at(eye, target)


REACH_AZIMUTH = math.radians(30.0)
"""rad: from one stance the 5-DOF Katana's wrist camera sees the object only within about
±30° of the object's bearing from the arm (docs/f3.md §7)."""
REACH_ELEVATION = (math.radians(25.0), math.radians(50.0))
"""rad: the elevations of the reachable views (the Correct stage takes those nearest 40°
within 10°)."""
REACH_DISTANCE = (0.16, 0.28)
"""m: camera to the aimed point (the Correct stage's 0.22 ± 0.06 m)."""
REACH_OFF_AXIS = math.radians(20.0)
"""rad: how far the aimed point may lie off a reachable view's optical axis."""
PATTERNS = ("reachable", "wide")


def reachable_views(
    stance: Stance,
    target: F,
    count: int,
    rng: np.random.Generator,
    azimuth: float = REACH_AZIMUTH,
    elevation: tuple[float, float] = REACH_ELEVATION,
    distance: tuple[float, float] = REACH_DISTANCE,
    off_axis: float = REACH_OFF_AXIS,
) -> F:
    """``count`` camera poses (world_from_camera, OpenCV axes, map) the arm really takes
    from ``stance`` (the estimate): azimuths evenly over ±``azimuth`` rad about the bearing
    from ``target`` to the arm, each jittered by a quarter of their spacing, elevations and
    distances uniform in their ranges, and every optical axis turned off ``target`` by up
    to ``off_axis`` rad (uniform over the cone), so the target is not at the image centre."""
    from perception.geometry import look_at, rotation_about

    arm = stance.map_from_arm[:3, 3]
    toward = math.atan2(arm[1] - target[1], arm[0] - target[0])
    az = toward + np.linspace(-azimuth, azimuth, count)
    az += rng.uniform(-0.25, 0.25, count) * (2 * azimuth / max(count - 1, 1))
    el = rng.uniform(*elevation, count)
    dist = rng.uniform(*distance, count)
    eye = target + dist[:, None] * np.column_stack(
        [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    poses = look_at(eye, target)
    for pose in poses:
        tilt = off_axis * math.sqrt(rng.uniform(0.0, 1.0))
        about = rng.uniform(-math.pi, math.pi)
        axis = pose[:3, 0] * math.cos(about) + pose[:3, 1] * math.sin(about)
        pose[:3, :3] = rotation_about(axis, tilt) @ pose[:3, :3]
    return poses


def observe_stereo(
    scene,
    cams_est: F,
    eta_true: F,
    eta_est: F,
    roi_centre: F,
    fk_noise: tuple[float, float],
    rng: np.random.Generator,
):
    """Partial cloud (map as the robot believes it) from RGB views planned at ``eta_est``
    while the base truly stands at ``eta_true``; each view's believed pose also carries
    its own arm error (``fk_noise``: 1σ m, rad). Returns the PartialCloud, or the
    ReobserveError when the views cannot give one."""
    from perception.cloud import Roi
    from perception.geometry import perturb_poses
    from perception.reobserve import ReobserveError, partial_cloud

    moved = planar_pose(*eta_true) @ np.linalg.inv(planar_pose(*eta_est))
    lower = np.eye(4)
    lower[2, 3] = -TABLE_HEIGHT
    true_cams = perturb_poses(cams_est, fk_noise[0], fk_noise[1], rng)
    images = [scene.render(lower @ moved @ cam) for cam in true_cams]
    try:
        return partial_cloud(images, scene.intrinsics, cams_est,
                             Roi(tuple(float(v) for v in roi_centre), ROI_RADIUS), TABLE_HEIGHT)
    except ReobserveError as exc:
        return exc


def render_views(scene, cams_est: F, eta_true: F, eta_est: F, fk_noise: tuple[float, float],
                 rng: np.random.Generator) -> list[NDArray[np.uint8]]:
    """RGB views from the poses planned at ``eta_est`` while the base truly stands at
    ``eta_true``, each view also off by its own arm error (``fk_noise``: 1σ m, rad)."""
    from perception.geometry import perturb_poses

    moved = planar_pose(*eta_true) @ np.linalg.inv(planar_pose(*eta_est))
    lower = np.eye(4)
    lower[2, 3] = -TABLE_HEIGHT
    true_cams = perturb_poses(cams_est, fk_noise[0], fk_noise[1], rng)
    return [scene.render(lower @ moved @ cam) for cam in true_cams]


def observe(
    scene,
    cams_est: F,
    eta_true: F,
    eta_est: F,
    roi_centre: F,
    depth_noise: float,
    rng: np.random.Generator,
) -> F:
    """Partial cloud (map as the robot believes it) from views planned at ``eta_est``
    while the base truly stands at ``eta_true``."""
    from perception.register import depth_cloud

    moved = planar_pose(*eta_true) @ np.linalg.inv(planar_pose(*eta_est))
    lower = np.eye(4)
    lower[2, 3] = -TABLE_HEIGHT
    depths = []
    for cam in cams_est:
        depth = scene.render_depth(lower @ moved @ cam)
        if depth_noise > 0:
            depth = depth + rng.normal(0.0, depth_noise, depth.shape).astype(depth.dtype)
        depths.append(depth)
    k = scene.intrinsics
    return depth_cloud(depths, cams_est, k.fx, k.fy, k.cx, k.cy, roi_centre, 0.15, TABLE_HEIGHT)


def hand_error(grasp: F, eta_used: F, eta_true: F, mount: F) -> tuple[float, float]:
    """(position m, angle rad) between the hand pose commanded for ``eta_used`` and the one
    needed at ``eta_true``, both in the arm frame."""
    cmd = np.linalg.inv(planar_pose(*eta_used) @ mount) @ grasp
    need = np.linalg.inv(planar_pose(*eta_true) @ mount) @ grasp
    rel = np.linalg.inv(need) @ cmd
    angle = float(rotation_angle(rel))
    return float(np.linalg.norm(rel[:3, 3])), angle


@dataclass(frozen=True)
class Trial:
    error_m: float
    error_rad: float
    before_m: float
    before_rad: float
    after_m: float
    after_rad: float
    refused: str | None
    replan: bool
    seconds_register: float
    seconds_recheck: float
    seconds_observe: float = 0.0
    looks: int = 1


def correction_trial(
    scene,
    model,
    grasp: F,
    planned_f3: float,
    nominal: Stance,
    error: F,
    views: int,
    depth_noise: float,
    rng: np.random.Generator,
    source: str = "depth",
    spread: float = math.radians(100.0),
    view_error: tuple[float, float] = FK_NOISE,
    reaim: bool = False,
    pattern: str = "wide",
    view_rng: np.random.Generator | None = None,
) -> Trial:
    """One drive: the base stops at nominal ⊕ error while believing it is at nominal.
    ``pattern`` "wide": :func:`wrist_views` over ``spread``; "reachable":
    :func:`reachable_views` drawn with ``view_rng``."""
    from grasp.recheck import recheck_grasp
    from hardware.base.ekf import BasePoseEKF
    from hardware.katana.reach import KatanaReach
    from perception.register import ekf_measurement, fuse_base_pose, register

    eta_est = nominal.eta
    eta_true = eta_est + error
    mount = nominal.base_from_arm
    centre = model.points.mean(axis=0)
    pick = rng if view_rng is None else view_rng

    def aim(target: F) -> F:
        if pattern == "reachable":
            return reachable_views(nominal, target, views, pick)
        return wrist_views(nominal, target, views, spread=spread)

    cams = aim(centre)
    before = hand_error(grasp, eta_est, eta_true, mount)
    t_obs = time.perf_counter()
    if source == "views":
        from perception.view_register import register_views

        t0 = time.perf_counter()
        images = render_views(scene, cams, eta_true, eta_est, view_error, rng)
        reg = register_views(images, scene.intrinsics, cams, model, TABLE_HEIGHT)
        observe_s, looks = 0.0, 1
        if not reg.ok and reaim:  # a second look, aimed where the best fit put the object,
            # registered together with the first (12 views)
            seen_at = (np.linalg.inv(reg.transform) @ np.append(centre, 1.0))[:3]
            observe_s = reg.seconds
            again = aim(seen_at)
            images += render_views(scene, again, eta_true, eta_est, view_error, rng)
            cams = np.concatenate([cams, again])
            looks = 2
            t0 = time.perf_counter()
            reg = register_views(images, scene.intrinsics, cams, model, TABLE_HEIGHT)
        t1 = time.perf_counter()
    elif source == "stereo":
        seen = observe_stereo(scene, cams, eta_true, eta_est, centre, view_error, rng)
        if isinstance(seen, Exception):
            return Trial(*_err(error), *before, math.nan, math.nan, f"cloud:{seen.reason}",
                         True, 0.0, 0.0, time.perf_counter() - t_obs)
        cloud, observe_s = seen.cloud.points, seen.timing["total_s"]
        if reaim:
            first = register(cloud, model)
            if not first.ok:  # a second look, aimed where the object was seen
                again = observe_stereo(scene, aim(seen.object_centre),
                                       eta_true, eta_est, seen.object_centre, view_error, rng)
                observe_s += first.seconds
                if not isinstance(again, Exception):
                    cloud = again.cloud.points
                    observe_s += again.timing["total_s"]
    else:
        cloud = observe(scene, cams, eta_true, eta_est, centre, depth_noise, rng)
        observe_s = 0.0
    if source != "views":
        t0 = time.perf_counter()
        reg = register(cloud, model)
        t1 = time.perf_counter()
    looks = looks if source == "views" else 1
    if not reg.ok:
        return Trial(*_err(error), *before, math.nan, math.nan, reg.reason, True, t1 - t0, 0.0,
                     observe_s, looks)
    m = ekf_measurement(reg, eta_est, MODEL_COVARIANCE)
    ekf = BasePoseEKF(*fuse_base_pose(eta_est, PRIOR_COVARIANCE, m))
    corrected = Stance(ekf.mean, mount, ekf.covariance, MODEL_COVARIANCE)
    check = recheck_grasp(grasp, corrected, partial(KatanaReach.at_stance, table=table_top()),
                          planned_f3)
    t2 = time.perf_counter()
    after = hand_error(grasp, ekf.mean, eta_true, mount)
    return Trial(*_err(error), *before, *after, None, check.replan, t1 - t0, t2 - t1, observe_s,
                 looks)


def _err(error: F) -> tuple[float, float]:
    return float(np.hypot(error[0], error[1])), abs(float(error[2]))


def plan_at(model, stance: Stance):
    """The planner's best grasps for the arm at ``stance`` (F3 with its covariance)."""
    from grasp.planner import plan
    from hardware.katana.reach import KatanaReach

    return plan(model, table=TABLE_HEIGHT,
                reach=KatanaReach.at_stance(stance, table=table_top()))


def bench_correct(
    levels: Sequence[float] = (0.01, 0.03, 0.05),
    trials: int = 20,
    views: int = 4,
    obj: str = "box",
    depth_noise: float = 0.0003,
    seed: int = 0,
    source: str = "stereo",
    spread: float = math.radians(100.0),
    view_error: tuple[float, float] = FK_NOISE,
    reaim: bool = False,
    pattern: str = "reachable",
) -> list[dict]:
    """Rows of the re-correction table per base error (see the module docstring). The
    stereo source renders 640 × 480 textured views (the wrist camera), the depth source
    320 × 240 depth of the untextured scene."""
    if source not in SOURCES:
        raise ValueError(f"unknown source '{source}' (one of {', '.join(SOURCES)})")
    from perception.geometry import CameraIntrinsics
    from sim_stubs.scene import Scene, SceneConfig

    mesh, model = _scene_objects(obj)
    home = home_stance()
    # planned with the covariance the EKF predicts for the 0.73 m drive from the map origin
    nominal = Stance(
        home.eta, home.base_from_arm, predictor()(np.zeros(3), home.eta), MODEL_COVARIANCE
    )
    planned = plan_at(model, nominal)
    if not planned.grasps:
        raise RuntimeError(f"no grasp at the nominal stance: {planned.reason}")
    grasp = planned.grasps[0]
    rng = np.random.default_rng(seed)  # the base errors: the same for both sources
    noise = np.random.default_rng(seed + 1)  # depth noise, arm errors of the views
    view_rng = np.random.default_rng(seed + 2)  # the reachable views' own scatter
    if pattern not in PATTERNS:
        raise ValueError(f"unknown view pattern '{pattern}' (one of {', '.join(PATTERNS)})")
    rows = []
    stereo = source in ("stereo", "views")
    config = SceneConfig(mesh, textured=stereo, texture_size=2048, seed=seed)
    camera = CameraIntrinsics.default(640, 480) if stereo else CameraIntrinsics.default(320, 240)
    with Scene(config, camera) as scene:
        for level in levels:
            out = []
            for _ in range(trials):
                direction = rng.uniform(-math.pi, math.pi)
                yaw = math.radians(level * 100.0) * rng.choice([-1.0, 1.0])
                error = np.array([level * math.cos(direction), level * math.sin(direction), yaw])
                out.append(
                    correction_trial(
                        scene,
                        model,
                        grasp.pose,
                        grasp.f3 or 0.0,
                        nominal,
                        error,
                        views,
                        depth_noise,
                        noise,
                        source,
                        spread,
                        view_error,
                        reaim,
                        pattern,
                        view_rng,
                    )
                )
            rows.append(_summary(level, out))
    return rows


def _summary(level: float, out: list[Trial]) -> dict:
    used = [t for t in out if t.refused is None]
    good = [t for t in used if t.after_m <= 0.005 and t.after_rad <= math.radians(2.0)]

    def med(values: list[float]) -> float:
        return float(np.median(values)) if values else math.nan

    return {
        "base_error_m": level,
        "base_error_deg": level * 100.0,
        "trials": len(out),
        "refused": len(out) - len(used),
        "refused_reasons": {r: sum(t.refused == r for t in out)
                            for r in sorted({t.refused for t in out} - {None})},
        "before_mm": med([t.before_m * 1000 for t in out]),
        "before_deg": med([math.degrees(t.before_rad) for t in out]),
        "after_mm": med([t.after_m * 1000 for t in used]),
        "after_max_mm": max((t.after_m * 1000 for t in used), default=math.nan),
        "after_deg": med([math.degrees(t.after_rad) for t in used]),
        "within_5mm_2deg": len(good) / len(out),
        "within_first_look": sum(t.looks == 1 for t in good) / len(out),
        "second_looks": sum(t.looks == 2 for t in out),
        "feasible_without_replan": sum(not t.replan for t in used) / len(out),
        "observe_s": med([t.seconds_observe for t in out]),
        "register_s": med([t.seconds_register for t in out]),
        "recheck_s": med([t.seconds_recheck for t in used]),
    }


def bench_stance(starts: int = 10, obj: str = "box", seed: int = 0,
                 start_sigma: tuple[float, float] = (0.01, math.radians(1.0))) -> dict:
    from grasp.planner import plan
    from grasp.stance import pool_from_grasps, prepare_stances
    from hardware.katana.reach import F3Options, KatanaStanceReach

    _, model = _scene_objects(obj)
    t0 = time.perf_counter()
    pool = plan(model, table=TABLE_HEIGHT, top=200)
    t1 = time.perf_counter()
    table = table_top()
    search = prepare_stances(
        *pool_from_grasps(pool.grasps),
        table,
        OBJECT_AT,
        KatanaStanceReach(table=table),
        model_covariance=MODEL_COVARIANCE,
    )
    t2 = time.perf_counter()
    predict = predictor(np.diag([start_sigma[0] ** 2] * 2 + [start_sigma[1] ** 2]))
    fallback = KatanaStanceReach(options=F3Options(max_failed=0.5), table=table)
    rng = np.random.default_rng(seed)
    choices = []
    t3, c3 = time.perf_counter(), time.process_time()
    for _ in range(starts):
        angle = rng.uniform(-math.pi, math.pi)
        r = rng.uniform(1.0, 3.0)
        start = np.array([r * math.cos(angle), r * math.sin(angle), rng.uniform(-math.pi, math.pi)])
        choice = search.choose(start, predict, fallback=fallback)
        choices.append({"start": start.tolist(), **choice.to_json()})
    t4, c4 = time.perf_counter(), time.process_time()
    return {
        "object": obj,
        "pool_grasps": len(pool.grasps),
        "stop_poses": len(search.etas),
        "reachable_stop_poses": int(search.usable.any(axis=1).sum()),
        "pool_s": t1 - t0,
        "prepare_s": t2 - t1,
        "choose_10_starts_s": t4 - t3, "choose_10_starts_cpu_s": c4 - c3,
        "per_start_s": (t4 - t3) / starts,
        "found": sum(c["best"] is not None and not c["fallback"] for c in choices),
        "fallback": sum(c["fallback"] for c in choices),
        "choices": choices,
    }


def _refusals(row: dict) -> str:
    reasons = ", ".join(f"{n} {r}" for r, n in row["refused_reasons"].items())
    return f"{row['refused']}" + (f" ({reasons})" if reasons else "")


def _describe(best: dict | None, runner_ups: int) -> str:
    """One line for a chosen stop pose (η, F, F3, its predicted 1σ in mm, mm, °)."""
    if best is None:
        return "none"
    x, y, theta = best["eta"]
    sigma = np.sqrt(np.diag(best["covariance"])) * [1000.0, 1000.0, 180.0 / math.pi]
    return (f"η = ({x:.2f}, {y:.2f}, {math.degrees(theta):.0f}°) F = {best['F']:.2f} "
            f"F3 = {best['F3']:.2f} σ = {sigma[0]:.1f}/{sigma[1]:.1f}/{sigma[2]:.1f} "
            f"(mm/mm/°), {runner_ups} runner-ups")


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(
        prog="python -m hardware.katana.f3_bench", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("what", choices=("stance", "correct"))
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--trials", type=int, default=20, help="trials per base error")
    parser.add_argument("--views", type=int, default=None,
                        help="wrist views (2–6; default 6 for stereo, neighbours 20° apart, "
                             "4 for depth)")
    parser.add_argument("--levels", default=(0.01, 0.03, 0.05), type=float_list(3, "--levels"),
                        help="correct: three base errors (m; as many degrees × 100 of yaw)")
    parser.add_argument("--object", default="box")
    parser.add_argument("--source", choices=SOURCES, default="views",
                        help="correct: the model registered to the RGB views themselves "
                             "(views, perception.view_register), the partial cloud from "
                             "them (stereo, perception.reobserve) or from rendered depth "
                             "(the comparison)")
    parser.add_argument("--view-error", default=FK_NOISE, type=float_list(2, "--view-error"),
                        help="correct, stereo: each view's own arm-pose error, 1σ POSITION_M,"
                             "ANGLE_RAD (default 0.0005,0.001745)")
    parser.add_argument("--reaim", action="store_true",
                        help="correct, stereo: when the fit is refused, look once more with "
                             "the views aimed where the object was seen")
    parser.add_argument("--spread", type=float, default=100.0,
                        help="correct, --pattern wide: the wrist views' azimuth spread "
                             "(degrees)")
    parser.add_argument("--pattern", choices=PATTERNS, default="reachable",
                        help="correct: the views the arm takes from one stance (±30° azimuth, "
                             "25–50° elevation, 0.16–0.28 m, aimed point up to 20° off the "
                             "optical axis) or the wide pattern over --spread at 40°, 0.22 m")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--start-sigma", default=(0.01, math.radians(1.0)),
                        type=float_list(2, "--start-sigma"),
                        help="stance: the base's 1σ at the drive start, POSITION_M,ANGLE_RAD "
                             "(default 0.01,0.01745)")
    args = parser.parse_args(argv)
    if args.views is None:
        args.views = 4 if args.source == "depth" else 6
    if (not 2 <= args.views <= 6 or args.trials < 1 or min(args.start_sigma) < 0
            or min(args.view_error) < 0):
        print("error: --views must be 2–6, --trials ≥ 1, --start-sigma and --view-error ≥ 0",
              file=sys.stderr)
        return 2
    if args.what == "stance":
        out = bench_stance(obj=args.object, seed=args.seed, start_sigma=args.start_sigma)
        if args.json:
            print(json.dumps(out))
        else:
            print(
                f"{out['object']}: {out['pool_grasps']} pool grasps, {out['stop_poses']} stop "
                f"poses ({out['reachable_stop_poses']} reachable); pool {out['pool_s']:.3f} s, "
                f"prepare {out['prepare_s']:.3f} s, 10 starts {out['choose_10_starts_s']:.3f} s"
                f" wall / {out['choose_10_starts_cpu_s']:.3f} s CPU ({out['found']} found, "
                f"{out['fallback']} by the fallback)"
            )
            for c in out["choices"]:
                tag = " (fallback)" if c["fallback"] else ""
                print(f"  start ({c['start'][0]:+.2f}, {c['start'][1]:+.2f}): "
                      f"{_describe(c['best'], len(c['runner_ups']))}{tag}")
        return 0
    try:
        rows = bench_correct(args.levels, args.trials, args.views, args.object, seed=args.seed,
                             source=args.source, spread=math.radians(args.spread),
                             view_error=tuple(args.view_error), reaim=args.reaim,
                             pattern=args.pattern)
    except (RuntimeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(rows))
        return 0
    print(
        "| base error | trials | hand error before | after (median / max) | within 5 mm & 2° "
        "| feasible w/o re-plan | refused | cloud s | register s | re-check s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['base_error_m'] * 100:.0f} cm / {r['base_error_deg']:.0f}° | {r['trials']} | "
            f"{r['before_mm']:.1f} mm, {r['before_deg']:.1f}° | {r['after_mm']:.2f} / "
            f"{r['after_max_mm']:.2f} mm, {r['after_deg']:.2f}° | {r['within_5mm_2deg']:.0%} | "
            f"{r['feasible_without_replan']:.0%} | {_refusals(r)} | {r['observe_s']:.2f} | "
            f"{r['register_s']:.3f} | "
            f"{r['recheck_s']:.3f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
