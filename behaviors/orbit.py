"""The orbit: the wrist camera flown around the target from stances around the table
(docs/app.md "The pick tree", "Orbit"). Frames: map (REP-105), m and rad."""

from __future__ import annotations

import math

import numpy as np
from py_trees.common import Access

from . import geometry as geo
from .motions import arm_in_map, arrived, drive, move, pose_of
from .orbit_plan import plan_orbit
from .pending import ProcessJob
from .stage import Script, Stage
from .stances import stance_around

R, W = Access.READ, Access.WRITE


class Orbit(Stage):
    """Flies the wrist camera around the target: from each stance the views the arm
    really takes (`geometry.views_in_reach`), one image each, tagged with the camera
    pose from the joints reached. Each new round (after a failed model) asks for
    `more_views` times as many views from the same stances.

    The stances, chosen once per task: with a base and a known table, those around the
    table whose views together see the target from the most sides (`orbit_plan`, in a
    worker: about 10 s of geometry); with a base and no table, on a circle about the
    target `orbit_stances` rad from the bearing the first round started from; without a
    base, where the arm stands."""

    stage = "orbit"
    keys = {"target": R, "pose": R, "pose_cov": R, "orbit_round": W, "orbit_stances": W,
            "orbit_cov": W, "images": W}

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
        if len(images) < s.min_views:
            raise self.fail("orbit_unreachable", f"only {len(images)} images taken from "
                            f"{len(stances)} stance(s) (at least {s.min_views} needed)")
        yield from move(self, s.home, "fold after the orbit")
        self.bb.set("images", images)
        # the model inherits the base's error at the views: PlanGrasp counts what comes after
        cov = self.get("pose_cov")
        self.bb.set("orbit_cov", None if cov is None or not self.port.has_base() else
                    np.asarray(cov, float).reshape(3, 3).tolist())
        self.say(f"{len(images)} images", 1.0)
