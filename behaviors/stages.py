"""One behaviour per stage of the pick (docs/app.md "The pick tree"). Each is a
`Stage` script: it yields pending work (a motion, a capture, a worker job) and never
blocks the tick. Blackboard keys (in the task's namespace) are declared per class with
their access mode; the daemon writes `task`, `pose` (base pose in map) before each tick.
Failure codes (the task's `error`): camera_absent, orbit_unreachable, model_failed,
no_grasp, unreachable, arm_refused, arm_failed, drive_failed, grasp_empty, grasp_slipped,
place_failed, timeout, canceled."""

from __future__ import annotations

import logging
import math

import numpy as np
from py_trees.common import Access, Status

from hardware.katana.model import Gripper

from . import geometry as geo
from .motions import arm_in_map, arrived, drive, fold_home, move, move_along, move_stepwise, pose_of
from .pending import Outcome, ProcessJob
from .settings import table_height
from .stage import Script, Stage, StageFailed
from .stances import stance_around, stance_for
from .task import PickTask
from .work import (
    MIN_LIFT,
    PICK_PLANNER,
    PlanarFit,
    PlannedGrasp,
    StanceSpec,
    along,
    base_fix_covariance,
    build_cloud,
    drive_clear,
    hand_clear_of_table,
    object_prior,
    plan_grasps,
    plan_with_stance,
    reobserve_correction,
    table_top,
)

R, W = Access.READ, Access.WRITE


class ReceiveTarget(Stage):
    """Takes the accepted task's target: writes `target`, resets the re-try state."""

    stage = "receive"
    keys = {"task": R, "target": W, "orbit_round": W, "excluded": W, "holding": W}

    def script(self) -> Script:
        task: PickTask = self.bb.get("task")
        self.bb.set("target", np.asarray(task.target, float))
        self.bb.set("orbit_round", 0)
        self.bb.set("excluded", [])
        self.bb.set("holding", False)
        self.say(f"target at {np.round(task.target, 3).tolist()} m (map)", 1.0)
        return
        yield  # a script is a generator


class ModelSupplied(Stage):
    """SUCCESS with `cloud` = the model that came with the request; FAILURE (quietly:
    no `failure` written) when the request brought none, so the orbit runs."""

    stage = "model"
    keys = {"task": R, "cloud": W}

    def update(self) -> Status:
        task: PickTask = self.bb.get("task")
        if task.model is None:
            return Status.FAILURE
        self.bb.set("cloud", task.model)
        self.say(f"model supplied with the task ({len(task.model[0])} oriented points)", 1.0)
        return Status.SUCCESS

    def initialise(self) -> None:
        pass


class BuildModel(Stage):
    """Reconstructs the object's oriented cloud from the orbit images (`images`: (name,
    frame, world_from_camera, stance index) each) in a worker process, the stances first
    aligned to each other (`work.align_stances`), reporting its progress."""

    stage = "model"
    keys = {"images": R, "target": R, "cloud": W}

    def script(self) -> Script:
        images = self.bb.get("images")
        frame0 = images[0][1]
        job = ProcessJob(build_cloud, [np.ascontiguousarray(im[1].image[..., ::-1])
                                       for im in images], [im[0] for im in images],
                         frame0.intrinsics, np.stack([im[2] for im in images]),
                         [im[3] for im in images], tuple(self.bb.get("target")), 0.12,
                         table_height(self.settings), self.settings.model_min_sectors,
                         self.settings.record_dir, name="model")
        out = yield job
        self.bb.set("cloud", self.require(out, "model_failed"))


CORRECT_TURN_SIGMA = math.radians(0.3)
"""rad: 1σ of the object's turn the re-correction's fit may find (Correct._look)."""


def relative_cov(stage: Stage) -> np.ndarray:
    """The base's pose covariance relative to the model (map, x y θ): the model was
    built from views the base took with the error it had then, so only what the
    estimate lost since the orbit (`orbit_cov`) separates the base from the model
    (the model's own error is F3's Σo). Without an orbit (a model supplied with the
    task, in map): the whole covariance."""
    p_now = np.asarray(stage.get("pose_cov", np.zeros(9)), float).reshape(3, 3)
    p_orbit = stage.get("orbit_cov")
    if p_orbit is None:
        return p_now
    w, v = np.linalg.eigh(p_now - np.asarray(p_orbit, float).reshape(3, 3))
    return (v * np.maximum(w, 0.0)) @ v.T


STAYED = 0.005
"""m and rad: a base within this of where it stood for a one-stance orbit or when the
re-correction fixed its pose has not moved since (PlanGrasp, Correct)."""


def still_here(stage: Stage, here: tuple[float, float, float]) -> str | None:
    """Since when the base at `here` has not moved in the model's frame: "the orbit"
    (`orbit_pose`, a one-stance orbit), "its pose was fixed" (`fixed_at`, the last
    re-correction's fix the EKF took), or None."""
    for key, since in (("orbit_pose", "the orbit"), ("fixed_at", "its pose was fixed")):
        at = stage.get(key)
        if at is not None and arrived(here, tuple(at), STAYED, STAYED):
            return since
    return None


class PlanGrasp(Stage):
    """Plans grasps on the model in a worker process. The stance is where the base will
    stand. With a base and a known table: the stop pose is chosen with the grasp around
    the table (`work.plan_with_stance`, docs/f3.md §2); with a base and no table: a
    stance `standoff` m from the target and the full F3 there; without a base: where it
    stands, F3 = the arm's reach.
    Grasps in `excluded` (failed before) are left out."""

    stage = "plan"
    keys = {"cloud": R, "pose": R, "pose_cov": R, "orbit_cov": R, "orbit_pose": R,
            "fixed_at": R,
            "target": R, "excluded": R, "grasp": W, "stance": W, "task": R}

    def _from_here(self, points: np.ndarray, normals: np.ndarray,
                   here: tuple[float, float, float], p_now: np.ndarray) -> Script:
        """Grasps from where the base stands when it has not moved since a one-stance
        orbit or since the re-correction fixed its pose (`still_here`): the model is in
        that base's frame, so a grasp the arm reaches from here needs no drive, whose
        odometry would turn the base by degrees (the simulated base: 1–3 cm and 1–2° on
        a drive around the table) and call for a re-correction on surfaces the orbit may
        not have seen. True when grasps were found (`grasp`, `stance` set)."""
        s = self.settings
        if still_here(self, here) is None:
            return False
        from hardware.katana.kinematics import mount_pose

        spec = StanceSpec(here, s.base_from_plate @ mount_pose(s.arm_model), p_now,
                          np.eye(3) * s.model_sigma ** 2)
        out = yield ProcessJob(plan_grasps, points, normals, table_height(s),
                               arm_in_map(self, here), list(self.get("excluded", [])),
                               s.planner_top, s.approach, min(s.lift, MIN_LIFT), spec,
                               s.table_footprint, name="plan")
        if not out.ok:
            self.say(f"from where the base stands: {out.message}; choosing a stop pose", 0.3)
            return False
        grasps: list[PlannedGrasp] = out.value
        self.bb.set("grasp", grasps[0])
        self.bb.set("stance", here)
        self.say(f"grasp from where the base stands (no drive): {grasps[0].summary()}", 1.0)
        return True


    def script(self) -> Script:
        s = self.settings
        points, normals = self.bb.get("cloud")
        here = pose_of(self)
        stance = (stance_for(np.asarray(self.bb.get("target")), here, s.standoff)
                  if self.port.has_base() else here)
        if self.port.has_base() and s.table_footprint is not None:
            from hardware.katana.kinematics import mount_pose

            p_now = relative_cov(self)
            stayed = yield from self._from_here(points, normals, here, p_now)
            if stayed:
                return
            job = ProcessJob(plan_with_stance, points, normals, s.table_footprint, here,
                             p_now, s.base_from_plate @ mount_pose(s.arm_model),
                             tuple(self.bb.get("target")), np.eye(3) * s.model_sigma ** 2,
                             list(self.get("excluded", [])), s.planner_top, s.approach,
                             min(s.lift, MIN_LIFT), task_place(self), name="plan")
            out = yield job
            stance, grasps = self.require(out, "no_grasp")
            self.bb.set("grasp", grasps[0])
            self.bb.set("stance", stance)
            self.say(f"stop at {np.round(stance, 3).tolist()}, grasp {grasps[0].summary()}", 1.0)
            return
        table = s.table if s.table is not None else float(np.min(points[:, 2]))
        spec = None
        if self.port.has_base():
            from hardware.base.ekf import predict_covariance
            from hardware.katana.kinematics import mount_pose

            p_now = relative_cov(self)
            spec = StanceSpec(stance, s.base_from_plate @ mount_pose(s.arm_model),
                              predict_covariance(p_now, here, stance),
                              np.eye(3) * s.model_sigma ** 2)
        job = ProcessJob(plan_grasps, points, normals, table, arm_in_map(self, stance),
                         list(self.get("excluded", [])), s.planner_top, s.approach,
                         min(s.lift, MIN_LIFT), spec, s.table_footprint, name="plan")
        out = yield job
        grasps: list[PlannedGrasp] = self.require(out, "no_grasp")
        self.bb.set("grasp", grasps[0])
        self.bb.set("stance", stance)
        self.say(f"grasp {grasps[0].summary()}", 1.0)


def task_place(stage: Stage) -> tuple[float, ...] | None:
    """The task's place position (map), or None."""
    task: PickTask | None = stage.get("task")
    place = None if task is None else task.place
    return None if place is None else tuple(float(v) for v in place)


class DriveBase(Stage):
    """Drives the base to the planned stance, the arm folded home first; with no base,
    says so and succeeds."""

    stage = "drive"
    keys = {"stance": R, "pose": R, "pose_cov": R}

    def script(self) -> Script:
        if not self.port.has_base():
            self.say("no base on this robot: the arm works from where it stands", 1.0)
            return
        stance = self.bb.get("stance")
        if arrived(pose_of(self), stance):
            self.say("already at the stance", 1.0)
            return
        # after a failed grasp the arm still stands at its pre-grasp over the table: a base
        # turning with it sweeps the hand through the object and the table
        yield from fold_home(self, "fold before driving")
        yield from drive(self, stance, self.settings.timeouts["drive"], "drive to the stance")


class DriveToObserve(Stage):
    """Drives the base to a stance `standoff` m from the target, facing it, so that the
    orbit and the grasp are within the arm's reach; with no base, says so and succeeds."""

    stage = "drive"
    keys = {"target": R, "pose": R, "pose_cov": R}

    def script(self) -> Script:
        if not self.port.has_base():
            self.say("no base on this robot: the arm works from where it stands", 1.0)
            return
        here = pose_of(self)
        stance = stance_around(np.asarray(self.bb.get("target")), here, self.settings.standoff,
                               table=self.settings.table_footprint)
        if arrived(here, stance):
            self.say("already at the stance", 1.0)
            return
        self.say(f"to the stance ({stance[0]:.2f}, {stance[1]:.2f}) m", 0.0)
        out = yield self.port.base_goto(stance, self.settings.timeouts["drive"])
        self.require(out, "drive_failed", "drive to the target")


class Correct(Stage):
    """Re-corrects the planned grasp for where the base really stopped, as far as the
    robot knows it: the grasp was planned in the approach plane of the arm at the planned
    stop pose; the base stands at its EKF pose now, so the grasp is fitted into the arm's
    approach plane there and re-checked (`grasp.recheck.recheck_grasp`, docs/f3.md §3:
    a tilt on the pads or a turn about the closing axis). When it no longer fits or has
    no IK solution: `unreachable` (the tree re-plans from here). Before that, wrist RGB
    views of the model from here (`correct_views` of the arm's reachable, clear views, as
    the orbit takes them from a stance) are fitted to the model (their own partial model's
    surface, else `perception.view_register`), or when that is refused give a partial cloud
    (`perception.reobserve`) registered to the model (`perception.register`), with one
    second look aimed where the object was seen when the fit is refused; a
    refused fit keeps the planned grasp and says why. The grasp's width plus twice the
    residual error (`registered_residual` / `drive_residual`) must fit the gripper's
    opening, else `unreachable` with the grasp excluded (docs/app.md)."""

    stage = "correct"
    keys = {"grasp": W, "pose": W, "pose_cov": R, "cloud": R, "excluded": W, "target": R,
            "object_at": W, "map_fix": W, "orbit_pose": R, "orbit_cov": R, "fixed_at": W}

    def script(self) -> Script:
        if not self.port.has_base():
            self.say("no base moved: nothing to re-correct", 1.0)
            return
        from dataclasses import replace

        from grasp.recheck import recheck_grasp
        from grasp.uncertainty import Stance as F3Stance
        from hardware.katana.kinematics import mount_pose
        from hardware.katana.reach import KatanaReach

        s = self.settings
        grasp: PlannedGrasp = self.bb.get("grasp")
        pose = np.asarray(grasp.pose, float)
        note = "no view registration (no camera)"
        # without a fit: the EKF's own 1σ along the pads' closing line (after a drive round
        # the table centimetres: approached blind, the pads struck a 12 mm book)
        residual = max(s.drive_residual, along(object_prior(relative_cov(self), pose_of(self),
                                                            pose[:3, 3]),
                                               pose[:3, 3], pose[:3, 3], pose[:3, 0]))
        # the target as the robot sees it now (the model's frame corrected with the grasp)
        target = np.append(np.asarray(self.bb.get("target"), float), 1.0)
        fix = np.eye(4)  # the fit: the map as believed now → the model's map
        here = pose_of(self)
        still = still_here(self, here)
        if still is not None:
            note = f"the base has not moved since {still}: the model is in its frame"
            residual = s.registered_residual
        elif self.port.has_camera() and self.get("cloud") is not None:
            fit = yield from self._reobserve()
            if isinstance(fit, str):
                note = fit
            else:
                note = fit[1]
                here, fix = self._fix_base(here, np.asarray(fit[0], float), fit[2], target)
                pose = np.linalg.inv(fix) @ pose
                target = np.linalg.inv(fix) @ target
                # the fit's own 1σ along the pads' closing line at the grasp, at least the
                # registered floor (the fit's covariance is optimistic: its residuals are
                # correlated)
                residual = max(s.registered_residual, along(
                    fit[2].covariance, fit[2].centre, pose[:3, 3], pose[:3, 0]))
        logging.getLogger("behaviors").info("correct: %s", note)
        opening = s.arm_model.gripper.max_opening
        width = grasp_span(np.asarray(grasp.pose, float), self.get("cloud"),
                           s.arm_model.gripper, grasp.width)
        if width + 2.0 * residual > opening:
            self.bb.set("excluded", [*self.get("excluded", []), grasp.pose])
            raise self.fail("unreachable", f"{note}; the grasp ({width * 1000:.0f} mm) "
                            f"with ±{residual * 1000:.0f} mm of residual error does not fit "
                            f"the {opening * 1000:.0f} mm opening: re-planning")
        stance = F3Stance(np.asarray(here, float), s.base_from_plate @ mount_pose(s.arm_model))
        top = table_top(s.table_footprint)  # links clear of the table from here too
        rc = recheck_grasp(pose, stance,
                           lambda st: KatanaReach.at_stance(st, s.arm_model, table=top), 0.0,
                           math.inf)
        if rc.replan:
            raise self.fail("unreachable", f"from where the base stopped: {rc.reason}")
        if not hand_clear_of_table(rc.pose, grasp.width, table_height(s),
                                   PICK_PLANNER.table_clearance / 2):
            self.bb.set("excluded", [*self.get("excluded", []), grasp.pose])
            raise self.fail("unreachable", "from where the base stopped the grasp fitted into "
                            "the arm's plane (tilt "
                            f"{math.degrees(rc.tilt):.1f}°, turn {math.degrees(rc.reaim):.1f}°) "
                            "puts the hand too near the table: re-planning without it")
        arm = arm_in_map(self, here)
        q = geo.solve(rc.pose, arm, s.arm_model, grasp.joints)
        q_pre = None if q is None else geo.solve(geo.backed_off(rc.pose, s.approach),
                                                 arm, s.arm_model, q)
        q_up = None if q is None else geo.solve(geo.raised(rc.pose, MIN_LIFT),
                                                arm, s.arm_model, q)
        if q is None or q_pre is None or q_up is None:
            self.bb.set("excluded", [*self.get("excluded", []), grasp.pose])
            raise self.fail("unreachable", "from where the base stopped the re-fitted "
                            "grasp, its pre-grasp or its lift has no IK solution: "
                            "re-planning without it")
        logging.getLogger("behaviors").info(
            "correct: grasp at %s with the base at %s", np.round(rc.pose[:3, 3], 4).tolist(),
            np.round(here, 4).tolist())
        self.bb.set("grasp", replace(grasp, pose=rc.pose, joints=tuple(float(v) for v in q)))
        self.bb.set("object_at", target[:3])
        self.bb.set("map_fix", fix)
        self.say(f"{note}; grasp fitted to the arm (tilt {math.degrees(rc.tilt):.1f}°, "
                 f"turn {math.degrees(rc.reaim):.1f}°) with the base at ({here[0]:.3f}, "
                 f"{here[1]:.3f}, {here[2]:.3f})", 1.0)

    def _fix_base(self, here: tuple[float, float, float], fit: np.ndarray,
                  planar: PlanarFit | None,
                  target: np.ndarray) -> tuple[tuple[float, float, float], np.ndarray]:
        """The fit (the map as believed at `here` → the model's map) given to the EKF as a
        measurement of the base's pose (`port.base_fix`, the fit's covariance as the
        orbit's stances give theirs): the base pose believed from now on and the fix that
        takes it to the model's map. So the re-plans after a refused grasp, the carry and
        the place start from where the base is, not from the drive's drifted odometry.
        Refused by the EKF: `here` and the fit itself."""
        measured = geo.planar_pose(fit @ geo.se2(*here))
        now = self.port.base_fix(measured, base_fix_covariance(
            None if planar is None else planar.covariance, measured, target[:3]))
        if now is None:
            self.say("the base's estimate refused the fit (beyond its covariance): the "
                     "grasp is moved instead", 0.5)
            return here, fit
        # the daemon writes `pose` before each tick; the stages after this one may run in
        # this same tick and must not plan from the pose before the fix
        self.bb.set("pose", now)
        self.bb.set("fixed_at", now)
        return now, geo.remaining_fix(fit, here, now)

    def _reobserve(self) -> Script:
        """Wrist views of the model's centre from here, then the fit in a worker; when the
        fit is refused, once more with the views aimed where the object was seen
        (PartialCloud.object_centre, docs/f3.md §7). The fit (T, line) or a line saying
        why there is none."""
        points, _ = self.bb.get("cloud")
        centre = np.asarray(points, float).mean(axis=0)
        out = yield from self._look(centre)
        if isinstance(out, str):
            return out
        t, line, seen, fit = out
        if t is not None:
            return t, line, fit
        if seen is None:
            return f"no view registration: {line}"
        self.say(f"{line}; second look where the object was seen", 0.5)
        again = yield from self._look(np.asarray(seen, float))
        if isinstance(again, str):
            return f"{line}; second look: {again}"
        t2, line2, _, fit2 = again
        if t2 is None:
            return f"no view registration: {line}; second look: {line2}"
        return t2, f"second look: {line2}", fit2

    def _look(self, centre: np.ndarray) -> Script:
        """Flies the re-observation views of `centre` (map), takes an image at each and
        fits them in a worker: (T or None, line, seen) or a line saying why not."""
        s = self.settings
        points, normals = self.bb.get("cloud")
        arm = arm_in_map(self)
        views = geo.views_in_reach(centre, arm, s.tool_from_camera, s.arm_model,
                                   s.correct_views, (s.orbit_min_distance, s.orbit_distance),
                                   floor=float(centre[2]) + s.orbit_floor,
                                   table=s.table_footprint, path_from=s.home)
        logging.getLogger("behaviors").info("correct: %d views at %s", len(views),
                                            np.round(centre, 3).tolist())
        if len(views) < 3:
            return f"no view registration ({len(views)} views in reach)"
        shots = []
        for i, view in enumerate(views):
            self.say(f"re-observing: view {i + 1}/{len(views)}", 0.5 * i / len(views))
            yield from move(self, s.home, "between re-observation views")
            out = yield self.port.arm_move(view.joints, s.move_timeout)
            if not out.ok:
                continue
            reached = out.value if out.value is not None else view.joints
            shot = yield self.port.capture(s.camera_timeout)
            frame = self.require(shot, "camera_failed", f"re-observation image {i + 1}")
            shots.append((frame, geo.camera_pose(reached, arm, s.tool_from_camera,
                                                 s.arm_model)))
        yield from move(self, s.home, "fold after re-observing")
        if len(shots) < 3:
            return f"no view registration ({len(shots)} images)"
        table_z = (float(s.table_footprint.center[2]) if s.table_footprint is not None
                   else float(np.min(np.asarray(points)[:, 2])))
        cov = np.asarray(self.get("pose_cov", np.zeros(9)), float).reshape(3, 3)
        floor = np.diag([s.prior_floor ** 2, s.prior_floor ** 2, s.prior_floor_angle ** 2])
        prior = object_prior(cov + floor, pose_of(self), np.asarray(points, float).mean(axis=0))
        # the object's shift is fitted, its turn held to the odometry's: a partial model
        # seen from another side pins its turn weakly (fits of 4–9° where the simulated
        # base had turned by under 2°), and a turn of 2° moves the pads on a 12 cm object
        # by 2 mm while a shift moves them all the way
        prior[0, :] = prior[:, 0] = 0.0
        prior[0, 0] = CORRECT_TURN_SIGMA ** 2
        job = ProcessJob(reobserve_correction, [f.image for f, _ in shots],
                         shots[0][0].intrinsics, np.stack([c for _, c in shots]), points,
                         normals, table_z, tuple(float(v) for v in centre), s.correct_roi,
                         prior, name="correct")
        out = yield job
        if not out.ok:
            return f"no view registration: {out.message}"
        return out.value


def grasp_span(pose: np.ndarray, cloud: tuple[np.ndarray, np.ndarray] | None,
               hand: Gripper, planned: float) -> float:
    """The model's extent (m) along the grasp's closing axis between the pads (the points
    within the pads' footprint, grasp frame |y| ≤ pad_width / 2, |z| ≤ pad_length / 2),
    at most the planned width: the planner's width is counted in voxels (7 mm), up to
    one voxel more than the object between the pads."""
    if cloud is None or len(cloud[0]) == 0:
        return planned
    local = (np.asarray(cloud[0], float) - pose[:3, 3]) @ pose[:3, :3]
    half_w, half_l = hand.pad_width / 2, hand.pad_length / 2
    inside = (np.abs(local[:, 1]) <= half_w) & (np.abs(local[:, 2]) <= half_l) & \
        (np.abs(local[:, 0]) <= planned / 2 + 0.01)
    if inside.sum() < 10:
        return planned
    x = local[inside, 0]
    return float(min(planned, np.percentile(x, 99.5) - np.percentile(x, 0.5)))


class Approach(Stage):
    """Opens the gripper fully (checked on its encoder), moves to the pre-grasp (backed
    off `approach` m along the approach axis), then along the approach line to the grasp
    pose."""

    stage = "approach"
    keys = {"grasp": R, "pose": R, "excluded": W}

    def script(self) -> Script:
        s = self.settings
        grasp: PlannedGrasp = self.bb.get("grasp")
        arm = arm_in_map(self)
        q_pre = geo.solve(geo.backed_off(grasp.pose, s.approach), arm, s.arm_model,
                          grasp.joints)
        q_at = geo.solve(grasp.pose, arm, s.arm_model, grasp.joints)
        if q_pre is None or q_at is None:
            self.bb.set("excluded", [*self.get("excluded", []), grasp.pose])
            here = pose_of(self)
            logging.getLogger("behaviors").info("approach: grasp at %s",
                                                np.round(grasp.pose[:3, 3], 4).tolist())
            raise self.fail("unreachable", "the grasp is out of the arm's reach from where "
                            f"the base stands ({here[0]:.3f}, {here[1]:.3f}, {here[2]:.3f}), "
                            f"pre-grasp {'reached' if q_pre is not None else 'not reached'}")
        out = yield self.port.arm_gripper(False, s.move_timeout)
        self.require(out, "arm_failed", "open the gripper")
        fraction = yield from _holding(self)
        if fraction < s.open_fraction:
            raise self.fail("arm_failed", f"the gripper did not open fully ({fraction:.2f} "
                            "open): not approaching with a half-open hand")
        self.say("pre-grasp", 0.3)
        yield from move(self, q_pre, "pre-grasp")
        self.say("grasp pose", 0.7)
        yield from move_along(self, geo.backed_off(grasp.pose, s.approach), grasp.pose, arm,
                               q_pre, "grasp pose")


class BackOff(Stage):
    """Recovery after a refused pose: back to the pre-grasp of the current grasp (or
    home when that is out of reach), before re-correcting and approaching again."""

    stage = "approach"
    keys = {"grasp": R, "pose": R}

    def script(self) -> Script:
        s = self.settings
        grasp: PlannedGrasp = self.bb.get("grasp")
        q = geo.solve(geo.backed_off(grasp.pose, 2 * s.approach), arm_in_map(self),
                      s.arm_model, grasp.joints)
        self.say("backing off", 0.0)
        yield from move(self, s.home if q is None else q, "back off")


def _holding(stage: Stage) -> Script:
    """Yield until a state sample newer than now arrives; returns the open fraction."""
    state = stage.port.arm_state() or {}
    seq = state.get("seq", -1)
    out = yield _FreshState(stage, seq)
    return float(stage.require(out, "arm_failed", "gripper state"))


class _FreshState:
    """Pending until the arm node publishes a state after `seq`: value = open fraction."""

    def __init__(self, stage: Stage, seq: int) -> None:
        self.stage, self.seq, self.progress, self.message = stage, seq, 0.0, ""
        self._n = 0

    def done(self) -> bool:
        state = self.stage.port.arm_state() or {}
        return state.get("seq", -1) > self.seq + 1

    def outcome(self) -> Outcome:
        state = self.stage.port.arm_state() or {}
        return Outcome(True, float(state.get("gripper", {}).get("open_fraction", 0.0)))

    def cancel(self) -> None:
        pass


class CloseGripper(Stage):
    """Closes the gripper and checks by its encoder that something is held: an empty close
    excludes the grasp, re-opens, backs off and fails (grasp_empty) so the tree re-plans."""

    stage = "grasp"
    keys = {"grasp": R, "pose": R, "excluded": W, "holding": W}

    def script(self) -> Script:
        s = self.settings
        out = yield self.port.arm_gripper(True, s.move_timeout)
        self.require(out, "arm_failed", "close the gripper")
        fraction = yield from _holding(self)
        if fraction <= s.empty_fraction:
            grasp: PlannedGrasp = self.bb.get("grasp")
            self.bb.set("excluded", [*self.get("excluded", []), grasp.pose])
            self.say(f"gripper closed empty ({fraction:.2f} open): backing off", 0.5)
            yield self.port.arm_gripper(False, s.move_timeout)
            try:  # straight back out along the approach, as it came in
                yield from move_along(self, np.asarray(grasp.pose, float),
                                      geo.backed_off(grasp.pose, s.approach), arm_in_map(self),
                                      grasp.joints, "back off")
            except StageFailed as exc:
                if exc.code != "unreachable":
                    raise
            raise self.fail("grasp_empty", f"the gripper closed on nothing ({fraction:.2f} "
                            "open): the grasp is excluded from re-planning")
        self.bb.set("holding", True)
        self.say(f"holding ({fraction:.2f} open)", 1.0)


def lift_heights(lift: float) -> tuple[float, ...]:
    """The heights (m) the object is lifted to and lowered from, highest first: the planned
    `lift`, or less where the arm has no room above (down to `MIN_LIFT`, which the plan
    asks the arm to reach)."""
    return tuple(h for h in (lift, 0.07, 0.05, MIN_LIFT) if h <= lift) or (lift,)


class Lift(Stage):
    """Lifts the object and checks it is still held (else grasp_slipped, grasp excluded)."""

    stage = "lift"
    keys = {"grasp": R, "pose": R, "excluded": W, "holding": W, "lifted": W}

    def script(self) -> Script:
        s = self.settings
        grasp: PlannedGrasp = self.bb.get("grasp")
        # the planned lift height, or less when the corrected grasp leaves the arm less
        # room above it (the carry only needs the object clear of the table)
        arm = arm_in_map(self)
        height = next((h for h in lift_heights(s.lift)
                       if geo.solve(geo.raised(grasp.pose, h), arm, s.arm_model,
                                    grasp.joints) is not None), None)
        if height is None:
            raise self.fail("unreachable", "the lift pose is out of reach")
        # straight up in short moves: one joint move runs every motor at its own speed and
        # swings the hand (and the pads under the object) through the table's top
        lifted = geo.raised(grasp.pose, height)
        yield from move_along(self, np.asarray(grasp.pose, float), lifted, arm, grasp.joints,
                              "lift")
        self.bb.set("lifted", lifted)
        fraction = yield from _holding(self)
        if fraction <= s.empty_fraction:
            self.bb.set("excluded", [*self.get("excluded", []), grasp.pose])
            self.bb.set("holding", False)
            raise self.fail("grasp_slipped", "the object slipped out of the gripper while "
                            "lifting: re-planning without this grasp")


CARRY_RADIUS = 0.30
"""m: how near the arm's axis the held object is drawn, straight and level, for a drive
to the place: the base's turns then sweep it through a small circle above the table's
top, not far out over it."""


def still_held(stage: Stage, when: str) -> Script:
    """Reads the gripper's encoder: StageFailed grasp_slipped (`holding` False) when it
    closed on nothing, `when` saying where the object was lost."""
    fraction = yield from _holding(stage)
    if fraction <= stage.settings.empty_fraction:
        stage.bb.set("holding", False)
        raise stage.fail("grasp_slipped", f"the object was lost {when} (the gripper "
                         f"closed to {fraction:.2f} open): it is no longer where the model"
                         " says; a new pick is needed")


class Carry(Stage):
    """Carries the object: where the arm reaches the place from where the base stands,
    it stays lifted; else it is drawn level towards the arm (:data:`CARRY_RADIUS`, as far
    as the arm reaches on that line; folded home only when no lift was recorded) and the
    base drives to a stance beside the place position. The gripper's encoder is read
    before and after the drive: an object lost on the way fails the task (grasp_slipped)
    instead of a place of nothing."""

    stage = "carry"
    keys = {"task": R, "pose": R, "pose_cov": R, "grasp": R, "target": R, "object_at": R,
            "map_fix": R, "lifted": R, "holding": W}

    def script(self) -> Script:
        s = self.settings
        task: PickTask = self.bb.get("task")
        lifted = self.get("lifted")
        grasp: PlannedGrasp = self.bb.get("grasp")
        if task.place is not None and lifted is not None and \
                _place_joints(self, task) is not None:
            # no fold: folded home the hand hangs the object over the base and the arm's
            # column, and the simulated box was knocked out of the pads there
            self.say("the place is within reach from here: carried at the lift height", 1.0)
            return
        if lifted is not None:
            # carried level above the table's top, drawn in as far as the arm reaches:
            # folded home the hand hangs the object over the base and the arm's column,
            # and the simulated box was knocked out of the pads there
            arm = arm_in_map(self)
            at = np.asarray(lifted, float)
            towards = arm[:2, 3] - at[:2, 3]
            reach = float(np.linalg.norm(towards))
            if reach > CARRY_RADIUS + 0.01:
                near = at.copy()
                near[:2, 3] += towards / reach * (reach - CARRY_RADIUS)
                q = geo.solve(at, arm, s.arm_model, grasp.joints)
                path, n = ([], 1) if q is None else geo.solve_line(at, near, arm,
                                                                   s.arm_model, q)
                if len(path) < n:
                    self.say(f"drawn in {len(path)} of {n} steps: carried from as near as "
                             "the arm reaches", 0.3)
                for q_step in path:
                    yield from move(self, q_step, "draw in for the carry")
            self.say("carrying the object at the lift height", 0.3)
            yield from still_held(self, "while the arm drew it in")
        else:
            yield from move(self, s.home, "carry pose")
            yield from still_held(self, "while the arm folded for the carry")
        if task.place is not None and self.port.has_base():
            if _place_joints(self, task) is not None:
                self.say("the place is within reach from here", 1.0)
                return
            here = pose_of(self)
            # first where the base stands now moved as the object is to be (the arm then
            # sets it down as it took it, where its stand is clear of the table); else the
            # stance nearest the line from the place to here from where the arm reaches the
            # place (the 5-DOF arm's reach depends on the bearing too)
            shift = _place_at(self, task)[:2] - np.asarray(
                self.get("object_at", self.bb.get("target")), float)[:2]
            moved = (here[0] + float(shift[0]), here[1] + float(shift[1]), here[2])
            table = s.table_footprint
            stance = next((st for st in [moved] if (table is None or drive_clear(st, st, table))
                           and _place_joints(self, task, st) is not None), None)
            stance = stance or next((st for turn in CARRY_TURNS
                                     for standoff in (s.standoff, *CARRY_STANDOFFS)
                                     for st in [stance_around(_place_at(self, task), here,
                                                              standoff, float(turn),
                                                              table=table)]
                                     if _place_joints(self, task, st) is not None), None)
            if stance is None:
                raise self.fail("unreachable", "no stance around the table reaches the place")
            yield from drive(self, stance, s.timeouts["carry"], "drive to the place")
            yield from still_held(self, "during the drive to the place")


def _place_at(stage: Stage, task: PickTask) -> np.ndarray:
    """The task's place (map) in the map as the robot believes it since the Correct
    stage's fit (`map_fix`: its base pose error then), so the object is set down where
    the task says, not where the drifted odometry would put it."""
    fix = np.asarray(stage.get("map_fix", np.eye(4)), float)
    return (np.linalg.inv(fix) @ np.append(np.asarray(task.place, float), 1.0))[:3]


CARRY_STANDOFFS = (0.35, 0.55, 0.65)
"""m: the other distances from the place tried for the carry's stance: the held grasp
may need the arm nearer or farther than `standoff` (a box held at its end by a grasp
taken 0.64 m from base_link)."""

CARRY_TURNS = np.array(sorted(np.radians(np.arange(-150.0, 151.0, 15.0)), key=abs))
"""rad: the turns about the place tried for the carry's stance, smallest first."""


def _place_joints(stage: Stage, task: PickTask,
                  base_pose: tuple[float, float, float] | None = None
                  ) -> tuple[np.ndarray, list[np.ndarray], np.ndarray, float] | None:
    """Joints above the place and of the waypoints straight down to it, the tool pose at
    it (map: the held grasp moved to the place, turned about the vertical as the arm
    needs), with the base at `base_pose` (default: where it stands), and the height above
    it they were found at (`lift_heights`); None when any is out of reach."""
    s = stage.settings
    grasp: PlannedGrasp = stage.bb.get("grasp")
    arm = arm_in_map(stage, base_pose)
    target = np.asarray(stage.get("object_at", stage.bb.get("target")), float)
    # the object may be set down turned about the vertical through its reference (only
    # where it stands counts): the 5-DOF arm reaches a pose only with its approach in the
    # arm's vertical plane, which turns with the bearing of the place from the arm
    from grasp.uncertainty import to_approach_plane

    for yaw in PLACE_YAWS:
        held = geo.turned_about(grasp.pose, target, float(yaw))
        at = geo.raised(geo.placed(held, target, _place_at(stage, task)), 0.005)
        # the rest of the turn (between two tried yaws) into the arm's approach plane
        fit = to_approach_plane(np.linalg.inv(arm) @ at, PLACE_YAW_STEP, PLACE_YAW_STEP)
        if not bool(fit.ok):
            continue
        at = arm @ np.asarray(fit.poses, float)
        for height in lift_heights(s.lift):  # from as high above it as the arm reaches
            q_above = geo.solve(geo.raised(at, height), arm, s.arm_model, grasp.joints)
            # the whole way down, as Place moves it, and back out after the release
            down, n = ([], 1) if q_above is None else geo.solve_line(
                geo.raised(at, height), at, arm, s.arm_model, q_above)
            if len(down) == n:
                return q_above, down, at, height
    return None


PLACE_YAW_STEP = math.radians(5.0)
PLACE_YAWS = np.array(sorted(np.arange(-math.pi, math.pi, PLACE_YAW_STEP), key=abs))
"""rad: the turns about the vertical tried for the object at the place, smallest first."""


class Place(Stage):
    """Sets the object down at the place position and lets go (nothing to do without a
    place: the robot keeps holding it)."""

    stage = "place"
    keys = {"task": R, "grasp": R, "pose": R, "target": R, "object_at": R, "map_fix": R,
            "holding": W}

    def script(self) -> Script:
        s = self.settings
        task: PickTask = self.bb.get("task")
        if task.place is None:
            self.say("no place given: holding the object", 1.0)
            return
        joints = _place_joints(self, task)
        if joints is None:
            raise self.fail("unreachable", "the place position is out of the arm's reach")
        q_above, down, at, _ = joints
        yield from move_stepwise(self, q_above, "above the place")
        # straight down in short moves (one joint move swings the object through the top),
        # on the joints found for it: re-solved after the transfer, the base's estimate
        # moved by millimetres as the arm swung and a way at the edge of the reach failed
        for q in down:
            yield from move(self, q, "place")
        q_at = down[-1]
        # a task that says placed must have held the object down to the place
        yield from still_held(self, "on the way to the place")
        out = yield self.port.arm_gripper(False, s.move_timeout)
        self.require(out, "place_failed", "release")
        self.bb.set("holding", False)
        try:
            yield from move_along(self, at, geo.backed_off(at, s.approach), arm_in_map(self),
                                  q_at, "retreat")
        except StageFailed as exc:
            if exc.code != "unreachable":
                raise
            # the object stands where it was set down: the hand backs out as far as the
            # arm reaches on the line and GoHome draws it up and folds
            self.say(f"{exc.message}: backed out as far as the arm reaches", 1.0)


class GoHome(Stage):
    """Folds the arm to its home joints, the hand drawn up first (`motions.fold_home`)."""

    stage = "home"
    keys = {"pose": R}

    def script(self) -> Script:
        yield from fold_home(self, "home")
