"""The named failures of the Katana driver. Every one derives from `KatanaError`;
`TargetOutOfRange` is also a `ValueError` (bad input, found before anything is sent)."""

from __future__ import annotations

from collections.abc import Sequence


class KatanaError(Exception):
    """Base of every error the Katana driver raises."""


class LinkError(KatanaError):
    """A failed exchange on the serial link (retried by the transport)."""


class DeviceTimeout(LinkError):
    """No reply byte arrived within the read timeout (the arm is silent or unplugged)."""


class ShortReply(LinkError):
    """Some reply bytes arrived, but fewer than the command's fixed reply length."""


class BadCrc(LinkError):
    """The reply's CRC-16/ARC does not match its payload (corrupted frame)."""


class BadEcho(LinkError):
    """The reply does not echo the command letter: a stale or foreign frame."""


class DeviceLost(KatanaError):
    """The port itself failed (unplugged adapter, closed pty, dropped TCP connection):
    not retried; the port must be reopened (`Katana.reopen`)."""


class BadPortUrl(KatanaError, ValueError):
    """The serial URL cannot be opened by any pyserial handler (e.g. ``foo://x``)."""


class FirmwareError(KatanaError):
    """The firmware answered with its error frame (byte 192, 3 bytes) and, on request,
    its error text: `code` (−1 … −13, 0 when the text was unavailable), `axis` (motor, 0
    if none), `command` (the refused command byte), `text` (ASCII)."""

    def __init__(self, code: int, text: str, axis: int = 0, command: int = 0) -> None:
        self.code, self.text, self.axis, self.command = code, text, axis, command
        super().__init__(f"firmware error {code} on command {command:#04x} axis {axis}: {text}")


class CommandRefused(KatanaError):
    """The arm answered a command with ok = 0."""


class NotCalibrated(CommandRefused):
    """The arm refused motion because it is not calibrated (run `calibrate` first)."""


class MotorCrashed(KatanaError):
    """One or more motors report a crash (msf 40, collision); `motors` are 1-based."""

    def __init__(self, motors: Sequence[int]) -> None:
        self.motors = tuple(motors)
        super().__init__(
            f"motor crash (collision) on motor(s) {', '.join(map(str, self.motors))}; "
            "recover() unblocks them"
        )


class StopUnconfirmed(KatanaError):
    """`stop()` tried every motor but could not confirm that `motors` (1-based) stand
    still (their freeze was not acknowledged or their read-back kept failing/moving)."""

    def __init__(self, motors: Sequence[int], detail: str = "") -> None:
        self.motors = tuple(motors)
        super().__init__(
            f"stop not confirmed for motor(s) {', '.join(map(str, self.motors))}"
            + (f": {detail}" if detail else "")
        )


class MoveTimeout(KatanaError):
    """A move did not finish within its timeout (the arm was then stopped)."""


class MoveAborted(KatanaError):
    """A move was stopped on request (stop(), a watchdog) before it finished."""


class TargetOutOfRange(KatanaError, ValueError):
    """A target lies outside the arm model's limits; raised before anything is sent."""
