"""The orbit: the wrist camera flown around the target from stances around the table
(docs/app.md "The pick tree", "Orbit"). Frames: map (REP-105), m and rad."""

from __future__ import annotations

import logging
import math

import numpy as np
from py_trees.common import Access

from . import geometry as geo
from .motions import arm_in_map, arrived, drive, move, pose_of
from .orbit_plan import plan_orbit
from .pending import ProcessJob
from .settings import table_height
from .stage import Script, Stage
from .stances import stance_around
from .work import base_fix_covariance, place_stance

R, W = Access.READ, Access.WRITE

PLACED = -1
"""The stance index of views already moved into the first placed stance's frame (the
model stage fuses them as one)."""


class Orbit(Stage):
    """Flies the wrist camera around the target: from each stance the views the arm
    really takes (`geometry.views_in_reach`), one image each, tagged with the camera
    pose from the joints reached. Each new round (after a failed model) asks for
    `more_views` times as many views from the same stances.

    The stances, chosen once per task: with a base and a known table, those around the
    table whose views together see the target from the most sides (`orbit_plan`, in a
    worker: about 10 s of geometry); with a base and no table, on a circle about the
    target `orbit_stances` rad from the bearing the first round started from; without a
    base, where the arm stands. With a base and several stances, each stance's views are
    fitted to those of the stances before as soon as they are taken (`_place`): the fit
    moves their poses into one frame and corrects the base's estimate, so the odometry's
    drift between stances (centimetres, degrees) neither splits the model nor carries
    into the next drives."""

    stage = "orbit"
    keys = {"target": R, "pose": R, "pose_cov": R, "orbit_round": W, "orbit_stances": W,
            "orbit_cov": W, "orbit_pose": W, "images": W}

    def _stances(self, target: np.ndarray) -> Script:
        """The stances of this task's orbit (computed in the first round, kept on the
        blackboard), the nearest to the base first."""
        s = self.settings
        here = pose_of(self)
        if not self.port.has_base():
            return [here]
        stances = self.get("orbit_stances")
        if stances is None:
            if s.table_footprint is not None:
                out = yield ProcessJob(plan_orbit, target, here, s.table_footprint,
                                       s.base_from_plate, s.tool_from_camera, s.arm_model,
                                       (s.orbit_min_distance, s.orbit_distance),
                                       float(target[2]) + s.orbit_floor, s.home,
                                       s.orbit_max_stances, name="orbit-plan")
                plan = self.require(out, "orbit_unreachable", "choosing the orbit stances")
                if not plan:
                    raise self.fail("orbit_unreachable", "no stance around the table from "
                                    "which the arm sees the target")
                stances = [st.pose for st in plan]
            else:
                stances = [stance_around(target, here, s.standoff, a, None)
                           for a in s.orbit_stances]
            self.bb.set("orbit_stances", stances)
        ordered, left, at = [], list(stances), here
        while left:  # a chain from where the base stands, nearest next
            nxt = min(left, key=lambda p: math.hypot(p[0] - at[0], p[1] - at[1]))
            left.remove(nxt)
            ordered.append(nxt)
            at = nxt
        return ordered

    def _place(self, k: int, target: np.ndarray, images: list, placed: dict) -> Script:
        """Stance `k`'s views, just taken, fitted to the stances placed before
        (`work.place_stance`, in a worker): on a fit, the views' poses are moved into the
        placed stances' frame (their stance becomes `PLACED`) and the base's estimate is
        corrected by the same fit (`port.base_fix`), so the next drives start from where
        the base really is relative to the object and the drift does not pile up. Without
        a fit the views keep stance `k` (the model stage tries again, or leaves them out)."""
        s = self.settings
        mine = [i for i, im in enumerate(images) if im[3] == k]
        if len(mine) < 3:
            return
        self.say(f"stance {k + 1}: placing its views")
        job = ProcessJob(place_stance,
                         [np.ascontiguousarray(images[i][1].image[..., ::-1]) for i in mine],
                         [images[i][0] for i in mine], images[mine[0]][1].intrinsics,
                         np.stack([images[i][2] for i in mine]), placed.get("points"),
                         placed.get("normals"), tuple(float(v) for v in target), 0.12,
                         table_height(s), name="stance")
        out = yield job
        if not out.ok:
            self.say(f"stance {k + 1}: not placed ({out.message})")
            return
        t, line, pts, nrm, cov = out.value
        logging.getLogger("behaviors").info("orbit stance %d: %s", k + 1, line)
        self.say(f"stance {k + 1}: {line}")
        if t is None:
            return
        for i in mine:
            name, frame, cam, _ = images[i]
            images[i] = (name, frame, t @ cam, PLACED)
        if pts is not None:
            placed["points"] = pts if "points" not in placed else np.vstack(
                [placed["points"], pts])
            placed["normals"] = nrm if "normals" not in placed else np.vstack(
                [placed["normals"], nrm])
        if np.allclose(t, np.eye(4)):
            return
        pose = geo.planar_pose(t @ geo.se2(*pose_of(self)))
        if self.port.base_fix(pose, base_fix_covariance(cov, pose, target)) is not None:
            self.say(f"stance {k + 1}: the base's estimate corrected by the fit")
        else:
            self.say(f"stance {k + 1}: the base's estimate refused the fit (beyond its "
                     "covariance): kept")

    def script(self) -> Script:
        s = self.settings
        if not self.port.has_camera():
            raise self.fail("camera_absent", "no wrist camera on this robot: cannot orbit "
                            "(the simulated world with its camera is not running)")
        rnd = int(self.get("orbit_round", 0))
        self.bb.set("orbit_round", rnd + 1)
        target = np.asarray(self.bb.get("target"), float)
        self.say(f"round {rnd + 1}: choosing the stances", 0.0)
        stances = yield from self._stances(target)
        per_stance = int(math.ceil(s.orbit_views_per_stance * s.more_views ** rnd))
        images: list = []
        placed: dict[str, np.ndarray] = {}
        yield from move(self, s.home, "home before the orbit")
        for k, stance in enumerate(stances):
            if self.port.has_base() and not arrived(pose_of(self), stance):
                if k > 0:  # the arm is still at the last view: fold it before driving
                    yield from move(self, s.home, "fold before the next stance")
                self.say(f"round {rnd + 1}: to stance {k + 1}/{len(stances)}",
                         k / len(stances))
                yield from drive(self, stance, s.timeouts["drive"], f"orbit stance {k + 1}")
            base = pose_of(self)
            arm = arm_in_map(self, base)
            views = geo.views_in_reach(target, arm, s.tool_from_camera, s.arm_model,
                                       per_stance, (s.orbit_min_distance, s.orbit_distance),
                                       floor=float(target[2]) + s.orbit_floor,
                                       table=s.table_footprint, path_from=s.home)
            for i, view in enumerate(views):
                self.say(f"round {rnd + 1}, stance {k + 1}/{len(stances)}: view {i + 1}/"
                         f"{len(views)}", (k + i / max(len(views), 1)) / len(stances))
                if i > 0:  # via home: the straight joint moves from home were checked clear
                    yield from move(self, s.home, "between orbit views")
                out = yield self.port.arm_move(view.joints, s.move_timeout)
                if not out.ok:
                    if out.code in ("arm_refused", "out_of_range"):
                        continue  # this view is lost; the others may still do
                    self.require(out, "arm_failed", f"orbit view {i + 1}")
                reached = out.value if out.value is not None else view.joints
                shot = yield self.port.capture(s.camera_timeout)
                frame = self.require(shot, "camera_failed", f"image {i + 1}")
                cam = geo.camera_pose(reached, arm, s.tool_from_camera, s.arm_model)
                images.append((f"view_{rnd}_{k}_{i:03d}.png", frame, cam, k))
            if self.port.has_base() and len(stances) > 1:
                yield from self._place(k, target, images, placed)
        if len(images) < s.min_views:
            raise self.fail("orbit_unreachable", f"only {len(images)} images taken from "
                            f"{len(stances)} stance(s) (at least {s.min_views} needed)")
        yield from move(self, s.home, "fold after the orbit")
        self.bb.set("images", images)
        # the model inherits the base's error at the views: PlanGrasp counts what comes after
        cov = self.get("pose_cov")
        self.bb.set("orbit_cov", None if cov is None or not self.port.has_base() else
                    np.asarray(cov, float).reshape(3, 3).tolist())
        # from one stance the model is in the frame of the base that stands there: a grasp
        # planned from here needs no drive and no re-correction (PlanGrasp, Correct)
        self.bb.set("orbit_pose", pose_of(self) if self.port.has_base() and len(stances) == 1
                    else None)
        self.say(f"{len(images)} images", 1.0)
