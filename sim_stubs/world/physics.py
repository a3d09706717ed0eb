"""The world's physics: one MuJoCo model stepped from the robot's joint states, reporting
what the hand and the arm touch (docs/sim.md, "Collisions", "Time and determinism").

:class:`World` knows nothing about emulators: :meth:`World.advance` moves the kinematic
robot (base pose, arm joints) linearly from the last inputs to new ones over the elapsed
simulated time, sets the gripper's force-limited servo and steps the physics. The report
says how far the fingers really are apart, whether each pad touches the object and which
robot parts touch the table or the object outside a grasp. Given the same configuration
and the same inputs, the world evolves identically (MuJoCo is deterministic on one
thread).

Frames: everything in ``map`` (the MuJoCo world frame), m, rad; quaternions (w, x, y, z).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .arm import SHOULDER_HEIGHT, wrap
from .config import WorldConfig
from .mjcf import GRIPPER, build_model, hand_names

CRASH_DEPTH = 0.001
"""m: a robot part this deep in the table is a collision."""
CRASH_FORCE = 2.0
"""N: … or pressing this hard on it."""
OBJECT_CRASH_DEPTH = 0.0002
"""m: a robot part this deep in the object (outside a grasp) is a collision: a touch that
could push the object or tip it over."""
OBJECT_CRASH_FORCE = 0.3
"""N: … or pressing this hard on it (enough to tip a 150 g box 60 mm tall)."""
GRASP_NORMAL_COS = math.cos(math.radians(45.0))
"""A pad contact counts as grasping when its normal is within 45° of the closing axis."""
PAD_LOOKAHEAD = 0.004
"""m: how far the pads look for the object they are closing on."""
TOUCH = 1e-4
"""m: a pad this close to the object touches it."""
CHECK_EVERY = 5
"""Physics steps between two contact checks (10 ms at the default 2 ms step)."""
SQUEEZE_TARGET = 0.0
"""m: half-opening target of squeezing fingers (closed: the force limit decides)."""

# geom roles
_OTHER, _TABLE, _FLOOR, _OBJECT, _ARM, _BASE, _PAD1, _PAD2, _HAND = range(9)
_ROBOT_ROLES = (_ARM, _BASE, _PAD1, _PAD2, _HAND)
_HAND_ROLES = (_PAD1, _PAD2, _HAND)


@dataclass(frozen=True)
class Collision:
    """A robot part touching the table or the object outside a grasp: the robot geom and
    the other geom's names, depth (m, > 0 = penetration), normal force (N), the arm motor
    (0-based, 5 = gripper) whose motion drives the part into it, or None when the base's
    motion drives it; ``driven`` False when nothing moves the part into it (a resting
    contact: ``motor`` is then the most distal arm motor moving the part, None for the
    base's body)."""

    robot_geom: str
    other_geom: str
    depth: float
    force: float
    motor: int | None
    driven: bool = True


@dataclass(frozen=True)
class StepReport:
    """What happened during one :meth:`World.advance`: simulated time (s) at its end, the
    real gap between the pads (m), whether pad 1 / pad 2 touch the object (at the end),
    the pads' gaps to the object (m, None: farther than their margin), the collisions
    seen during it (deepest per robot geom)."""

    time: float
    opening: float
    pad_contact: tuple[bool, bool]
    pad_gaps: tuple[float | None, float | None]
    collisions: tuple[Collision, ...]


def _joint_dofs(model: mujoco.MjModel, names: list[str]
                ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
    return (np.array([model.jnt_qposadr[i] for i in ids]),
            np.array([model.jnt_dofadr[i] for i in ids]))


class World:
    """The MuJoCo world of one :class:`WorldConfig`. Not thread-safe by itself: callers
    hold :attr:`lock` around :meth:`advance` and the readers when threads share it."""

    ARM_JOINTS = ["j1", "j2", "j3", "j4", "j5"]
    BASE_JOINTS = ["base_x", "base_y", "base_yaw"]

    def __init__(self, config: WorldConfig | None = None, settle: float = 0.3) -> None:
        config = config or WorldConfig()
        self.config = config
        self.obj = config.world_object()
        self.model = build_model(config)
        self.data = mujoco.MjData(self.model)
        self.lock = threading.RLock()
        m = self.model
        self._arm_q, self._arm_v = _joint_dofs(m, self.ARM_JOINTS)
        self._base_q, self._base_v = _joint_dofs(m, self.BASE_JOINTS)
        names = hand_names(GRIPPER)
        self._finger_q, self._finger_v = _joint_dofs(m, list(names.joints))
        obj_joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"object:{self.obj.name}")
        self._obj_q = int(m.jnt_qposadr[obj_joint])
        self._obj_body = int(m.jnt_bodyid[obj_joint])
        self._grip = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
                      for a in names.actuators]
        self._half_open = config.hand.max_opening / 2
        self._tool = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool")
        self._wrist_cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "wrist")
        self._roles = self._geom_roles()
        self._pads = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names.pads]
        self._object_geoms = [int(i) for i in np.flatnonzero(self._roles == _OBJECT)]
        self._motor_chain = self._motors_of_bodies()
        self._geom_names = [m.geom(i).name for i in range(m.ngeom)]
        self.time = 0.0
        self._q = np.array([0.0, math.pi / 2, -math.pi / 2 - 0.6, -0.6, 0.0])
        self._base = np.array(config.base_start, dtype=float)
        self._grip_target = config.hand.max_opening / 2
        self._grasping = False  # both pads have held the object and one is still near it
        self._write_robot(self._q, self._base, np.zeros(5), np.zeros(3))
        self._set_grip(self._grip_target)
        mujoco.mj_forward(m, self.data)
        if settle > 0:
            self.advance(settle, self._q, self._base, self._grip_target)
        self.time = 0.0

    # ---- set-up ----------------------------------------------------------------------

    def _geom_roles(self) -> NDArray[np.int64]:
        m = self.model
        roles = np.full(m.ngeom, _OTHER)
        pads = hand_names(GRIPPER).pads
        for i in range(m.ngeom):
            name = m.geom(i).name
            if m.geom_contype[i] == 0 and m.geom_conaffinity[i] == 0:
                continue
            if name.startswith("table:"):
                roles[i] = _TABLE
            elif name == "floor":
                roles[i] = _FLOOR
            elif name.startswith("object:"):
                roles[i] = _OBJECT
            elif name.startswith("base:"):
                roles[i] = _BASE
            elif name == pads[0]:
                roles[i] = _PAD1
            elif name == pads[1]:
                roles[i] = _PAD2
            elif name.startswith(f"{GRIPPER}/"):
                roles[i] = _HAND
            elif name.startswith("arm:"):
                roles[i] = _ARM
        return roles

    def _motors_of_bodies(self) -> dict[int, list[tuple[int, int]]]:
        """Body id → [(motor index, dof address)] of the arm joints (and the finger slide,
        as the gripper motor 5) that move it, proximal first."""
        m = self.model
        motor_of_joint = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n): i
                          for i, n in enumerate(self.ARM_JOINTS)}
        for n in hand_names(GRIPPER).joints:
            motor_of_joint[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] = 5
        out: dict[int, list[tuple[int, int]]] = {}
        for body in range(m.nbody):
            chain, b = [], body
            while b > 0:
                for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                    if j in motor_of_joint:
                        chain.append((motor_of_joint[j], int(m.jnt_dofadr[j])))
                b = m.body_parentid[b]
            out[body] = chain[::-1]
        return out

    # ---- stepping --------------------------------------------------------------------

    def _write_robot(self, q: NDArray[np.float64], base: NDArray[np.float64],
                     qdot: NDArray[np.float64], base_dot: NDArray[np.float64]) -> None:
        d = self.data
        d.qpos[self._arm_q], d.qvel[self._arm_v] = q, qdot
        d.qpos[self._base_q], d.qvel[self._base_v] = base, base_dot
        self._qdot, self._bdot = np.asarray(qdot, float), np.asarray(base_dot, float)

    def advance(self, t_end: float, q: ArrayLike, base: ArrayLike, grip_target: float
                ) -> StepReport:
        """Step the physics from :attr:`time` to ``t_end`` (simulated s), moving the arm
        joints linearly to ``q`` (5 ROS angles, rad) and base_link to ``base`` (x, y, θ in
        map), with the gripper servo aiming at ``grip_target`` (half opening, m; use
        :data:`SQUEEZE_TARGET` to squeeze with the force limit)."""
        q1 = np.asarray(q, dtype=float)
        b1 = np.asarray(base, dtype=float).copy()
        b1[2] = self._base[2] + float(wrap(b1[2] - self._base[2]))
        q1 = self._q + wrap(q1 - self._q)
        dt = self.model.opt.timestep
        span = t_end - self.time
        steps = int(math.floor(span / dt + 1e-9))
        self._set_grip(grip_target)
        collisions: dict[str, Collision] = {}
        if steps <= 0:
            return self._report(collisions)
        qdot, bdot = (q1 - self._q) / span, (b1 - self._base) / span
        q0, b0, t0 = self._q, self._base, self.time
        for k in range(steps):
            a = k * dt / span
            self._write_robot(q0 + a * (q1 - q0), b0 + a * (b1 - b0), qdot, bdot)
            mujoco.mj_step(self.model, self.data)
            if (k + 1) % CHECK_EVERY == 0 or k == steps - 1:
                for c in self._collisions():
                    if c.robot_geom not in collisions or c.depth > collisions[c.robot_geom].depth:
                        collisions[c.robot_geom] = c
        self.time = t0 + steps * dt
        # the robot ends at the inputs (less than one step early): its reported pose is
        # exactly the emulators'
        self._q, self._base = q1, b1
        self._write_robot(self._q, self._base, qdot, bdot)
        mujoco.mj_forward(self.model, self.data)
        return self._report(collisions)

    def _set_grip(self, half_opening: float) -> None:
        """Aim the fingers at ``half_opening`` (m from the middle; ≤ 0 squeezes)."""
        self._grip_target = half_opening
        travel = min(max(self._half_open - half_opening, 0.0), self._half_open)
        self.data.ctrl[self._grip] = travel

    def set_squeeze(self, newtons: float) -> None:
        """Each finger's force limit (N, > 0) from now on."""
        if not (math.isfinite(newtons) and newtons > 0):
            raise ValueError(f"squeeze must be a positive force in N, got {newtons!r}")
        for a in self._grip:
            self.model.actuator_forcerange[a] = (-newtons, newtons)

    def teleport(self, q: ArrayLike, base: ArrayLike) -> None:
        """Put the arm at ``q`` and base_link at ``base`` at once (no motion in between):
        for the first state read from the emulators, or to catch up after a stall."""
        self._q = np.asarray(q, dtype=float).copy()
        self._base = np.asarray(base, dtype=float).copy()
        self._write_robot(self._q, self._base, np.zeros(5), np.zeros(3))
        mujoco.mj_forward(self.model, self.data)

    def skip_to(self, t: float) -> None:
        """Declare the world at simulated time ``t`` without stepping (after a stall)."""
        self.time = max(self.time, t)

    def _report(self, collisions: dict[str, Collision]) -> StepReport:
        gaps = self.pad_gaps()
        touching = tuple(g is not None and g <= TOUCH for g in gaps)
        return StepReport(self.time, self.opening(), touching,  # type: ignore[arg-type]
                          gaps, tuple(collisions.values()))

    # ---- contacts --------------------------------------------------------------------

    def _contact_arrays(self) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64],
                                       NDArray[np.float64]]:
        d = self.data
        n = d.ncon
        c = d.contact
        return (np.asarray(c.geom1[:n]), np.asarray(c.geom2[:n]), np.asarray(c.dist[:n]),
                np.asarray(c.frame[:n, :3]))

    def pad_gaps(self) -> tuple[float | None, float | None]:
        """Gap (m) between pad 1 / pad 2 and the object along the closing axis when closer
        than :data:`PAD_LOOKAHEAD` (≤ 0: touching), else None."""
        g1, g2, dist, normal = self._contact_arrays()
        r1, r2 = self._roles[g1], self._roles[g2]
        closing = self.data.site_xmat[self._tool].reshape(3, 3)[:, 0]
        along = np.abs(normal @ closing) > GRASP_NORMAL_COS
        out: list[float | None] = []
        fromto = np.zeros(6)
        for pad, geom in ((_PAD1, self._pads[0]), (_PAD2, self._pads[1])):
            hit = (((r1 == pad) & (r2 == _OBJECT)) | ((r2 == pad) & (r1 == _OBJECT))) & along
            if hit.any():
                out.append(float(dist[hit].min()))
                continue
            best = None
            for part in self._object_geoms:
                gap = mujoco.mj_geomDistance(self.model, self.data, geom, part, PAD_LOOKAHEAD,
                                             fromto)
                if gap >= PAD_LOOKAHEAD:
                    continue
                ray = fromto[3:] - fromto[:3]
                length = float(np.linalg.norm(ray))
                if length > 1e-9 and abs(ray @ closing) / length > GRASP_NORMAL_COS:
                    best = gap if best is None else min(best, gap)
            out.append(best)
        return out[0], out[1]

    def pad_contact(self) -> tuple[bool, bool]:
        """Whether pad 1 and pad 2 touch the object with a normal along the closing axis."""
        gaps = self.pad_gaps()
        return tuple(g is not None and g <= TOUCH for g in gaps)  # type: ignore[return-value]

    def _collisions(self) -> list[Collision]:
        g1, g2, dist, normal = self._contact_arrays()
        if len(g1) == 0:
            return []
        r1, r2 = self._roles[g1], self._roles[g2]
        robot1 = np.isin(r1, _ROBOT_ROLES)
        robot2 = np.isin(r2, _ROBOT_ROLES)
        env1 = (r1 == _TABLE) | (r1 == _OBJECT)
        env2 = (r2 == _TABLE) | (r2 == _OBJECT)
        candidate = (robot1 & env2) | (robot2 & env1)
        if not candidate.any():
            return []
        # a grasp lasts from both pads holding the object until no part of the hand
        # touches it or is near it: the object turning or shifting in the closed hand (a
        # pad's contact normal tilting past 45°, the object against a finger's side, one
        # pad losing touch for a step) is still held, not a collision
        if all(self.pad_contact()):
            self._grasping = True
        elif self._grasping:
            hand = np.isin(r1, _HAND_ROLES) & (r2 == _OBJECT) | np.isin(r2, _HAND_ROLES) & (
                r1 == _OBJECT)
            if not hand.any() and all(g is None for g in self.pad_gaps()):
                self._grasping = False
        held = self._grasping
        closing = self.data.site_xmat[self._tool].reshape(3, 3)[:, 0]
        out = []
        force = np.zeros(6)
        for i in np.flatnonzero(candidate):
            robot_is_1 = bool(robot1[i])
            rg, og = (g1[i], g2[i]) if robot_is_1 else (g2[i], g1[i])
            role, other = self._roles[rg], self._roles[og]
            if other == _OBJECT:
                if role in (_PAD1, _PAD2) and abs(normal[i] @ closing) > GRASP_NORMAL_COS:
                    continue  # a pad on the object: grasping
                if held and role in _HAND_ROLES:
                    continue  # the held object resting against the hand
            mujoco.mj_contactForce(self.model, self.data, int(i), force)
            depth = -float(dist[i])
            limits = ((OBJECT_CRASH_DEPTH, OBJECT_CRASH_FORCE) if other == _OBJECT
                      else (CRASH_DEPTH, CRASH_FORCE))
            if depth < limits[0] and force[0] < limits[1]:
                continue
            towards = normal[i] if robot_is_1 else -normal[i]
            motor, driven = self._motor_for(int(rg), self.data.contact.pos[i], towards)
            out.append(Collision(self._geom_names[rg], self._geom_names[og], depth,
                                 float(force[0]), motor, driven))
        return out

    def _motor_for(self, geom: int, point: NDArray[np.float64], towards: NDArray[np.float64]
                   ) -> tuple[int | None, bool]:
        """Who drives ``geom`` at ``point`` along ``towards`` the most: (the arm motor, or
        None for the base's motion, True); when nothing pushes it there, (the most distal
        arm motor moving the part, or None for the base's body, False)."""
        body = int(self.model.geom_bodyid[geom])
        chain = self._motor_chain.get(body, [])
        jacp = np.zeros((3, self.model.nv))
        mujoco.mj_jac(self.model, self.data, jacp, None, np.asarray(point, float), body)
        movers: list[tuple[int | None, int]] = [*chain, *((None, int(d)) for d in self._base_v)]
        velocity = self.data.qvel.copy()  # the commanded motion, not the contact's reaction
        velocity[self._arm_v], velocity[self._base_v] = self._qdot, self._bdot
        push = [(float(towards @ jacp[:, dof]) * float(velocity[dof]), k)
                for k, (_, dof) in enumerate(movers)]
        best, k = max(push)
        if best > 1e-9:
            return movers[k][0], True
        return (chain[-1][0] if chain else None), False

    # ---- state -----------------------------------------------------------------------

    def opening(self) -> float:
        """Real gap between the pads (m)."""
        return float(2 * self._half_open - self.data.qpos[self._finger_q].sum())

    def held(self) -> bool:
        """Whether both pads hold the object."""
        return all(self.pad_contact())

    def arm_joints(self) -> NDArray[np.float64]:
        """The arm's joint angles now (5 ROS angles, rad)."""
        return self.data.qpos[self._arm_q].copy()

    def base_pose(self) -> tuple[float, float, float]:
        """base_link in map: x, y (m), θ (rad, wrapped to [−π, π))."""
        x, y, th = self.data.qpos[self._base_q]
        return float(x), float(y), float(wrap(th))

    def tool_pose(self) -> NDArray[np.float64]:
        """The tool (grasp) frame in map (4×4)."""
        pose = np.eye(4)
        pose[:3, :3] = self.data.site_xmat[self._tool].reshape(3, 3)
        pose[:3, 3] = self.data.site_xpos[self._tool]
        return pose

    def arm_frame_pose(self) -> NDArray[np.float64]:
        """The arm frame (joint-1 axis at shoulder height, axes of base_link) in map (4×4)."""
        body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "arm_plate")
        pose = np.eye(4)
        pose[:3, :3] = self.data.xmat[body].reshape(3, 3)
        pose[:3, 3] = self.data.xpos[body] + pose[:3, 2] * SHOULDER_HEIGHT
        return pose

    def camera_pose(self) -> NDArray[np.float64]:
        """The wrist camera in map (world_from_camera 4×4, OpenCV axes)."""
        pose = np.eye(4)
        mujoco_axes = self.data.cam_xmat[self._wrist_cam].reshape(3, 3)
        pose[:3, :3] = mujoco_axes @ np.diag([1.0, -1.0, -1.0])
        pose[:3, 3] = self.data.cam_xpos[self._wrist_cam]
        return pose

    def object_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The object's frame in map: position (3, m) and orientation (w, x, y, z)."""
        q = self.data.qpos[self._obj_q: self._obj_q + 7]
        return q[:3].copy(), q[3:].copy()

    def true_state(self, stamp: float) -> dict[str, object]:
        """The ``robot/<NAME>/sim/world`` payload (true values, map frame) at unix ``stamp``."""
        x, y, th = self.base_pose()
        pos, quat = self.object_pose()
        t = self.config.table
        return {
            "stamp": stamp,
            "base": {"x": x, "y": y, "theta": th},
            "objects": [{"name": self.obj.name, "position": pos.tolist(),
                         "orientation": quat.tolist(), "held": self.held()}],
            "table": {"center": list(t.center), "size": list(t.size)},
            "sim_time": self.time,
            "arm": {"joints": self.arm_joints().tolist(), "tool_pose": self.tool_pose().tolist(),
                    "gripper_opening": self.opening()},
        }
