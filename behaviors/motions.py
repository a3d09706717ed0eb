"""The motions every stage of the pick is made of: where the base stands, driving it
around the table, moving the arm (one move, or the tool along a straight line). Each is
a generator for a `Stage` script (it yields pending work; docs/app.md "The pick tree").
Frames: base poses (x, y, θ) in map (m, rad); tool poses 4×4 in map."""

from __future__ import annotations

import math

import numpy as np

from . import geometry as geo
from .stage import Script, Stage
from .work import drive_route


def pose_of(stage: Stage) -> tuple[float, float, float]:
    """The base pose the daemon last wrote (map; the origin without a base)."""
    pose = stage.get("pose")
    return (0.0, 0.0, 0.0) if pose is None else (float(pose[0]), float(pose[1]), float(pose[2]))


def arm_in_map(stage: Stage, base_pose: tuple[float, float, float] | None = None) -> np.ndarray:
    """The arm frame in map with the base at `base_pose` (default: where it is)."""
    s = stage.settings
    return geo.map_from_arm(base_pose or pose_of(stage), s.base_from_plate, s.arm_model)


def arrived(here: tuple[float, float, float], stance: tuple[float, float, float],
             distance: float = 0.02, angle: float = 0.03) -> bool:
    """Whether the base at `here` already stands at `stance` (within m, rad)."""
    return math.hypot(stance[0] - here[0], stance[1] - here[1]) < distance and \
        abs(math.remainder(stance[2] - here[2], 2 * math.pi)) < angle


def drive(stage: Stage, goal: tuple[float, float, float], timeout: float, what: str
           ) -> Script:
    """Drive the base to `goal` (map) in straight lines around the known table
    (`work.drive_route`, its clearances grown by 2σ of the EKF's position: the base
    stands up to centimetres from where it believes); StageFailed drive_failed if a leg
    does not succeed."""
    cov = np.asarray(stage.get("pose_cov", np.zeros(9)), float).reshape(3, 3)
    sigma = math.sqrt(max(float(np.linalg.eigvalsh(cov[:2, :2]).max()), 0.0))
    route = drive_route(pose_of(stage), goal, stage.settings.table_footprint,
                        uncertainty=2.0 * sigma)
    for i, pose in enumerate(route):
        if len(route) > 1:
            stage.say(f"{what}: leg {i + 1}/{len(route)} to ({pose[0]:.2f}, {pose[1]:.2f})",
                      i / len(route))
        out = yield stage.port.base_goto(pose, timeout)
        stage.require(out, "drive_failed", what)


def move_along(stage: Stage, start: np.ndarray, end: np.ndarray, arm: np.ndarray,
                q_start, what: str, step: float = 0.015) -> Script:
    """Move the tool from pose `start` to `end` (map, same orientation) along the line in
    moves of at most `step` m: a Katana move runs every motor at its own speed, so one
    long move leaves the line (docs/sim.md); each waypoint solved on the last one's
    branch. StageFailed unreachable, before any move, when a waypoint has no IK
    solution."""
    path, n = geo.solve_line(start, end, arm, stage.settings.arm_model, q_start, step)
    if len(path) < n:  # refused before it moves
        raise stage.fail("unreachable", f"{what}: waypoint {len(path) + 1}/{n} out of reach")
    for q in path:
        yield from move(stage, q, what)


FOLD_RISE = (0.08, 0.05, 0.03)
"""m: how far the hand is first drawn straight up before a fold home, the most the arm
reaches first."""


def fold_home(stage: Stage, what: str) -> Script:
    """The arm home, the hand first drawn straight up from where it stands (FK of the
    joints it last reported): from a grasp or pre-grasp low over the table the fold is one
    joint move whose motors run at their own speeds, and the wrist motor swept the fingers
    11 mm into the table's top (a motor crash) in the simulated robot."""
    from hardware.katana.kinematics import forward


    s = stage.settings
    q = (stage.port.arm_state() or {}).get("joints")
    if q is not None and len(q) == 5:
        arm = arm_in_map(stage)
        tool = arm @ forward(np.asarray(q, float), s.arm_model)
        for rise in FOLD_RISE:
            up = geo.raised(tool, rise)
            if geo.solve(up, arm, s.arm_model, q) is None:
                continue
            path, _ = geo.solve_line(tool, up, arm, s.arm_model, q)
            for q_step in path:  # as far up the line as the arm reaches
                yield from move(stage, q_step, f"{what}: hand up")
            break
    yield from move(stage, s.home, what)


JOINT_STEP = 0.08
"""rad: the largest joint change of one move in `move_stepwise`."""


def move_stepwise(stage: Stage, joints, what: str, step: float = JOINT_STEP) -> Script:
    """Move the arm from the joints it last reported to `joints` in moves that change no
    joint by more than `step` rad: the Katana runs every motor at its own speed, so one
    long move carries a held object along a path off the joint-space line between the
    two (the lower of two nearby poses may swing through the table)."""
    q0 = (stage.port.arm_state() or {}).get("joints")
    target = np.asarray(joints, float)
    if q0 is None or len(q0) != len(target):
        yield from move(stage, target, what)
        return
    q0 = np.asarray(q0, float)
    n = max(1, int(math.ceil(float(np.abs(target - q0).max()) / step)))
    for k in range(1, n + 1):
        yield from move(stage, q0 + (target - q0) * k / n, what)


def move(stage: Stage, joints, what: str) -> Script:
    """Yield one arm move; StageFailed with the arm's code if it does not succeed."""
    out = yield stage.port.arm_move(joints, stage.settings.move_timeout)
    stage.require(out, "arm_failed", what)
