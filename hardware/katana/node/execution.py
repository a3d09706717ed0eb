"""Running validated arm commands on the driver and naming their outcome.

`Executor.run(cmd, reader)` calls the driver for one `ArmCommand` and returns an
`Outcome` (nodekit): status "succeeded" | "stopped" | "failed" | "rejected" with a
machine `code` and a one-line `error`. Every exception becomes an outcome (an unexpected
one is logged and reported as `internal`): a command never ends a worker thread.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from hardware.nodekit.server import SUCCEEDED, Outcome

from ..arm import Katana, Reader
from ..errors import (
    CommandRefused,
    DeviceLost,
    FirmwareError,
    KatanaError,
    LinkError,
    MotorCrashed,
    MoveAborted,
    MoveTimeout,
    NotCalibrated,
    StopUnconfirmed,
    TargetOutOfRange,
)
from .requests import ArmCommand

log = logging.getLogger(__name__)

# exception type → failure code, most specific first
FAILURES: tuple[tuple[type[BaseException], str], ...] = (
    (MotorCrashed, "crashed"),
    (NotCalibrated, "not_calibrated"),
    (CommandRefused, "refused"),
    (MoveTimeout, "timeout"),
    (DeviceLost, "device_lost"),
    (StopUnconfirmed, "stop_unconfirmed"),
    (FirmwareError, "firmware_error"),
    (LinkError, "link_error"),
    (KatanaError, "device_error"),
)


__all__ = ["FAILURES", "SUCCEEDED", "Executor", "Outcome", "outcome_of"]


def outcome_of(error: BaseException, abort_reason: str | None = None) -> Outcome:
    """The outcome of a command that raised `error`."""
    text = " ".join(f"{type(error).__name__}: {error}".split())
    if isinstance(error, MoveAborted):
        return Outcome("stopped", "stopped", abort_reason or text)
    if isinstance(error, TargetOutOfRange | ValueError):
        return Outcome("rejected", "out_of_range", text)
    for kind, code in FAILURES:
        if isinstance(error, kind):
            return Outcome("failed", code, text)
    log.error("unexpected %s in an arm command", type(error).__name__, exc_info=error)
    return Outcome("failed", "internal", f"internal error: {text}")


class Executor:
    """Runs commands on `arm`; `abort_reason()` names why a motion was stopped."""

    def __init__(self, arm: Katana, abort_reason: Callable[[], str | None]) -> None:
        self.arm, self._abort_reason = arm, abort_reason

    def run(self, cmd: ArmCommand, reader: Reader | None = None) -> Outcome:
        try:
            self._call(cmd, reader)
        except Exception as e:  # noqa: BLE001 - every failure becomes an outcome
            return outcome_of(e, self._abort_reason())
        return SUCCEEDED

    def _call(self, cmd: ArmCommand, reader: Reader | None) -> None:
        arm, t = self.arm, cmd.timeout
        if cmd.command == "move":
            arm.move_joints(cmd.joints, timeout=t, reader=reader)
        elif cmd.command == "trajectory":
            arm.follow_trajectory(cmd.times, cmd.points, cmd.velocities, timeout=t, reader=reader)
        elif cmd.command == "gripper":
            arm.gripper(cmd.close, timeout=t, reader=reader)
        elif cmd.command == "calibrate":
            arm.calibrate(**({"timeout": t} if t else {}))
        elif cmd.command == "motors":
            (arm.motors_on if cmd.on else arm.motors_off)()
        elif cmd.command == "recover":
            arm.recover()
        else:
            raise ValueError(f"the executor does not run {cmd.command!r}")
