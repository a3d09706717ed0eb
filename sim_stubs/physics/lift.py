"""The lift-and-shake protocol: does a planned grasp hold the object? (docs/method.md)

One :class:`LiftScene` per object placement: the table, the object (free body), the hand
(:func:`sim_stubs.physics.hand.hand_mjcf`, a mocap palm with force-limited fingers) parked
out of the way. :meth:`LiftScene.settle` lets the object come to rest and returns its pose
(world frame, the table z = 0): the pose the robot's cloud is made of. :meth:`LiftScene.lift`
then runs one grasp from that same settled state:

1. the hand at the pregrasp, ``approach_distance`` back along the approach, open to the
   approach opening: any contact there is a *collision at pregrasp*; a hand box below the
   table at the pregrasp or the grasp *hits the table* (a real arm could not go there);
2. a straight approach along +z to the grasp pose (0.4 s);
3. close with the force limit (0.6 s);
4. lift 10 cm (1 s), hold (0.3 s);
5. shake: ±2 cm at 2 Hz along x, then along y (2 cycles each), hold (0.3 s).

Outcome: *held* when the object ends ≥ 7 cm above where it lay and touches a pad; *firm*
when, moreover, it moved less than 5 mm and 5° in the hand between the end of closing and
the end of the shake; otherwise *slipped* (held) or *dropped*.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from grasp.config import HandGeometry
from grasp.hand import hand_boxes, lowest_point
from sim_stubs.physics.hand import finger_travel, hand_mjcf, hand_names
from sim_stubs.physics.mjcf import scene_xml
from sim_stubs.physics.objects import PhysObject, object_mjcf
from sim_stubs.physics.parts import quat_about
from sim_stubs.physics.view import pose_matrix

Array = NDArray[np.float64]

LIFT_HEIGHT = 0.10
HELD_HEIGHT = 0.07
FIRM_SHIFT = 0.005
FIRM_TURN = math.radians(5.0)
LABELS = ("firm", "slipped", "dropped", "collision at pregrasp", "hits table", "no grasp")
"""Outcome labels; the first two count as success (held)."""


@dataclass(frozen=True)
class LiftOutcome:
    label: str
    held: bool
    firm: bool
    shift: float
    """How far the object moved in the hand (m) after closing; NaN when not lifted."""
    turn: float
    """How far it turned in the hand (rad) after closing; NaN when not lifted."""
    height: float
    """The object's rise at the end (m)."""


def _quat(r: Array) -> Array:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r).reshape(-1))
    return q


def _smooth(s: float) -> float:
    return s * s * (3 - 2 * s)


class LiftScene:
    """The table, ``obj`` placed at (x, y) turned by ``yaw`` (rad), and the hand.

    ``squeeze``: force limit per finger (N); ``friction``: µ of object, pads and table.
    """

    def __init__(self, obj: PhysObject, *, xy: tuple[float, float] = (0.0, 0.0),
                 yaw: float = 0.0, hand: HandGeometry | None = None, squeeze: float = 25.0,
                 friction: float = 0.8, timestep: float = 0.002) -> None:
        import mujoco

        self.hand = hand or HandGeometry()
        self.names = hand_names("hand")
        pieces = [object_mjcf(obj, "object", (xy[0], xy[1], 0.0005), quat_about("z", yaw),
                              friction=friction),
                  hand_mjcf(self.hand, name="hand", squeeze=squeeze, friction=friction)]
        self.model = mujoco.MjModel.from_xml_string(
            scene_xml(*pieces, timestep=timestep, table_friction=friction))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._obj_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
        target = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, self.names.target)
        self._mocap = int(m.body_mocapid[target])
        free = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{self.names.body}/free")
        self._hand_qpos = int(m.jnt_qposadr[free])
        self._hand_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, self.names.body)
        self._hand_dof = int(m.jnt_dofadr[free])
        self._hand_geoms = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g)
                            for g in self.names.geoms}
        self._pads = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in self.names.pads}
        self._obj_geoms = set(np.flatnonzero(m.geom_bodyid == self._obj_body).tolist())
        self._table = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table")
        self._joints = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
                        for j in self.names.joints]
        self._settled: tuple[Array, Array] | None = None

    # --- state ----------------------------------------------------------------------------
    def object_pose(self) -> Array:
        """4×4 world_from_object (m)."""
        return pose_matrix(self.data.xpos[self._obj_body], self.data.xquat[self._obj_body])

    def _hand_pose(self) -> Array:
        """The hand body's pose (world_from_hand), not its target's."""
        return pose_matrix(self.data.xpos[self._hand_body], self.data.xquat[self._hand_body])

    def _target_pose(self) -> Array:
        return pose_matrix(self.data.mocap_pos[self._mocap], self.data.mocap_quat[self._mocap])

    def _set_hand(self, pose: Array) -> None:
        self.data.mocap_pos[self._mocap] = pose[:3, 3]
        self.data.mocap_quat[self._mocap] = _quat(pose[:3, :3])

    def _place_hand(self, pose: Array) -> None:
        """Teleport the hand and its target to ``pose``, at rest."""
        self._set_hand(pose)
        self.data.qpos[self._hand_qpos:self._hand_qpos + 3] = pose[:3, 3]
        self.data.qpos[self._hand_qpos + 3:self._hand_qpos + 7] = _quat(pose[:3, :3])
        self.data.qvel[self._hand_dof:self._hand_dof + 6] = 0.0

    def _run(self, seconds: float, path=None) -> None:
        import mujoco

        steps = max(1, int(round(seconds / self.model.opt.timestep)))
        for k in range(steps):
            if path is not None:
                self._set_hand(path((k + 1) / steps))
            mujoco.mj_step(self.model, self.data)

    def settle(self, seconds: float = 0.8) -> Array:
        """Let the object come to rest; returns (and keeps, for every lift) its pose."""
        import mujoco

        mujoco.mj_resetData(self.model, self.data)
        self._place_hand(pose_matrix((0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0)))
        mujoco.mj_forward(self.model, self.data)
        self._run(seconds)
        self._settled = (self.data.qpos.copy(), self.data.qvel.copy() * 0.0)
        return self.object_pose()

    def _restore(self) -> None:
        import mujoco

        if self._settled is None:
            self.settle()
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self._settled[0]
        self.data.qvel[:] = self._settled[1]

    def _touching(self, hand_geoms: set[int], others: set[int], depth: float) -> bool:
        d = self.data
        for c in d.contact[: d.ncon]:
            pair = {int(c.geom1), int(c.geom2)}
            if pair & hand_geoms and pair & others and c.dist < -depth:
                return True
        return False

    def _hand_lowest(self, pose: Array, opening: float) -> float:
        """Lowest z (m) of the hand's boxes (grasp.hand's) at ``pose``, open to ``opening``."""
        return float(lowest_point(pose[None], hand_boxes(self.hand, opening))[0])

    # --- the protocol -----------------------------------------------------------------------
    def lift(self, grasp_pose: ArrayLike, width: float) -> LiftOutcome:
        """Run the protocol for one grasp (4×4 grasp frame in the world, docs/method.md)."""
        import mujoco

        grasp = np.asarray(grasp_pose, dtype=float)
        self._restore()
        start_z = float(self.data.xpos[self._obj_body][2])
        h = self.hand
        opening = h.approach_opening(width)
        pre = grasp.copy()
        pre[:3, 3] -= h.approach_distance * grasp[:3, 2]
        if min(self._hand_lowest(pre, opening), self._hand_lowest(grasp, width)) < -0.001:
            return LiftOutcome("hits table", False, False, math.nan, math.nan, 0.0)
        travel = finger_travel(h, opening)
        for j in self._joints:
            self.data.qpos[j] = travel
        self.data.ctrl[:] = travel
        self._place_hand(pre)
        mujoco.mj_forward(self.model, self.data)
        if self._touching(self._hand_geoms, self._obj_geoms | {self._table}, 0.0005):
            return LiftOutcome("collision at pregrasp", False, False, math.nan, math.nan, 0.0)

        def line(a: Array, b: Array):
            return lambda s: _offset(a, _smooth(s) * (b[:3, 3] - a[:3, 3]))

        self._run(0.4, line(pre, grasp))
        self.data.ctrl[:] = h.max_opening / 2
        self._run(0.6)
        hand0 = self._target_pose()
        rel0 = np.linalg.inv(self._hand_pose()) @ self.object_pose()
        up = _offset(hand0, np.array([0.0, 0.0, LIFT_HEIGHT]))
        self._run(1.0, line(hand0, up))
        self._run(0.3)
        for axis in (0, 1):
            shift = np.zeros(3)

            def shake(s: float, axis=axis, shift=shift) -> Array:
                shift[axis] = 0.02 * math.sin(2 * math.pi * 2.0 * s)  # 2 cycles in 1 s
                return _offset(up, shift)

            self._run(1.0, shake)
        self._set_hand(up)
        self._run(0.3)
        rise = float(self.data.xpos[self._obj_body][2]) - start_z
        held = rise >= HELD_HEIGHT and self._touching(self._pads, self._obj_geoms, -0.002)
        rel = np.linalg.inv(self._hand_pose()) @ self.object_pose()
        moved = float(np.linalg.norm(rel[:3, 3] - rel0[:3, 3]))
        cos = np.clip((np.trace(rel0[:3, :3].T @ rel[:3, :3]) - 1) / 2, -1.0, 1.0)
        turn = float(math.acos(cos))
        firm = held and moved < FIRM_SHIFT and turn < FIRM_TURN
        label = "firm" if firm else "slipped" if held else "dropped"
        return LiftOutcome(label, held, firm, moved, turn, rise)


def _offset(pose: Array, shift: Array) -> Array:
    out = pose.copy()
    out[:3, 3] = pose[:3, 3] + shift
    return out
