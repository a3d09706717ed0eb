"""The long-running stage behaviour: each stage is a short script (a generator) that
yields `Pending` work and gets back its `Outcome`; the behaviour never blocks.

    class Lift(Stage):
        stage = "lift"
        def script(self):
            out = yield self.port.arm_move(q, timeout)
            self.require(out, "arm_failed")

py_trees' long-running pattern: `initialise` starts the script (it runs up to its first
yield: the request leaves with its id), `update` polls the pending work and feeds the
result back, `terminate(INVALID)` cancels the pending work — idempotently: a second
cancel, or a cancel after the end, does nothing.

Blackboard (one namespace per task, `Context.ns`): every stage writes `report` (its
stage, progress 0…1, message) and on failure `failure` {"code", "message", "stage"};
behaviours run on the tick thread only, so these writes are too.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Generator
from dataclasses import dataclass
from typing import Any

import py_trees
from py_trees.common import Access, Status

from .pending import Outcome, Pending
from .ports import RobotPort
from .settings import PickSettings

log = logging.getLogger("behaviors")

Script = Generator[Pending, Outcome, None]


@dataclass(frozen=True)
class Context:
    """What every behaviour of one task's tree shares: the robot, the settings and the
    blackboard namespace (e.g. "/task_ab12")."""

    port: RobotPort
    settings: PickSettings
    ns: str


@dataclass(frozen=True)
class Report:
    stage: str
    progress: float
    message: str


class StageFailed(Exception):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code, self.message = code, message


class Stage(py_trees.behaviour.Behaviour):
    """Base of the stage behaviours. Subclasses set `stage`, may declare more blackboard
    keys in `keys = {"name": Access.READ, ...}`, and implement `script()`."""

    stage = "stage"
    keys: dict[str, Access] = {}

    def __init__(self, ctx: Context, name: str | None = None) -> None:
        super().__init__(name or type(self).__name__)
        self.ctx, self.port, self.settings = ctx, ctx.port, ctx.settings
        self.bb = self.attach_blackboard_client(self.name, namespace=ctx.ns)
        for key, access in {"report": Access.WRITE, "failure": Access.WRITE, **self.keys}.items():
            self.bb.register_key(key=key, access=access)
        self._script: Script | None = None
        self._pending: Pending | None = None
        self._base_progress = 0.0
        self.cancels = 0  # how many times pending work was really cancelled (tests)

    # ---- for subclasses --------------------------------------------------------------

    def script(self) -> Script:
        raise NotImplementedError
        yield  # pragma: no cover

    def say(self, message: str, progress: float | None = None) -> None:
        if progress is not None:
            self._base_progress = min(max(progress, 0.0), 1.0)
        self.feedback_message = message
        self.bb.set("report", Report(self.stage, self._base_progress, message))

    def require(self, outcome: Outcome, code: str | None = None, what: str = "") -> Any:
        """The outcome's value, or a StageFailed with the outcome's code (or `code`)."""
        if outcome.ok:
            return outcome.value
        text = f"{what}: {outcome.message}" if what else outcome.message
        raise StageFailed(outcome.code or code or f"{self.stage}_failed", text)

    def fail(self, code: str, message: str) -> StageFailed:
        return StageFailed(code, message)

    def get(self, key: str, default: Any = None) -> Any:
        try:
            return self.bb.get(key)
        except KeyError:
            return default

    # ---- py_trees ----------------------------------------------------------------------

    def initialise(self) -> None:
        self._pending = None
        self._base_progress = 0.0
        self.say("starting", 0.0)
        self._started = time.monotonic()
        self._script = self.script()
        self._status_after_advance = self._advance(None)

    def update(self) -> Status:
        first = getattr(self, "_status_after_advance", None)
        if first is not None:
            self._status_after_advance = None
            if first != Status.RUNNING or self._pending is None:
                return first
        if self._pending is None:
            return Status.RUNNING if self._script is not None else Status.FAILURE
        msg = getattr(self._pending, "message", "")
        frac = getattr(self._pending, "progress", 0.0)
        if (msg and msg != self.feedback_message) or frac > self._base_progress:
            self.say(msg or self.feedback_message, max(self._base_progress, frac))
        if not self._pending.done():
            return Status.RUNNING
        outcome = self._pending.outcome()
        self._pending = None
        return self._advance(outcome)

    def _advance(self, value: Outcome | None) -> Status:
        assert self._script is not None
        try:
            self._pending = self._script.send(value)  # type: ignore[arg-type]
            return Status.RUNNING
        except StopIteration:
            self._script = None
            self.say("done", 1.0)
            return Status.SUCCESS
        except StageFailed as exc:
            return self._failed(exc.code, exc.message)
        except Exception as exc:  # noqa: BLE001 - a bug in a stage fails the task, named
            log.exception("stage %s raised", self.stage)
            return self._failed("internal_error", f"{type(exc).__name__}: {exc}")

    def _failed(self, code: str, message: str) -> Status:
        self._script = None
        self.bb.set("failure", {"code": code, "message": message, "stage": self.stage})
        self.say(message)
        log.info("stage %s failed: %s (%s)", self.stage, message, code)
        return Status.FAILURE

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self.cancel()
        self._status_after_advance = None

    def cancel(self) -> None:
        """Cancel the pending work if any (idempotent)."""
        pending, self._pending = self._pending, None
        script, self._script = self._script, None
        if pending is not None and not pending.done():
            self.cancels += 1
            pending.cancel()
        if script is not None:
            script.close()


class StageTimeout(py_trees.decorators.Timeout):
    """Timeout that records `failure` = {"code": "timeout", ...} when it fires."""

    def __init__(self, ctx: Context, stage: str, child: py_trees.behaviour.Behaviour,
                 duration: float) -> None:
        super().__init__(f"Timeout {stage} ({duration:g} s)", child, duration)
        self.stage = stage
        self.bb = self.attach_blackboard_client(self.name, namespace=ctx.ns)
        self.bb.register_key(key="failure", access=Access.WRITE)

    def update(self) -> Status:
        status = super().update()
        if status == Status.FAILURE and self.feedback_message == "timed out":
            self.bb.set("failure", {"code": "timeout", "stage": self.stage,
                                    "message": f"{self.stage} took longer than "
                                               f"{self.duration:g} s"})
        return status
