"""The daemon's side of `behaviors.ports.RobotPort`: the arm, the base and the wrist
camera through their Zenoh clients. Every motion passes the `Gate` (latched e-stop,
driver health) and a range check before it leaves; refused motions come back as a
finished failure, never as an exception in the tick thread."""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import zenoh
from numpy.typing import ArrayLike

from behaviors.pending import Finished, Outcome, Pending
from hardware.camera.client import CameraClient, CaptureError, PendingCapture
from hardware.katana.client import KatanaClient, PendingCommand
from hardware.katana.errors import TargetOutOfRange
from hardware.katana.model import ArmModel

JSON = zenoh.Encoding.APPLICATION_JSON
ARM_CODES = {"rejected": "arm_refused", "failed": "arm_failed", "stopped": "stopped",
             "timeout": "driver_down"}


def refused(code: str, message: str) -> Finished:
    return Finished(Outcome(False, None, code, message))


class ArmPending:
    """An arm command in flight; cancel sends the arm's stop once (idempotent)."""

    def __init__(self, arm: KatanaClient, command: PendingCommand, what: str) -> None:
        self.arm, self.command, self.what = arm, command, what
        self.progress, self.message = 0.0, ""
        self._cancelled = False

    def done(self) -> bool:
        return self._cancelled or self.command.done()

    def outcome(self) -> Outcome:
        if self._cancelled:
            return Outcome(False, None, "canceled", f"{self.what} canceled")
        r = self.command.result(0.0)
        if r.ok:
            return Outcome(True, r.joints)
        code = ARM_CODES.get(r.status, "arm_failed")
        return Outcome(False, r.joints, code, f"{self.what} {r.status}: {r.error}")

    def cancel(self) -> None:
        if self._cancelled or self.command.done():
            return
        self._cancelled = True
        self.arm.send_async("stop", {})


class CapturePending:
    """A capture in flight; `on_frame(frame)` is called once with a good image (e.g. to
    publish it on `camera/image` for a UI)."""

    def __init__(self, pending: PendingCapture, on_frame: Callable[[Any], None] | None = None
                 ) -> None:
        self.pending, self.progress, self.message = pending, 0.0, ""
        self.on_frame, self._told = on_frame, False

    def done(self) -> bool:
        return self.pending.done()

    def outcome(self) -> Outcome:
        try:
            frame = self.pending.result(0.0)
        except CaptureError as exc:
            return Outcome(False, None, "camera_failed", str(exc))
        if self.on_frame is not None and not self._told:
            self._told = True
            self.on_frame(frame)
        return Outcome(True, frame)

    def cancel(self) -> None:
        pass  # a capture moves nothing; its answer is ignored


POSE_GATE = 16.27
"""χ² (3 degrees of freedom, 99.9 %): a pose measurement whose innovation exceeds it is
refused by the EKF (a wrong fit), the estimate kept."""


def _odom_pose(msg: dict[str, Any]) -> tuple[float, float, float] | None:
    """The odometry pose (x, y, θ in odom) a message carries, or None."""
    try:
        pose = (float(msg["x"]), float(msg["y"]), float(msg["theta"]))
    except (KeyError, TypeError, ValueError):
        return None
    return pose if all(math.isfinite(v) for v in pose) else None


class BaseLink:
    """The base node through hardware.base.client.BaseClient, plus the pose in map: the
    EKF (hardware.base.ekf) started at the configured map pose and predicted with every
    odometry increment and corrected by pose measurements (`RobotIO.base_fix`: the pick's
    fits of the object seen from the base to its model). Odometry
    arrives in Zenoh's thread and is queued; `pump()` (tick thread) feeds the EKF."""

    MAX_GOAL = 10.0  # m: the farthest relative goal the daemon ever sends

    def __init__(self, session: zenoh.Session, robot: str,
                 start: tuple[float, float, float]) -> None:
        from hardware.base.client import BaseClient
        from hardware.base.ekf import BasePoseEKF

        self.client = BaseClient(session, robot)
        self.ekf = BasePoseEKF(np.asarray(start, float), np.diag([1e-4, 1e-4, 1e-4]))
        self._inbox: deque[dict[str, Any]] = deque(maxlen=1000)
        self._last: tuple[dict[str, Any], float] | None = None
        self.lost = 0  # odometry messages that never arrived (their motion is not lost)
        self.client.on_odom(self._on_odom)

    def _on_odom(self, msg: dict[str, Any]) -> None:
        self._inbox.append(msg)

    def pump(self) -> None:
        """Feed the queued odometry increments to the EKF (tick thread). The increment is
        taken between the odometry poses of consecutive messages received, not from each
        message's own `delta`: a message lost on the way (Zenoh drops puts under
        congestion) would otherwise lose its motion for good."""
        from hardware.base.geometry import relative

        while self._inbox:
            msg = self._inbox.popleft()
            pose = _odom_pose(msg)
            last = None if self._last is None else _odom_pose(self._last[0])
            if self._last is not None:
                if pose is not None and last is not None:
                    self.ekf.predict(np.asarray(relative(last, pose), float))
                else:
                    delta = msg.get("delta")
                    if isinstance(delta, list) and len(delta) == 3:
                        self.ekf.predict(np.asarray(delta, float))
                seq, before = msg.get("seq"), self._last[0].get("seq")
                if isinstance(seq, int) and isinstance(before, int) and seq > before + 1:
                    self.lost += seq - before - 1
            self._last = (msg, time.monotonic())

    def odom(self) -> tuple[dict[str, Any] | None, float]:
        return (None, 0.0) if self._last is None else self._last

    def pose(self) -> tuple[tuple[float, float, float], list[float]]:
        m = self.ekf.mean
        return (float(m[0]), float(m[1]), float(m[2])), \
            [float(v) for v in self.ekf.covariance.ravel()]

    def watch_alive(self, callback) -> Any:
        return self.client.watch_alive(callback)

    def close(self) -> None:
        self.client.close()


class BasePending:
    """Motors on, then the goto (relative goal in base_link); cancel stops the base."""

    def __init__(self, link: BaseLink, goal: tuple[float, float, float], timeout: float
                 ) -> None:
        self.link, self.goal, self.timeout = link, goal, timeout
        self.progress, self.message = 0.0, "motors on"
        self._cancelled = False
        self.command = link.client.send_async("motors", {"on": True}, 10.0)
        self._goto = False

    def done(self) -> bool:
        if self._cancelled:
            return True
        if not self.command.done():
            return False
        if not self._goto and self.command.result(0.0).ok:
            self._goto, self.message = True, "driving"
            x, y, th = self.goal
            self.command = self.link.client.send_async(
                "goto", {"x": x, "y": y, "theta": th}, self.timeout)
            return False
        return True

    def outcome(self) -> Outcome:
        if self._cancelled:
            return Outcome(False, None, "canceled", "drive canceled")
        r = self.command.result(0.0)
        if r.ok and self._goto:
            return Outcome(True, r.body.get("pose"))
        code = {"timeout": "driver_down"}.get(r.status, "drive_failed")
        return Outcome(False, None, code, f"base {r.command} {r.status}: {r.error}")

    def cancel(self) -> None:
        if self._cancelled or (self.command.done() and self._goto):
            return
        self._cancelled = True
        self.link.client.send_async("stop", {}, 5.0)


class RobotIO:
    """RobotPort over Zenoh clients. `base`/`camera` False: the robot has none (arm only,
    no camera) and the behaviours say so."""

    def __init__(self, session: zenoh.Session, robot: str, arm_model: ArmModel, gate: Any,
                 base: bool, camera: bool, workspace: tuple[Sequence[float], Sequence[float]]
                 | None = None, base_start: tuple[float, float, float] = (0.0, 0.0, 0.0)
                 ) -> None:
        self.arm_model, self.gate = arm_model, gate
        self.arm = KatanaClient(session, robot)
        self.base = BaseLink(session, robot, base_start) if base else None
        self.camera = CameraClient(session, robot) if camera else None
        self.workspace = workspace
        self.on_frame: Callable[[Any], None] | None = None  # every image a stage captured

    def close(self) -> None:
        self.arm.close()
        if self.base is not None:
            self.base.close()

    # ---- arm ----------------------------------------------------------------------------

    def arm_state(self) -> dict[str, Any] | None:
        return self.arm.state(timeout=0.0)

    def arm_move(self, joints: ArrayLike, timeout: float) -> Pending:
        block = self.gate.blocked("arm")
        if block:
            return refused(*block)
        try:
            q = self.arm_model.check_joints(joints)
        except TargetOutOfRange as exc:
            return refused("out_of_range", f"arm target refused before sending: {exc}")
        if q.shape != (5,):
            return refused("out_of_range", "arm target must be 5 joint angles")
        return ArmPending(self.arm, self.arm.send_async(
            "move", {"joints": [float(v) for v in q]}, timeout), "arm move")

    def arm_gripper(self, close: bool, timeout: float) -> Pending:
        block = self.gate.blocked("arm")
        if block:
            return refused(*block)
        return ArmPending(self.arm, self.arm.send_async(
            "gripper", {"action": "close" if close else "open"}, timeout), "gripper")

    def arm_stop(self) -> None:
        self.arm.send_async("stop", {})

    # ---- base ---------------------------------------------------------------------------

    def has_base(self) -> bool:
        return self.base is not None

    def base_goto(self, pose: tuple[float, float, float], timeout: float) -> Pending:
        if self.base is None:
            return refused("drive_failed", "this robot has no base")
        block = self.gate.blocked("base")
        if block:
            return refused(*block)
        x, y, theta = (float(v) for v in pose)
        if not all(math.isfinite(v) for v in (x, y, theta)):
            return refused("out_of_range", "base goal must be finite")
        if self.workspace is not None:
            lo, hi = self.workspace
            if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]):
                return refused("out_of_workspace", f"base goal ({x:.2f}, {y:.2f}) m is "
                               "outside the workspace")
        (px, py, pth), _ = self.base.pose()
        dx, dy = x - px, y - py
        c, sn = math.cos(pth), math.sin(pth)
        rel = (c * dx + sn * dy, -sn * dx + c * dy,
               math.atan2(math.sin(theta - pth), math.cos(theta - pth)))
        if math.hypot(rel[0], rel[1]) > BaseLink.MAX_GOAL:
            return refused("out_of_range", f"base goal {math.hypot(*rel[:2]):.1f} m away is "
                           f"beyond the {BaseLink.MAX_GOAL:g} m the daemon drives at once")
        return BasePending(self.base, rel, timeout)

    def base_fix(self, pose: tuple[float, float, float], covariance: ArrayLike
                 ) -> tuple[float, float, float] | None:
        if self.base is None or not self.base.ekf.update_pose(
                np.asarray(pose, float), np.asarray(covariance, float), gate=POSE_GATE):
            return None
        return self.base.pose()[0]

    def base_state(self) -> dict[str, Any] | None:
        """The base node's latest state (battery V, motors, stall bits), None without one."""
        return None if self.base is None else self.base.client.state(timeout=0.0)

    def base_stop(self) -> None:
        if self.base is not None:
            self.base.client.send_async("estop" if self.gate.engaged else "stop", {}, 5.0)

    # ---- camera -------------------------------------------------------------------------

    def has_camera(self) -> bool:
        return self.camera is not None

    def capture(self, timeout: float) -> Pending:
        if self.camera is None:
            return refused("camera_absent", "this robot has no camera")
        return CapturePending(self.camera.capture_async(timeout), self.on_frame)

    # ---- all ----------------------------------------------------------------------------

    def stop_all(self) -> None:
        """Stop every motion now (any thread, never blocks)."""
        self.arm_stop()
        self.base_stop()
