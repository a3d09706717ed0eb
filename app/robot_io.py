"""The daemon's side of `behaviors.ports.RobotPort`: the arm, the base and the wrist
camera through their Zenoh clients. Every motion passes the `Gate` (latched e-stop,
driver health) and a range check before it leaves; refused motions come back as a
finished failure, never as an exception in the tick thread."""

from __future__ import annotations

import json
import math
import threading
import time
import uuid
from collections.abc import Sequence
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
    def __init__(self, pending: PendingCapture) -> None:
        self.pending, self.progress, self.message = pending, 0.0, ""

    def done(self) -> bool:
        return self.pending.done()

    def outcome(self) -> Outcome:
        try:
            return Outcome(True, self.pending.result(0.0))
        except CaptureError as exc:
            return Outcome(False, None, "camera_failed", str(exc))

    def cancel(self) -> None:
        pass  # a capture moves nothing; its answer is ignored


class BaseLink:
    """The base node on its contract keys (CONTRACTS: robot/<NAME>/base/...): odometry
    (odom frame), liveliness, goto / stop / estop queries. map = odom until landmark
    updates exist (the EKF is fed by the odometry increments)."""

    MAX_V, MAX_W = 0.5, 1.0  # m/s, rad/s the daemon ever asks for

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self.session, self.prefix = session, f"robot/{robot}/base"
        self._lock = threading.Lock()
        self._odom: dict[str, Any] | None = None
        self._stamp = 0.0
        self._sub = session.declare_subscriber(f"{self.prefix}/odom", self._on_odom)

    def _on_odom(self, sample: zenoh.Sample) -> None:
        try:
            msg = json.loads(sample.payload.to_bytes())
        except (UnicodeDecodeError, json.JSONDecodeError):
            return
        with self._lock:
            self._odom, self._stamp = msg, time.monotonic()

    def odom(self) -> tuple[dict[str, Any] | None, float]:
        with self._lock:
            return self._odom, self._stamp

    def watch_alive(self, callback) -> Any:
        return self.session.liveliness().declare_subscriber(
            f"{self.prefix}/alive", lambda s: callback(s.kind == zenoh.SampleKind.PUT),
            history=True)

    def query(self, command: str, body: dict[str, Any], timeout: float) -> PendingCommand:
        rid = str(body.setdefault("id", uuid.uuid4().hex))
        pending = PendingCommand(rid, command)
        from hardware.katana.client import CommandResult

        def on_reply(reply: zenoh.Reply) -> None:
            raw = reply.ok.payload.to_bytes() if reply.ok is not None else \
                reply.err.payload.to_bytes()
            res = CommandResult.from_json(raw, rid, command)
            if reply.ok is None and res.status == "succeeded":
                res = CommandResult(rid, command, "rejected", res.error)
            pending._set(res)

        def on_done() -> None:
            pending._set(CommandResult(rid, command, "timeout", "no reply from the base node"))

        self.session.get(f"{self.prefix}/cmd/{command}",
                         zenoh.handlers.Callback(on_reply, on_done),
                         payload=json.dumps(body), encoding=JSON, timeout=timeout + 5.0)
        return pending

    def close(self) -> None:
        self._sub.undeclare()


class BasePending:
    def __init__(self, link: BaseLink, command: PendingCommand, what: str) -> None:
        self.link, self.command, self.what = link, command, what
        self.progress, self.message = 0.0, ""
        self._cancelled = False

    def done(self) -> bool:
        return self._cancelled or self.command.done()

    def outcome(self) -> Outcome:
        if self._cancelled:
            return Outcome(False, None, "canceled", f"{self.what} canceled")
        r = self.command.result(0.0)
        if r.ok:
            return Outcome(True, None)
        code = {"timeout": "driver_down"}.get(r.status, "drive_failed")
        return Outcome(False, None, code, f"{self.what} {r.status}: {r.error}")

    def cancel(self) -> None:
        if self._cancelled or self.command.done():
            return
        self._cancelled = True
        self.link.query("stop", {}, 2.0)


class RobotIO:
    """RobotPort over Zenoh clients. `base`/`camera` False: the robot has none (arm only,
    no camera) and the behaviours say so."""

    def __init__(self, session: zenoh.Session, robot: str, arm_model: ArmModel, gate: Any,
                 base: bool, camera: bool, workspace: tuple[Sequence[float], Sequence[float]]
                 | None = None) -> None:
        self.arm_model, self.gate = arm_model, gate
        self.arm = KatanaClient(session, robot)
        self.base = BaseLink(session, robot) if base else None
        self.camera = CameraClient(session, robot) if camera else None
        self.workspace = workspace
        self.map_from_odom = np.eye(3)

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
        ox, oy, oth = self._odom_from_map(x, y, theta)
        return BasePending(self.base, self.base.query(
            "goto", {"x": ox, "y": oy, "theta": oth, "timeout": timeout}, timeout), "drive")

    def _odom_from_map(self, x: float, y: float, theta: float) -> tuple[float, float, float]:
        m = np.linalg.inv(self.map_from_odom) @ np.array([x, y, 1.0])
        dth = math.atan2(self.map_from_odom[1, 0], self.map_from_odom[0, 0])
        return float(m[0]), float(m[1]), math.atan2(math.sin(theta - dth), math.cos(theta - dth))

    def base_stop(self) -> None:
        if self.base is not None:
            self.base.query("estop" if self.gate.engaged else "stop", {}, 2.0)

    # ---- camera -------------------------------------------------------------------------

    def has_camera(self) -> bool:
        return self.camera is not None

    def capture(self, timeout: float) -> Pending:
        if self.camera is None:
            return refused("camera_absent", "this robot has no camera")
        return CapturePending(self.camera.capture_async(timeout))

    # ---- all ----------------------------------------------------------------------------

    def stop_all(self) -> None:
        """Stop every motion now (any thread, never blocks)."""
        self.arm_stop()
        self.base_stop()
