"""The long computations of the pick, as module-level functions that a worker process
(behaviors.pending.ProcessJob) runs, so the tick thread never waits for them. Arguments
and results are plain arrays and tuples (picklable). Frames: map (m, rad)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from grasp.config import PlannerConfig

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


STANCE_THICKNESS = 0.003
"""m: how thick a fused surface may be and still count as covered in the model's coverage
estimate (perception.pipeline max_thickness). The orbit's stances around the table each
carry the base's drift since the start (docs/base.md "Drift": about 5 mm per metre), so
the same face seen from two stances is a few millimetres thick; the bench's single-orbit
0.5 mm would refuse every model the robot builds."""


def build_cloud(images: Sequence[np.ndarray], names: Sequence[str], intrinsics: Any,
                poses: np.ndarray, stances: Sequence[int], roi_centre: Sequence[float],
                roi_radius: float, table_z: float | None, min_sectors: int,
                record: str | None, say: Progress) -> tuple[np.ndarray, np.ndarray]:
    """Orbit images (RGB) with their camera poses (map) and intrinsics
    (perception.geometry.CameraIntrinsics) → the object's oriented cloud (points, normals
    in map). ``stances``: per image, the base stance it was taken from; the views of
    several stances are first brought into one frame (:func:`align_stances`; ``table_z``
    the table top's height in map, m, or None). With ``table_z`` the sides no view saw
    are completed below the top's edges (:func:`perception.complete.complete_by_extrusion`).
    Failed("model_failed", reason) when the images cannot give one. ``record``: a
    directory that gets the images, CAMERA.json and POSES.json first (PickSettings
    record_dir)."""
    from perception.cloud import Roi
    from perception.pipeline import PipelineOptions, build_model
    from perception.sfm import ReconstructionError

    steps = iter(np.linspace(0.05, 0.95, 12))

    def progress(message: str) -> None:
        say(float(next(steps, 0.95)), message)

    say(0.0, f"reconstructing from {len(images)} views")
    if record is not None:
        record_orbit(record, images, names, intrinsics, poses)
    poses = np.asarray(poses, float)
    if len(set(stances)) > 1:
        poses, keep = align_stances(images, names, intrinsics, poses, stances, roi_centre,
                                    roi_radius, table_z, say)
        images = [im for im, k in zip(images, keep, strict=True) if k]
        names = [n for n, k in zip(names, keep, strict=True) if k]
        poses = poses[keep]
    try:
        result = build_model(list(images), list(names), intrinsics, poses,
                             Roi(tuple(float(v) for v in roi_centre), float(roi_radius)),
                             PipelineOptions(min_sectors=1 if table_z is not None
                                             else min_sectors,
                                             max_thickness=STANCE_THICKNESS),
                             progress=progress)
    except ReconstructionError as exc:
        raise Failed("model_failed", str(exc)) from None
    points, normals = np.array(result.cloud.points), np.array(result.cloud.normals)
    if table_z is not None:
        from grasp.cloud import OrientedCloud
        from perception.complete import complete_by_extrusion, complete_by_revolution
        from perception.pipeline import sectors

        done = complete_by_extrusion(points, normals, float(table_z))
        points, normals = done.points, done.normals
        if done.added:
            say(0.97, f"completed {done.added} points below the top's unseen edges")
        # a top seen only in part or not at all (a tall can): the sides' cylinder, if they
        # are one, where neither a view nor the extrusion put a wall
        done = complete_by_revolution(points, normals, float(table_z))
        points, normals = done.points, done.normals
        if done.added:
            say(0.97, f"completed {done.added} points of the sides' unseen arc")
        # the sides rule after the completion: the far side no view saw is its job
        facing = sectors(OrientedCloud(points, normals), np.array([0.0, 0.0, 1.0]))
        if facing < min_sectors:
            raise Failed("model_failed", f"object not covered: its points face {facing} of "
                         f"8 directions (at least {min_sectors} needed), completed below "
                         "its top's unseen edges")
    say(1.0, f"model of {len(points)} oriented points")
    return points, normals


STANCE_DRIFT = (math.radians(1.5), 0.02, 0.02)
"""1σ (rad about the object, m, m) of the base's odometry error between a stance and the
ones placed before it, the prior of their alignment: the orbit corrects the base at each
stance, so a stance carries the drift of one drive around the table (the world's base
drifted 10–45 mm and up to 6° on one); fits beyond 3σ are refused (a 10° or 9 cm
"alignment" matched the wrong faces of a symmetric object)."""
VIEW_FIT_TURN, VIEW_FIT_SHIFT = 3 * STANCE_DRIFT[0], 3 * math.hypot(*STANCE_DRIFT[1:])
"""rad, m: the largest stance alignment taken from the view fit, as for the surface fit:
on the partial model of one stance it accepted 64 mm / 5.7° (patch correlation 0.92)
where the base was 20 mm / 1.9° off."""
VIEW_FIT_POINTS = 3
"""How many times the view fit's default model points a stance fit uses: a stance
across the table sees only the top of what the stances before modelled, and with the
default 600 points it saw too few of them (19-118) to be trusted."""


def view_fit_options() -> Any:
    """perception.view_register's options with :data:`VIEW_FIT_POINTS` times its model
    points (the stance fits and the re-correction)."""
    from perception.view_register import ViewRegistrationOptions

    base = ViewRegistrationOptions()
    return ViewRegistrationOptions(coarse_points=base.coarse_points * VIEW_FIT_POINTS,
                                   fine_points=base.fine_points * VIEW_FIT_POINTS)


STANCE_MIN_VIEWS = 8
"""Fewest views the aligned stances must hold for the unaligned ones to be left out."""
FIT_INFLATION = 4.0
"""How much the planar fits' covariances are widened before the EKF takes them (their
point-to-plane residuals are not independent)."""
FIX_FLOOR = (0.005, 0.005, math.radians(0.5))
"""m, m, rad: the least 1σ of a base pose measured by a fit of the object."""
STANCE_MIN_FITNESS = 0.05
"""Share of a stance's points that must lie within 4 mm of the others' after its
alignment (stances see different sides: only their common faces overlap)."""
STANCE_MAX_RMSE = 0.0012
"""m: the largest point-to-plane RMS of an accepted stance alignment (right ones gave
0.4–1.0 mm on the simulated robot's orbits, a stance turned 40° fitted to 1.4 mm)."""


def stance_cloud(images: Sequence[np.ndarray], names: Sequence[str], intrinsics: Any,
                 poses: np.ndarray, roi_centre: Sequence[float], roi_radius: float
                 ) -> tuple[np.ndarray, np.ndarray] | str:
    """One stance's own partial model (points, normals in the map as believed there): SfM
    with the believed poses and no coverage rule; a line saying why when there is none."""
    from perception.cloud import Roi
    from perception.pipeline import PipelineOptions, build_model
    from perception.sfm import ReconstructionError

    loose = PipelineOptions(min_sectors=1, min_coverage=0.0, min_object_points=100)
    roi = Roi(tuple(float(v) for v in roi_centre), float(roi_radius))
    try:
        r = build_model(list(images), list(names), intrinsics, np.asarray(poses, float), roi,
                        loose)
    except ReconstructionError as exc:
        return str(exc)
    return np.array(r.cloud.points), np.array(r.cloud.normals)


def fit_stance(images: Sequence[np.ndarray], intrinsics: Any, poses: np.ndarray,
               own: tuple[np.ndarray, np.ndarray] | None, placed: tuple[np.ndarray, np.ndarray],
               roi_centre: Sequence[float], table_z: float | None
               ) -> tuple[np.ndarray | None, str, np.ndarray | None]:
    """The planar fit (4×4, the stance's believed map → the placed stances' map) that
    brings one stance onto the stances placed before it, or None, a line saying it, and
    the fit's covariance (3×3 over θ about ``roi_centre``, x, y; rad², m²) or None.

    First :func:`planar_fit` of the stance's own points (``own``) to the placed ones
    (normals must agree; prior :data:`STANCE_DRIFT`, trusted with
    :data:`STANCE_MIN_FITNESS`, :data:`STANCE_MAX_RMSE` and within 3σ); where that is not
    trustworthy (too little common surface: stances on opposite sides of a box share only
    its top, which pins no horizontal motion) the photo-consistency of the placed model in
    the stance's own images (:func:`perception.view_register.register_views`, which the
    texture of the shared top pins; within :data:`VIEW_FIT_TURN` / :data:`VIEW_FIT_SHIFT`).
    """
    from grasp.cloud import OrientedCloud
    from perception.geometry import InputError
    from perception.view_register import MAX_VIEWS, register_views

    centre = np.asarray(roi_centre, float)
    pts, nrm = placed

    def motion(t: np.ndarray) -> tuple[float, float]:
        """(m, rad): how far the fit moves the object's centre, and its turn."""
        th, dx, dy = planar_motion(t, centre)
        return math.hypot(dx, dy), float(th)

    lines = []
    if own is not None:
        fit = planar_fit(own[0], pts, nrm, np.diag(np.square(STANCE_DRIFT)), roi_centre,
                         observed_normals=own[1])
        shift, turn = motion(fit.transform)
        if (fit.fitness >= STANCE_MIN_FITNESS and fit.rmse <= STANCE_MAX_RMSE
                and abs(turn) < 3 * STANCE_DRIFT[0] - 1e-6
                and shift <= 3 * math.hypot(*STANCE_DRIFT[1:])):
            return fit.transform, (f"aligned by its surface: {shift * 1000:.0f} mm, "
                                   f"{math.degrees(turn):.1f}° (fitness {fit.fitness:.2f}, "
                                   f"rmse {fit.rmse * 1000:.1f} mm)"), fit.covariance
        sig = np.sqrt(np.clip(np.diag(fit.covariance), 0, None))
        lines.append(f"its surface does not pin it (fitness {fit.fitness:.2f}, rmse "
                     f"{fit.rmse * 1000:.1f} mm, {shift * 1000:.0f} mm, "
                     f"{math.degrees(turn):.1f}°; 1σ {math.degrees(sig[0]):.2f}°, "
                     f"{sig[1] * 1000:.1f} × {sig[2] * 1000:.1f} mm)")
    if table_z is not None:
        try:
            reg = register_views(list(images)[:MAX_VIEWS], intrinsics,
                                 np.asarray(poses, float)[:MAX_VIEWS], OrientedCloud(pts, nrm),
                                 float(table_z), view_fit_options())
        except InputError as exc:
            lines.append(f"no view fit ({exc})")
        else:
            shift, turn = motion(reg.transform)
            # the view fit refuses ambiguous and weak fits itself (never a wrong one in
            # docs/f3.md §8's trials): its own search range bounds it
            if reg.ok and abs(turn) <= VIEW_FIT_TURN and shift <= VIEW_FIT_SHIFT:
                return np.asarray(reg.transform, float), (
                    f"aligned by its images: {shift * 1000:.0f} mm, {math.degrees(turn):.1f}° "
                    f"({reg.message})"), np.asarray(reg.covariance, float)
            lines.append(f"not aligned by its images either ({reg.reason or 'too far'}: "
                         f"{reg.message})")
    return None, "; ".join(lines) or "nothing to align it by", None


def place_stance(images: Sequence[np.ndarray], names: Sequence[str], intrinsics: Any,
                 poses: np.ndarray, placed_points: np.ndarray | None,
                 placed_normals: np.ndarray | None, roi_centre: Sequence[float],
                 roi_radius: float, table_z: float | None, say: Progress
                 ) -> tuple[np.ndarray | None, str, np.ndarray | None, np.ndarray | None,
                            np.ndarray | None]:
    """One orbit stance's views, just taken (RGB images, the poses believed there) → (T,
    line, points, normals, covariance): the fit T (4×4, believed map → the placed
    stances' map, or None) of its own partial model to the stances placed before (none:
    the first stance is the reference, T the identity), a line saying it, its own points
    and normals moved by T (None without a model of its own; with T None they stay as
    believed) and the fit's covariance (:func:`fit_stance`). The orbit moves the stance's
    poses and corrects the base's estimate by T (docs/app.md "Orbit"), so the drift does
    not pile up over the stances."""
    say(0.1, f"own model of {len(images)} views")
    own = stance_cloud(images, names, intrinsics, poses, roi_centre, roi_radius)
    cloud = None if isinstance(own, str) else own
    if placed_points is None or not len(placed_points):
        if cloud is None:
            return None, f"no model of its own ({own})", None, None, None
        return (np.eye(4), f"reference stance ({len(cloud[0])} points)", cloud[0], cloud[1],
                None)
    say(0.6, "fitting it to the stances before")
    t, line, cov = fit_stance(images, intrinsics, poses, cloud,
                              (np.asarray(placed_points, float),
                               np.asarray(placed_normals, float)), roi_centre, table_z)
    if cloud is None:
        return t, f"no model of its own ({own}); {line}", None, None, cov
    if t is None:
        return None, line, cloud[0], cloud[1], None
    return t, line, cloud[0] @ t[:3, :3].T + t[:3, 3], cloud[1] @ t[:3, :3].T, cov


def base_fix_covariance(fit_covariance: np.ndarray | None, base: Sequence[float],
                        centre: Sequence[float]) -> np.ndarray:
    """The covariance (3×3 over the base's x, y, θ in map) of the base pose a planar fit
    of the object gives: the fit's (θ about ``centre``, x, y) mapped to the base at
    ``base`` (the base turned about the object moves by θ ẑ × (base − centre)), times
    :data:`FIT_INFLATION` (its residuals are correlated), plus :data:`FIX_FLOOR`. The
    directions the object's surface did not pin (a body of revolution's turn) keep the
    prior's large variance, so the EKF does not take them as measured."""
    bx, by = float(base[0]), float(base[1])
    cx, cy = float(centre[0]), float(centre[1])
    a = np.array([[-(by - cy), 1.0, 0.0], [bx - cx, 0.0, 1.0], [1.0, 0.0, 0.0]])
    cov = np.zeros((3, 3)) if fit_covariance is None or not np.isfinite(
        fit_covariance).all() else np.asarray(fit_covariance, float)
    return FIT_INFLATION * (a @ cov @ a.T) + np.diag(np.square(FIX_FLOOR))


def align_stances(images: Sequence[np.ndarray], names: Sequence[str], intrinsics: Any,
                  poses: np.ndarray, stances: Sequence[int], roi_centre: Sequence[float],
                  roi_radius: float, table_z: float | None, say: Progress
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The orbit's camera poses with each stance's base error relative to one reference
    stance removed, and which views to keep.

    Why: the views of one stance share one base pose (their relative poses are the arm's
    forward kinematics, millimetre-exact), but between stances the base's odometry
    drifts by centimetres; fused as they are, the stances' surfaces land side by side
    and the model is refused or planned wrong. Each stance's views give a partial model
    of their own (:func:`stance_cloud`); the stance with the most points is the
    reference; the others, nearest in orbit order first, are fitted to the union of
    those already placed (:func:`fit_stance`) and their poses moved by the fit. A stance
    no fit trusts is left out (``keep`` False for its views) when the others still hold
    :data:`STANCE_MIN_VIEWS` views (its drift would put a second copy of a face beside the
    first; the side it alone saw may be completed, :mod:`perception.complete`); else it
    stays unaligned. The orbit already aligns its stances as it
    goes (:func:`place_stance`); this is for the stances it could not align. Frames: map
    as the robot believes it at the reference stance; ``table_z``: the table top (m,
    map; None: no view fit)."""
    ids = np.asarray(stances)
    out = np.array(poses, float)
    keep = np.ones(len(ids), bool)
    clouds: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    groups = [int(g) for g in dict.fromkeys(ids.tolist())]
    for n, g in enumerate(groups):
        idx = np.flatnonzero(ids == g)
        say(0.02 + 0.2 * n / len(groups), f"stance {n + 1}/{len(groups)}: its own model "
            f"({len(idx)} views)")
        own = stance_cloud([images[i] for i in idx], [names[i] for i in idx], intrinsics,
                           out[idx], roi_centre, roi_radius)
        if isinstance(own, str):
            say(0.02 + 0.2 * (n + 1) / len(groups), f"stance {n + 1}: no model of its own "
                f"({own})")
        else:
            clouds[g] = own
    if not clouds:
        return out, keep
    ref = max(clouds, key=lambda g: len(clouds[g][0]))
    pts, nrm = clouds[ref]
    order = sorted((g for g in groups if g != ref),
                   key=lambda g: (abs(groups.index(g) - groups.index(ref)), groups.index(g)))
    failed = []
    for g in order:
        idx = np.flatnonzero(ids == g)
        label = f"stance {groups.index(g) + 1}"
        transform, line, _ = fit_stance([images[i] for i in idx], intrinsics, out[idx],
                                        clouds.get(g), (pts, nrm), roi_centre, table_z)
        say(0.25, f"{label} {line}" if transform is not None else f"{label}: {line}")
        if transform is None:
            failed.append(g)
            continue
        out[idx] = transform @ out[idx]
        if g in clouds:
            pts = np.vstack([pts, clouds[g][0] @ transform[:3, :3].T + transform[:3, 3]])
            nrm = np.vstack([nrm, clouds[g][1] @ transform[:3, :3].T])
    drop = np.isin(ids, failed)
    if drop.any() and (~drop).sum() >= STANCE_MIN_VIEWS:
        keep = ~drop
        say(0.3, f"left out {len(failed)} stance(s) that could not be aligned "
            f"({int(drop.sum())} views)")
    return out, keep


def record_orbit(directory: str, images: Sequence[np.ndarray], names: Sequence[str],
                 intrinsics: Any, poses: np.ndarray) -> None:
    """One orbit into a fresh numbered folder under ``directory``, as `python -m
    perception model DIR --camera DIR/CAMERA.json --poses DIR/POSES.json` reads it. A
    folder that cannot be written is said on stderr and skipped: the pick goes on."""
    import json
    import sys
    from pathlib import Path

    import cv2

    try:
        root = Path(directory)
        root.mkdir(parents=True, exist_ok=True)
        out = root / f"orbit_{len(list(root.glob('orbit_*'))):03d}"
        out.mkdir()
        for name, image in zip(names, images, strict=True):
            cv2.imwrite(str(out / name), np.ascontiguousarray(image[..., ::-1]))
        (out / "CAMERA.json").write_text(json.dumps(intrinsics.to_json(), indent=1))
        (out / "POSES.json").write_text(json.dumps(
            {n: np.asarray(p).tolist() for n, p in zip(names, poses, strict=True)}, indent=1))
    except OSError as exc:
        print(f"model: cannot record the orbit into {directory}: {exc}", file=sys.stderr)


@dataclass(frozen=True, eq=False)
class StanceSpec:
    """Where the base will stand and how well it will know it: η = (x, y, θ) in map,
    the arm's base frame in base_link (4×4), the base covariance the EKF predicts at η
    and the model's position covariance (3×3 each, map)."""

    eta: tuple[float, float, float]
    base_from_arm: np.ndarray
    base_covariance: np.ndarray
    model_covariance: np.ndarray
    max_failed: float = 0.0
    """Share of F3's sigma points allowed without an IK solution (hardware.katana.reach
    F3Options): above 0 when no stop pose met the strict term (:data:`FALLBACK_FAILED`)."""


FALLBACK_FAILED = 0.5
"""When no stop pose lets the arm reach a grasp at every sigma point of the predicted
base error (the 5-DOF arm cannot turn a grasp's approach out of its plane, so a base
error sideways can make the very same grasp unreachable), the stop pose is chosen
tolerating this share of failed sigma points, each costing a re-plan in F3: the Correct
stage re-checks the grasp after the drive and re-plans from where the base really is."""


MIN_LIFT = 0.03
"""m: the least the Lift stage raises the object (it lifts less than the planned height
where the arm has no room above the grasp); the plan asks the arm to reach this lift."""

PICK_PLANNER = PlannerConfig(table_clearance=0.010)
"""The planner's parameters for the robot's picks: the hand's lowest corner 10 mm above
the table (a simulated cube's grasp with the lower finger level with the top was set
down at the place with that finger in the table, a motor crash on the retreat; with
6 mm, the re-correction's tilt of the grasp into the arm's plane, up to 5°, and the
arm's own error put the fingers 0.6 mm into it on the approach)."""


def plan_grasps(points: np.ndarray, normals: np.ndarray, table: float | None,
                arm_in_map: np.ndarray, excluded: Sequence[np.ndarray], top: int,
                approach: float, lift: float, stance: StanceSpec | None,
                table_spec: TableSpec | None, say: Progress) -> list[PlannedGrasp]:
    """Ranked grasps on the cloud (map) that the arm reaches from `arm_in_map` together
    with their pre-grasp (`approach` m back along the approach) and lift (`lift` m up)
    poses, without those `same_grasp` as an excluded pose. F3: with a `stance`, the full
    term (docs/f3.md: the joint correction the base's and the model's predicted errors
    call for, `KatanaReach.at_stance`); without, the reach alone (a fixed base). With the
    known table `table_spec`, the arm's links clear of it at the grasp and the pre-grasp.
    Failed("no_grasp", the planner's reason) when none is left."""
    from grasp import OrientedCloud, plan
    from grasp.cloud import CloudError
    from grasp.uncertainty import Stance
    from hardware.katana.reach import F3Options, KatanaReach

    from .geometry import same_grasp

    say(0.05, f"planning on {len(points)} oriented points")
    try:
        cloud = OrientedCloud(np.asarray(points, float), np.asarray(normals, float))
        # the pre-grasp and the lift in the planner's reach term: a top list of grasps
        # the arm reaches but cannot come in to or lift from leaves nothing to pick
        # and with a known table the arm's links clear of it at the grasp and the
        # pre-grasp (the wrist struck the table's top on a low approach)
        top_of_table = table_top(table_spec)
        if stance is None:
            reach = KatanaReach(np.asarray(arm_in_map, float),
                                options=F3Options(approach=approach, lift=lift),
                                table=top_of_table)
        else:
            reach = KatanaReach.at_stance(Stance(np.asarray(stance.eta, float),
                                                 stance.base_from_arm, stance.base_covariance,
                                                 stance.model_covariance),
                                          options=F3Options(max_failed=stance.max_failed,
                                                            approach=approach, lift=lift),
                                          table=top_of_table)
        result = plan(cloud, PICK_PLANNER, table=table, reach=reach,
                      top=4 * top + len(excluded))
    except (CloudError, ValueError) as exc:
        raise Failed("no_grasp", f"the model cannot be planned on: {exc}") from None
    # the grasps that hold the object near its centre of mass first, in their own order
    held = hold_torques(result) <= MAX_HOLD_TORQUE
    order = sorted(range(len(result.grasps)), key=lambda i: not held[i])
    grasps = [result.grasps[i] for i in order
              if not any(same_grasp(result.grasps[i].pose, e) for e in excluded)]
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


ASSUMED_DENSITY = 700.0
"""kg/m³: what the pick assumes an unseen object weighs per volume of its model (its
mass is not known; household objects are mostly 300–1200)."""
MAX_HOLD_TORQUE = 0.05
"""N·m: the most gravity may twist a held object about the pads' line. The simulated
box (0.15 kg) held by its end, 66 mm from its centre (≈ 0.1 N·m), crept round the pads
and fell out while the arm drew it in; held 2 cm off centre it was carried and placed."""


def hold_torques(result: Any) -> np.ndarray:
    """The gravity torque (N·m) about each planned grasp's closing line (result:
    grasp.PlanResult, map frame, gravity −z) of the model's solid at
    :data:`ASSUMED_DENSITY`: the grasp's F2 says how unbalanced a grasp is, not how
    heavy the part outside it."""
    solid = np.asarray(result.model.solid_centres, float)
    if not len(result.grasps) or not len(solid):
        return np.zeros(len(result.grasps))
    mass = ASSUMED_DENSITY * len(solid) * float(result.model.voxel_size) ** 3
    lever = solid.mean(axis=0)[None] - np.stack([g.contact_point for g in result.grasps])
    axis = np.stack([np.asarray(g.pose, float)[:3, 0] for g in result.grasps])
    moment = np.einsum("ni,ni->n", np.cross(lever, [0.0, 0.0, -1.0]), axis)
    return mass * 9.81 * np.abs(moment)


def table_top(spec: TableSpec | None) -> Any:
    """The known table as grasp.stance.TableTop (its footprint, top height; map), or None."""
    if spec is None:
        return None
    from grasp.stance import TableTop

    return TableTop((spec.center[0], spec.center[1]), tuple(spec.size), 0.0,
                    float(spec.center[2]))


@dataclass(frozen=True, eq=False)
class TableSpec:
    """The table in map the robot knows of: top centre (x, y, z) m and size (sx, sy) m
    along map x and y."""

    center: tuple[float, float, float]
    size: tuple[float, float]


BASE_HALF_LENGTH = 0.2275
"""m: half the base body's length (the simulated Pioneer-like base: 0.455 m)."""
BASE_HALF_WIDTH = 0.1605
"""m: half the base body's width between the wheels (0.381 m less the 0.03 m wheel wells
on each side)."""
BASE_BODY_OFFSET = -0.03
"""m: the body's centre along base_link's x (behind the rotation centre)."""
BASE_SWEEP = math.hypot(BASE_HALF_LENGTH - BASE_BODY_OFFSET, BASE_HALF_WIDTH)
"""m (≈ 0.303): the disc the body's far corners sweep when the base turns in place about
base_link."""
DRIVE_MARGIN = 0.02
"""m kept beyond the body: the base's believed pose drifts about 1 cm per metre driven
(docs/base.md "Drift") and the goto controller stops within 1 cm."""


def drive_clear(start: Sequence[float], goal: Sequence[float], table: TableSpec,
                sweep: float = BASE_SWEEP + DRIVE_MARGIN,
                side: float = BASE_HALF_WIDTH + 2 * DRIVE_MARGIN, step: float = 0.01) -> bool:
    """Whether the base driving from `start` to `goal` ((x, y, θ) map) as the goto
    controller does — turn in place, drive straight, turn in place — keeps its body off
    the table's footprint: base_link at least `sweep` m (the disc the body sweeps turning)
    from it at both ends, and `side` m (the body's half width, with more margin for the
    drift along the leg) along the line between. The body's front and back beyond the
    line's ends lie inside the end discs."""
    a, b = np.asarray(start, float)[:2], np.asarray(goal, float)[:2]
    n = max(2, int(np.linalg.norm(b - a) / step) + 1)
    pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    half = np.asarray(table.size, float) / 2
    out = np.maximum(np.abs(pts - np.asarray(table.center[:2], float)) - half, 0.0)
    gap = np.linalg.norm(out, axis=1)
    return bool(gap[0] >= sweep and gap[-1] >= sweep and np.all(gap >= side))


def drive_route(start: Sequence[float], goal: Sequence[float], table: TableSpec | None,
                radius: float = BASE_SWEEP + DRIVE_MARGIN, margin: float = 0.08,
                uncertainty: float = 0.0) -> list[tuple[float, float, float]]:
    """The poses (map) the base drives to in turn, in straight legs, to reach `goal`
    from `start` around the table: the goal alone when the leg is clear
    (`drive_clear`), else via the corner of the table's footprint grown by `radius` +
    `margin` that clears both legs (the goal alone when none does). `uncertainty` (m):
    how far the base may really stand from where it believes (e.g. 2σ of the EKF's
    position): the clearance along the legs and at the corners turned at grows by it;
    the start (where the base stands) and the goal (chosen beside the table on purpose)
    keep theirs."""
    goal = tuple(float(v) for v in goal)
    u = max(float(uncertainty), 0.0)

    def clear(a: Sequence[float], b: Sequence[float], via: Sequence[float] | None) -> bool:
        if not drive_clear(a, b, table):
            return False
        if not u:
            return True
        # the leg's middle (its ends' discs are the start's, the goal's or the corner's)
        n = np.asarray(b[:2], float) - np.asarray(a[:2], float)
        length = float(np.linalg.norm(n))
        trim = min(BASE_SWEEP / max(length, 1e-9), 0.5)
        p = np.asarray(a[:2], float) + trim * n
        q = np.asarray(b[:2], float) - trim * n
        return (drive_clear((*p, 0.0), (*q, 0.0), table, sweep=0.0,
                            side=BASE_HALF_WIDTH + 2 * DRIVE_MARGIN + u)
                and (via is None or drive_clear(via, via, table,
                                                sweep=BASE_SWEEP + DRIVE_MARGIN + u)))

    if table is not None:
        straight_in = _straight_in(start, goal, table, u)
        if straight_in is not None:
            return straight_in
    if table is None or clear(start, goal, None):
        return [goal]  # type: ignore[list-item]
    cx, cy = table.center[0], table.center[1]
    hx = table.size[0] / 2 + radius + margin + u
    hy = table.size[1] / 2 + radius + margin + u
    corners = [(cx + sx * hx, cy + sy * hy) for sx in (-1, 1) for sy in (-1, 1)]
    corners.sort(key=lambda c: math.dist(c, start[:2]) + math.dist(c, goal[:2]))
    for c in corners:
        via = (c[0], c[1], math.atan2(goal[1] - c[1], goal[0] - c[0]))
        if clear(start, via, via) and clear(via, goal, None):
            return [via, goal]  # type: ignore[list-item]
    if u:  # no route with the uncertainty's room: the one without
        return drive_route(start, goal, table, radius, margin)
    return [goal]  # type: ignore[list-item]


STRAIGHT_IN = 0.15
"""m: how far before a goal beside the table the base turns to the goal's heading, so
that it does not turn in place there (its body's corners sweep BASE_SWEEP, and the
odometry's centimetres put them into the table's legs and top)."""


def _straight_in(start: Sequence[float], goal: tuple[float, float, float], table: TableSpec,
                 uncertainty: float) -> list[tuple[float, float, float]] | None:
    """The route to a `goal` too near the table to turn at (its turning disc within
    `uncertainty` more than the drive margin): to the point :data:`STRAIGHT_IN` m before
    it along its heading, turned there, then straight in — when that point is farther
    from the table and the route to it is clear; else None."""
    half = np.asarray(table.size, float) / 2

    def gap(p: Sequence[float]) -> float:
        return float(np.linalg.norm(np.maximum(
            np.abs(np.asarray(p[:2], float) - np.asarray(table.center[:2], float)) - half,
            0.0)))

    if gap(goal) >= BASE_SWEEP + DRIVE_MARGIN + uncertainty:
        return None
    pre = (goal[0] - STRAIGHT_IN * math.cos(goal[2]), goal[1] - STRAIGHT_IN * math.sin(goal[2]),
           goal[2])
    if gap(pre) <= gap(goal) or math.dist(start[:2], goal[:2]) < STRAIGHT_IN:
        return None
    head = drive_route(start, pre, table, uncertainty=uncertainty)
    legs = [start, *head]
    if not all(drive_clear(a, b, table) for a, b in zip(legs, legs[1:], strict=False)):
        return None
    if not drive_clear(pre, goal, table, sweep=0.0):
        return None
    return [*head, goal]


RUNNER_UPS = 24
"""Stop poses besides the best that `plan_with_stance` ranks by their leg and the place:
a stop pose from where the arm also sets the object down needs no drive with it, and the
odometry of a drive round the table put the simulated box down 6 cm from its place."""
STANCE_TRIES = 4
"""Stop poses (best first) planned at before the plan gives up with no_grasp."""
PLACE_REACH = 0.55
"""m: the horizontal distance from the arm's axis within which the Katana sets an object
down on the table beside it (0.642 m stretched, less the wrist's room to hold the
object's grasp above the top)."""


def plan_with_stance(points: np.ndarray, normals: np.ndarray, table: TableSpec,
                     start: tuple[float, float, float], start_covariance: np.ndarray,
                     base_from_arm: np.ndarray, target: Sequence[float],
                     model_covariance: np.ndarray, excluded: Sequence[np.ndarray], top: int,
                     approach: float, lift: float, place: Sequence[float] | None,
                     say: Progress
                     ) -> tuple[tuple[float, float, float], list[PlannedGrasp]]:
    """Where the base stops and the grasps from there (docs/f3.md §2): an arm-free plan
    gives the grasp pool; `grasp.stance` scores every stop pose around the table (base
    disc clear of it, arm within reach) with F3 under the covariance the EKF predicts
    there after the drive from `start`; the best η is planned again with the full F3 at
    that stance. Failed("no_grasp", reason) when no stop pose works."""
    from grasp import OrientedCloud, plan
    from grasp.cloud import CloudError
    from grasp.stance import BaseGeometry, pool_from_grasps, prepare_stances
    from hardware.base.ekf import predict_covariance
    from hardware.katana.reach import KatanaStanceReach

    say(0.05, "grasp pool (no arm)")
    try:
        cloud = OrientedCloud(np.asarray(points, float), np.asarray(normals, float))
        pool = plan(cloud, PICK_PLANNER, table=float(table.center[2]), top=200)
    except (CloudError, ValueError) as exc:
        raise Failed("no_grasp", f"the model cannot be planned on: {exc}") from None
    if not pool.grasps:
        raise Failed("no_grasp", pool.reason or "no grasp on the model")
    held = hold_torques(pool) <= MAX_HOLD_TORQUE
    top_of_table = table_top(table)
    from hardware.katana.reach import F3Options

    p0 = np.asarray(start_covariance, float)
    tolerant = KatanaStanceReach(options=F3Options(max_failed=FALLBACK_FAILED,
                                                   approach=approach, lift=lift),
                                 table=top_of_table)
    # first the grasps that hold the object near its centre of mass, then all of them
    balanced = tuple(g for g, ok in zip(pool.grasps, held, strict=True) if ok)
    for candidates in ((balanced, pool.grasps) if 0 < len(balanced) < len(pool.grasps)
                       else (pool.grasps,)):
        say(0.4, f"stop poses around the table for {len(candidates)} grasps")
        search = prepare_stances(*pool_from_grasps(candidates), top_of_table,
                                 np.asarray(target, float)[:2],
                                 KatanaStanceReach(options=F3Options(approach=approach,
                                                                     lift=lift),
                                                   table=top_of_table),
                                 BaseGeometry(base_from_arm=np.asarray(base_from_arm, float)),
                                 model_covariance)
        choice = search.choose(np.asarray(start, float),
                               lambda s, eta: predict_covariance(p0, s, eta),
                               runner_ups=RUNNER_UPS, fallback=tolerant)
        if choice.best is not None:
            break
        if candidates is balanced:
            say(0.4, f"no stop pose reaches a grasp within {MAX_HOLD_TORQUE:g} N·m of the "
                "object's centre of mass: trying the others")
    if choice.best is None:
        raise Failed("no_grasp", choice.reason or "no stop pose reaches a grasp")
    # the first option whose straight leg keeps the base off the table (its legs, the
    # arm's column at its edge) and from where the arm also reaches the place (no drive
    # with the object: every metre driven adds ≈ 1 cm of odometry error to where it is
    # set down); else the first with a clear leg; else the best
    options = (choice.best, *choice.runner_ups)

    def reaches(o: Any) -> bool:
        """Whether the arm at the option's stop pose sets the object down at the place as
        it took it (its grasp moved by place − target, and `lift` above that)."""
        if place is None:
            return True
        from hardware.katana.reach import KatanaReach

        from .geometry import raised, se2

        arm = se2(*o.stance.eta) @ np.asarray(base_from_arm, float)
        if math.dist(arm[:2, 3], np.asarray(place, float)[:2]) > PLACE_REACH:
            return False
        at = np.array(o.pose, float)
        at[:3, 3] += np.asarray(place, float) - np.asarray(target, float)
        return bool(KatanaReach(arm).solve(np.stack([at, raised(at, lift)]))[1].all())

    clear = [o for o in options if drive_clear(start, o.stance.eta, table)]
    ranked = [o for o in clear if reaches(o)] + [o for o in clear if not reaches(o)]
    ranked += [o for o in options if all(o is not r for r in ranked)]
    from behaviors.geometry import se2

    failed: Failed | None = None
    for option in ranked[:STANCE_TRIES]:  # the next when no grasp with its pre-grasp and
        eta = tuple(float(v) for v in option.stance.eta)  # lift is reachable from one
        say(0.7, f"stop at ({eta[0]:.2f}, {eta[1]:.2f}, {eta[2]:.2f}); planning there"
            + (" (no stop pose reaches a grasp at every sigma point of the predicted base "
               "error: the grasp is re-checked after the drive)" if choice.fallback else ""))
        spec = StanceSpec(eta, np.asarray(base_from_arm, float),
                          option.stance.base_covariance, np.asarray(model_covariance, float),
                          FALLBACK_FAILED if choice.fallback else 0.0)
        arm = se2(*eta) @ np.asarray(base_from_arm, float)
        try:
            grasps = plan_grasps(points, normals, float(table.center[2]), arm, excluded, top,
                                 approach, lift, spec, table, say)
        except Failed as exc:
            # the search's own grasp for this stop pose: it was fitted into the arm's
            # plane there and reached; the planner's exact rotations at the stance may
            # all miss the plane by a few degrees
            own = _option_grasp(option, candidates[option.grasp], arm, top_of_table,
                                excluded, approach, lift)
            if own is None:
                failed = exc
                continue
            say(0.95, f"the stop pose's own grasp ({exc.message})")
            return eta, [own]
        return eta, grasps  # type: ignore[return-value]
    assert failed is not None
    raise failed


def _option_grasp(option: Any, grasp: Any, arm_in_map: np.ndarray, table: Any,
                  excluded: Sequence[np.ndarray], approach: float, lift: float
                  ) -> PlannedGrasp | None:
    """A stance option's grasp (its pose fitted into the arm's plane, map) as a
    PlannedGrasp when the arm at `arm_in_map` reaches it with its pre-grasp and lift, its
    links clear of the `table` (grasp.stance.TableTop), and it is not excluded; else
    None."""
    from hardware.katana.reach import KatanaReach

    from .geometry import backed_off, raised, same_grasp

    pose = np.asarray(option.pose, float)
    if any(same_grasp(pose, e) for e in excluded) or \
            not hand_clear_of_table(pose, float(grasp.width), float(table.height)):
        return None
    reach = KatanaReach(np.asarray(arm_in_map, float), table=table)
    poses = np.stack([pose, backed_off(pose, approach), raised(pose, lift)])
    q, ok = reach.solve(poses)
    if not (ok.all() and np.isfinite(reach.evaluate(poses)).all()):  # links clear of it
        return None
    return PlannedGrasp(pose, float(grasp.width), float(option.score),
                        tuple(float(v) for v in q[0]))


def hand_clear_of_table(pose: np.ndarray, width: float, table_z: float | None,
                        clearance: float = PICK_PLANNER.table_clearance) -> bool:
    """Whether the hand at the grasp `pose` (map) with the pads `width` m apart, and on
    its way in from the pre-grasp, keeps `clearance` m (default: the planner's) above the
    table top at `table_z` (m; None: no table). A grasp turned into the arm's approach
    plane after planning (by up to 15° about its closing line) swings the pads' ends
    down: the slab-10's pads went 12 mm into the table. The re-correction's re-check
    allows half the planner's (its small tilts of a planned grasp ate the rest)."""
    from dataclasses import replace

    from grasp.collision import below_table

    if table_z is None:
        return True
    config = replace(PICK_PLANNER, table_clearance=float(clearance))
    return not bool(below_table(np.asarray(pose, float)[None], np.array([float(width)]),
                                float(table_z), config)[0])


@dataclass(frozen=True, eq=False)
class PlanarFit:
    """A planar fit of an observed partial cloud to the model: `transform` (4×4, observed
    → model, a turn about z and a horizontal shift), its `covariance` (3×3 in (θ rad about
    `centre`, x m, y m), map), inlier `fitness` (share within 4 mm) and `rmse` (m)."""

    transform: np.ndarray
    covariance: np.ndarray
    centre: np.ndarray
    fitness: float
    rmse: float


PLANAR_SCHEDULE = (0.03, 0.015, 0.008, 0.005)
"""m: the correspondence distances of the planar fit, coarse to fine (the base's error at
the object is up to ≈ 3 cm after a drive around the table)."""


NORMAL_AGREEMENT = math.cos(math.radians(60.0))
"""A correspondence of the planar fit needs its two normals within 60°: the two faces of
a thin object (a 30 mm box) lie within the coarse correspondence distance of each other,
and without this the far face seen from one stance snaps onto the near face of another."""


def planar_fit(observed: np.ndarray, model_points: np.ndarray, model_normals: np.ndarray,
               prior: np.ndarray, centre: Sequence[float], spacing: float = 0.004,
               noise: float = 0.001, iterations: int = 15, outlier: float = 0.005,
               observed_normals: np.ndarray | None = None) -> PlanarFit:
    """The most probable planar error (θ about `centre`, x, y; map) that brings the
    observed partial cloud (m, the map as the robot believes it) onto the model: the
    point-to-plane residuals (the model's normals; points thinned to `spacing` m so their
    errors are about independent, 1σ `noise` m, truncated at `outlier` m) together with
    the prior the EKF gives (`prior`, 3×3 in the same parameters, zero mean: the believed
    pose). The base neither tilts nor lifts the object, so only the planar pose is
    fitted; a surface that pins only some planar directions (one face of a box, seen
    from the arm's side) corrects those and leaves the others at the prior, and the
    covariance says how well each is known (docs/app.md "Correct"). Gauss-Newton from 25
    starts over ±2σ of the prior's shift, coarse to fine correspondences, kept within 3σ
    of the prior (farther, the data's pull is a box's face matched to the next one turned
    by 90°); the start with the least posterior cost wins. With ``observed_normals`` a
    correspondence also needs its normals within 60° (:data:`NORMAL_AGREEMENT`)."""
    from scipy.spatial import cKDTree

    obs = np.asarray(observed, float)
    cells = np.floor(obs / spacing).astype(np.int64)
    first = np.sort(np.unique(cells, axis=0, return_index=True)[1])
    obs = obs[first]
    on = None if observed_normals is None else np.asarray(observed_normals, float)[first]
    mp, mn = np.asarray(model_points, float), np.asarray(model_normals, float)
    tree = cKDTree(mp)
    c = np.asarray(centre, float)
    info_prior = np.linalg.inv(np.asarray(prior, float))
    sig = np.sqrt(np.clip(np.diag(np.asarray(prior, float)), 0.0, None))
    bound = 3.0 * sig  # beyond 3σ of the prior a fit has matched the wrong faces

    def agree(v: np.ndarray, j: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """ok, and the observed normal (turned by θ) within 60° of the model's."""
        if on is None or not ok.any():
            return ok
        ct, st = math.cos(v[0]), math.sin(v[0])
        nx = ct * on[:, 0] - st * on[:, 1]
        ny = st * on[:, 0] + ct * on[:, 1]
        out = ok.copy()
        k = np.flatnonzero(ok)
        m = mn[j[k]]
        out[k] = nx[k] * m[:, 0] + ny[k] * m[:, 1] + on[k, 2] * m[:, 2] > NORMAL_AGREEMENT
        return out

    def moved_by(v: np.ndarray) -> np.ndarray:
        ct, st = math.cos(v[0]), math.sin(v[0])
        d = obs - c
        out = obs.copy()
        out[:, 0] = c[0] + ct * d[:, 0] - st * d[:, 1] + v[1]
        out[:, 1] = c[1] + st * d[:, 0] + ct * d[:, 1] + v[2]
        return out

    def refine(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        info = info_prior
        for distance in PLANAR_SCHEDULE:
            for _ in range(iterations):
                moved = moved_by(x)
                d, j = tree.query(moved, distance_upper_bound=distance)
                ok = agree(x, j, np.isfinite(d))
                if ok.sum() < 20:
                    break
                q, n, p = mp[j[ok]], mn[j[ok]], moved[ok]
                r = np.einsum("ij,ij->i", p - q, n)
                rel = p - c
                jac = np.column_stack([n[:, 1] * rel[:, 0] - n[:, 0] * rel[:, 1], n[:, 0],
                                       n[:, 1]])
                info = jac.T @ jac / noise ** 2 + info_prior
                step = -np.linalg.solve(info, jac.T @ r / noise ** 2 + info_prior @ x)
                x = np.clip(x + step, -bound, bound)
                if abs(step[0]) < 1e-5 and np.abs(step[1:]).max() < 1e-5:
                    break
        moved = moved_by(x)
        d, j = tree.query(moved, distance_upper_bound=outlier)
        ok = agree(x, j, np.isfinite(d))
        r = np.einsum("ij,ij->i", moved[ok] - mp[j[ok]], mn[j[ok]])
        cost = (float(np.sum(np.minimum(r ** 2, outlier ** 2))) + (~ok).sum() * outlier ** 2
                ) / noise ** 2 + float(x @ info_prior @ x)
        return x, info, cost

    fits = [refine(np.array([0.0, i * sig[1], k * sig[2]]))
            for i in (-2, -1, 0, 1, 2) for k in (-2, -1, 0, 1, 2)]
    x, info, _ = min(fits, key=lambda f: f[2])
    moved = moved_by(x)
    d, j = tree.query(moved, distance_upper_bound=0.004)
    ok = agree(x, j, np.isfinite(d))
    rmse = (float(np.sqrt(np.mean(np.einsum("ij,ij->i", moved[ok] - mp[j[ok]],
                                            mn[j[ok]]) ** 2))) if ok.any() else math.inf)
    t = np.eye(4)
    ct, st = math.cos(x[0]), math.sin(x[0])
    t[:2, :2] = [[ct, -st], [st, ct]]
    t[:2, 3] = c[:2] - t[:2, :2] @ c[:2] + x[1:]
    return PlanarFit(t, np.linalg.inv(info), c, float(ok.mean()), rmse)


def object_prior(base_covariance: np.ndarray, base: Sequence[float], centre: Sequence[float]
                 ) -> np.ndarray:
    """The base's pose covariance (3×3 in x, y, θ; map) as the error of the object seen
    from it: (θ about `centre`, x, y) of the object's apparent shift (map)."""
    bx, by = float(base[0]), float(base[1])
    cx, cy = float(centre[0]), float(centre[1])
    # the object at c seen from the base at b + (dx, dy, dθ) moves by (dx, dy) + dθ ẑ×(c − b)
    a = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, -(cy - by)], [0.0, 1.0, cx - bx]])
    return a @ np.asarray(base_covariance, float) @ a.T


def along(covariance: np.ndarray, centre: Sequence[float], point: Sequence[float],
          axis: Sequence[float]) -> float:
    """1σ (m) of a planar error (θ about `centre`, x, y; covariance 3×3) at `point` along
    the horizontal part of `axis` (map)."""
    u = np.asarray(axis, float)[:2]
    norm = float(np.linalg.norm(u))
    if norm < 1e-9:
        return 0.0
    u = u / norm
    gx, gy = float(point[0]) - float(centre[0]), float(point[1]) - float(centre[1])
    a = np.array([u[1] * gx - u[0] * gy, u[0], u[1]])
    return float(math.sqrt(max(float(a @ np.asarray(covariance, float) @ a), 0.0)))


MIN_FITNESS = 0.8
"""Share of the observed points within 4 mm of the model that a fit needs."""
MAX_RMSE = 0.0025
"""m: the point-to-plane RMS residual a planar fit may have (the model's own noise, ≈ 1 mm
from the orbit, and the partial cloud's, ≈ 1 mm)."""


CORRECT_MIN_FITNESS = 0.5
"""Share of the re-observation's own points within 4 mm of the model for its surface fit
to be used: from near the orbit's stances the views see faces the model holds."""
PRIOR_GATE = 16.27
"""χ² (3 degrees of freedom, 99.9 %): a view fit whose planar motion lies farther than
this from the EKF's prior (Mahalanobis, squared) is refused — a fit at the edge of its
search range (19 cm, 10°) once put the object down 35 cm from its place."""


def planar_motion(transform: np.ndarray, centre: Sequence[float]) -> np.ndarray:
    """(θ rad, dx m, dy m) of a planar fit (4×4): its turn and how far it moves ``centre``
    (map) — the (θ about the centre, x, y) the fits' covariances and priors are over."""
    t = np.asarray(transform, float)
    c = np.asarray(centre, float)[:2]
    return np.array([math.atan2(t[1, 0], t[0, 0]), *(t[:2, :2] @ c + t[:2, 3] - c)])


def describe_motion(transform: np.ndarray, centre: Sequence[float]) -> str:
    """A planar fit for a person: how far it moves the object at ``centre``, its turn."""
    th, dx, dy = planar_motion(transform, centre)
    return f"shift ({dx * 1000:.1f}, {dy * 1000:.1f}) mm, turn {math.degrees(th):.2f}°"


def within_prior(transform: np.ndarray, prior: np.ndarray, centre: Sequence[float]) -> bool:
    """Whether the planar fit ``transform`` (4×4, observed → model) is within
    :data:`PRIOR_GATE` of the zero-mean ``prior`` (3×3 over θ about ``centre``, x, y)."""
    v = planar_motion(transform, centre)
    try:
        d2 = float(v @ np.linalg.solve(np.asarray(prior, float), v))
    except np.linalg.LinAlgError:
        return False
    return d2 <= PRIOR_GATE


def reobserve_correction(images: Sequence[np.ndarray], intrinsics: Any, poses: np.ndarray,
                         points: np.ndarray, normals: np.ndarray, table_z: float,
                         centre: Sequence[float], radius: float, prior: np.ndarray | None,
                         say: Progress
                         ) -> tuple[np.ndarray | None, str, tuple[float, ...] | None,
                                    PlanarFit | None]:
    """Wrist views taken after the drive (BGR images, camera poses in the map as the robot
    believes it now) → (T, line, seen): the fit T (4×4, observed → model) of the views' own
    partial model (:func:`stance_cloud`, as the orbit places its stances) to the model by
    :func:`planar_fit` with the EKF's prior (trusted with :data:`CORRECT_MIN_FITNESS`,
    :data:`STANCE_MAX_RMSE` and :func:`within_prior`); else of the model to the views
    themselves (perception.view_register.register_views, docs/f3.md §8: no feature
    matching, views far apart count); or when that is refused of their partial
    cloud to the model (docs/f3.md §3: perception.reobserve.partial_cloud,
    perception.register.register), a line saying it, and where the object was seen
    (PartialCloud.object_centre, map m). A grasp planned on the model is reached at
    inv(T) · G in the believed map. When `register` refuses the cloud, T is None and `seen`
    is where a second look should aim. When `register` refuses because the surface seen
    pins only part of the planar pose (`ambiguous`, `not_planar`) and the EKF's `prior`
    (3×3, θ about the model centre, x, y: `object_prior`) is given, `planar_fit` fits the
    planar pose with that prior instead (also when `register`'s free fit slid off:
    `low_fitness`, `high_rmse`). The fourth element is the fit (`PlanarFit`: its
    covariance says how well the pads' line is known) or None. Failed("reobserve",
    reason) when the views give no cloud."""
    from grasp import OrientedCloud
    from perception.cloud import Roi
    from perception.geometry import InputError
    from perception.register import register
    from perception.reobserve import partial_cloud
    from perception.sfm import ReconstructionError
    from perception.view_register import MAX_VIEWS, register_views

    rgb = [np.ascontiguousarray(im[..., ::-1]) for im in images]
    model = OrientedCloud(np.asarray(points, float), np.asarray(normals, float))
    model_centre = np.asarray(points, float).mean(axis=0)
    say(0.02, f"own model of {len(images)} views")
    own = stance_cloud(rgb, [f"c{i:02d}.png" for i in range(len(rgb))], intrinsics,
                       np.asarray(poses, float), centre, radius)
    surface_line = ""
    if isinstance(own, str):
        surface_line = f"no model of the views' own ({own}); "
    elif prior is not None:
        fit = planar_fit(own[0], model.points, model.normals, prior, model_centre,
                         observed_normals=own[1])
        t = fit.transform
        if (fit.fitness >= CORRECT_MIN_FITNESS and fit.rmse <= STANCE_MAX_RMSE
                and within_prior(t, prior, model_centre)):
            seen = tuple(float(v) for v in np.asarray(own[0], float).mean(axis=0))
            sig = np.sqrt(np.clip(np.diag(fit.covariance), 0.0, None))
            return t, (f"the views' own model fitted: {describe_motion(t, model_centre)} "
                       f"({fit.fitness:.0%} within 4 mm, RMSE {fit.rmse * 1000:.2f} mm; 1σ "
                       f"{math.degrees(sig[0]):.2f}°, {sig[1] * 1000:.1f} × "
                       f"{sig[2] * 1000:.1f} mm)"), seen, fit
        surface_line = (f"the views' own model does not fit ({fit.fitness:.0%} within 4 mm, "
                        f"RMSE {fit.rmse * 1000:.2f} mm); ")
    view_line = surface_line
    if len(rgb) <= MAX_VIEWS:
        say(0.05, f"fitting the model to {len(images)} views")
        try:
            vreg = register_views(rgb, intrinsics, np.asarray(poses, float), model,
                                  float(table_z), view_fit_options())
        except InputError as exc:
            vreg, view_line = None, f"{surface_line}view fit: {exc}; "
        beyond = vreg is not None and vreg.ok and prior is not None and not within_prior(
            np.asarray(vreg.transform, float), prior, model_centre)
        if beyond:
            view_line = (f"{surface_line}view fit refused (beyond the EKF's prior: "
                         f"{describe_motion(np.asarray(vreg.transform, float), model_centre)}"
                         "); ")
        elif vreg is not None and vreg.ok:
            t = np.asarray(vreg.transform, float)
            seen = tuple(float(v) for v in np.linalg.inv(t)[:3, :3] @ vreg.centre
                         + np.linalg.inv(t)[:3, 3])
            return t, (f"model fitted to the views: {describe_motion(t, model_centre)} "
                       f"({vreg.message})"), seen, \
                PlanarFit(t, np.asarray(vreg.covariance, float),
                          np.asarray(vreg.centre, float), float(vreg.fitness), math.nan)
        elif vreg is not None:
            view_line = f"{surface_line}view fit refused ({vreg.reason}): {vreg.message}; "
    say(0.1, f"partial cloud from {len(images)} views")
    try:
        part = partial_cloud([np.ascontiguousarray(im[..., ::-1]) for im in images], intrinsics,
                             np.asarray(poses, float),
                             Roi(tuple(float(v) for v in centre), float(radius)), float(table_z))
    except (ReconstructionError, ValueError) as exc:
        raise Failed("reobserve", f"{view_line}no partial cloud: {exc}") from None
    seen = tuple(float(v) for v in np.asarray(part.object_centre, float))
    say(0.6, f"registering {len(part.cloud)} points to the model")
    reg = register(part.cloud, model)
    if reg.ok and prior is not None and not within_prior(
            np.asarray(reg.transform, float), prior, model_centre):
        from dataclasses import replace

        reg = replace(reg, ok=False, reason="low_fitness",
                      message="the fit lies beyond the EKF's prior")
    if reg.ok:
        t = np.asarray(reg.transform, float)
        cov = np.asarray(reg.covariance, float)
        return t, (f"registered {reg.points} points: {describe_motion(t, model_centre)}"
                   ), seen, PlanarFit(
                       t, cov, np.asarray(reg.centre, float), float(reg.fitness),
                       float(reg.inlier_rmse))
    refused = f"{view_line}registration refused ({reg.reason}): {reg.message}"
    if prior is None or reg.reason == "too_few_points":  # a few points slide anywhere
        return None, refused, seen, None
    # the surface seen pins only part of the planar pose, or the free fit slid, tilted or
    # lifted it (a one-sided view of a face): fit the planar pose alone from the believed
    # pose, the directions the surface does not pin held by the EKF's prior
    fit = planar_fit(part.cloud.points, np.asarray(points, float), np.asarray(normals, float),
                     prior, np.asarray(part.cloud.points, float).mean(axis=0))
    if fit.fitness < MIN_FITNESS or fit.rmse > MAX_RMSE:
        return None, (f"{refused}; planar fit with the EKF's prior: {fit.fitness:.0%} within "
                      f"4 mm, RMSE {fit.rmse * 1000:.2f} mm: refused"), seen, None
    t = fit.transform
    sig = np.sqrt(np.clip(np.diag(fit.covariance), 0.0, None))
    return t, (f"planar fit with the EKF's prior ({reg.reason} alone): "
               f"{describe_motion(t, model_centre)}, 1σ "
               f"{math.degrees(sig[0]):.2f}°, {sig[1] * 1000:.1f} × {sig[2] * 1000:.1f} mm"
               ), seen, fit
