"""What the behaviours need from the robot, as a protocol: the daemon (app.robot_io)
implements it over the drivers' Zenoh clients, tests may implement it over anything real.
Every method returns at once; motions come back as `Pending` (behaviors.pending).
Every motion passes the daemon's gate (latched e-stop, driver liveliness, range checks)
before it leaves."""

from __future__ import annotations

from typing import Any, Protocol

from numpy.typing import ArrayLike

from hardware.katana.model import ArmModel

from .pending import Pending


class RobotPort(Protocol):
    arm_model: ArmModel

    def arm_state(self) -> dict[str, Any] | None:
        """The arm node's latest state message (docs/API.md), None before the first."""

    def arm_move(self, joints: ArrayLike, timeout: float) -> Pending:
        """Move to joints (5, rad). Outcome value: the joints reached."""

    def arm_gripper(self, close: bool, timeout: float) -> Pending: ...

    def arm_stop(self) -> None:
        """Stop the arm now (never refused, never blocks)."""

    def has_base(self) -> bool: ...

    def base_goto(self, pose: tuple[float, float, float], timeout: float) -> Pending:
        """Drive the base to (x, y, θ) in map (m, rad)."""

    def base_stop(self) -> None: ...

    def base_fix(self, pose: tuple[float, float, float], covariance: ArrayLike
                 ) -> tuple[float, float, float] | None:
        """Correct the base's pose estimate (the EKF) with a measurement of its pose in map
        (x, y, θ; 3×3 covariance, m², rad²): the estimate after it (between the two, as
        their covariances weigh them), or None when the estimate refuses it (its
        innovation beyond the χ² gate) or there is no base."""

    def has_camera(self) -> bool: ...

    def capture(self, timeout: float) -> Pending:
        """One wrist-camera image; value: hardware.camera.client.Frame."""
