"""Running validated base commands on the driver and naming their outcome.

`Outcome` (nodekit): status "succeeded" | "stopped" | "failed" | "rejected", a machine
`code`, a one-line `error`, and for goto the final pose (`extra`). Every exception
becomes an outcome: a command never ends a worker thread. `goto` drives `goto.step` on
every SIP, reports progress, and stops the base on stall, timeout, link loss or an abort.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

from hardware.nodekit.server import SUCCEEDED, Outcome

from ..driver import PioneerBase
from ..errors import BaseError, LinkLost, Stalled
from ..geometry import compose, relative
from ..goto import GotoGains, remaining_path, step
from .requests import BaseCommand

log = logging.getLogger(__name__)
PROGRESS_PERIOD = 0.2  # s between goto progress events


__all__ = ["PROGRESS_PERIOD", "SUCCEEDED", "Executor", "Outcome", "outcome_of"]


def outcome_of(error: BaseException) -> Outcome:
    text = " ".join(f"{type(error).__name__}: {error}".split())
    if isinstance(error, Stalled):
        return Outcome("failed", "stalled", text)
    if isinstance(error, LinkLost):
        return Outcome("failed", "device_lost", text)
    if isinstance(error, BaseError):
        return Outcome("failed", "device_error", text)
    log.error("unexpected %s in a base command", type(error).__name__, exc_info=error)
    return Outcome("failed", "internal", f"internal error: {text}")


class Executor:
    """Runs commands on `base`. `abort` is set (with `abort_reason()`) to stop a goto."""

    def __init__(
        self,
        base: PioneerBase,
        abort: threading.Event,
        abort_reason: Callable[[], str | None],
        gains: GotoGains | None = None,
        sample_timeout: float = 2.0,
    ) -> None:
        self.base, self._abort, self._abort_reason = base, abort, abort_reason
        self.gains = gains or GotoGains()
        self.sample_timeout = sample_timeout

    def run(self, cmd: BaseCommand, progress: Callable[[dict[str, Any]], None]) -> Outcome:
        try:
            if cmd.command == "stop":
                self.base.stop()
            elif cmd.command == "estop":
                self.base.estop()
            elif cmd.command == "motors":
                self.base.motors(bool(cmd.on))
            else:
                return self._goto(cmd, progress)
            return SUCCEEDED
        except Exception as e:  # noqa: BLE001 - named in the reply
            return outcome_of(e)

    def _goto(self, cmd: BaseCommand, progress: Callable[[dict[str, Any]], None]) -> Outcome:
        base, gains = self.base, self.gains
        assert cmd.goal is not None
        if not base.state().motors_enabled:
            return Outcome(
                "rejected", "motors_off", 'motors are off: enable them with cmd/motors {"on": true}'
            )
        o = base.wait_odometry(0, self.sample_timeout)
        start = o.pose
        goal = compose(start, cmd.goal)
        total = max(remaining_path(start, goal, gains), 1e-9)
        dist = math.hypot(cmd.goal[0], cmd.goal[1])
        turns = math.pi + abs(cmd.goal[2])
        timeout = cmd.timeout or 10.0 + 3.0 * (dist / gains.v_max + turns / gains.w_max)
        deadline = time.monotonic() + timeout
        phase, seq, last_report = "face", o.seq, 0.0

        def result(status: str, code: str | None, error: str | None) -> Outcome:
            latest = base.odometry() or o
            left = relative(latest.pose, goal)
            extra = {
                "pose": list(latest.pose),
                "goal": list(goal),
                "remaining": [left[0], left[1], left[2]],
                "frame": "odom",
            }
            return Outcome(status, code, error, extra)

        try:
            while True:
                if self._abort.is_set():
                    base.stop()
                    return result("stopped", "stopped", self._abort_reason() or "aborted")
                o = base.wait_odometry(seq, self.sample_timeout)
                seq = o.seq
                if base.state().stalled:
                    base.stop()
                    return result("failed", "stalled", "the base stalled during goto")
                s = step(o.pose, goal, phase, gains)
                phase = s.phase
                if phase == "done":
                    base.set_velocity(0.0, 0.0)
                    return result("succeeded", None, None)
                if time.monotonic() > deadline:
                    base.stop()
                    return result("failed", "timeout", f"goal not reached within {timeout:.1f} s")
                base.set_velocity(s.v, s.w)
                now = time.monotonic()
                if now - last_report >= PROGRESS_PERIOD:
                    last_report = now
                    progress({"progress": max(0.0, 1.0 - s.remaining / total), "phase": phase})
        except BaseError as e:
            try:
                base.stop()
            except BaseError:
                pass
            out = outcome_of(e)
            return result(out.status, out.code, out.error)
