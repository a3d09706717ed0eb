"""Work that a behaviour started and polls: a command sent to a node, a computation in a
worker thread or process. Everything here is safe to poll from the tick thread without
blocking, and `cancel()` is idempotent (a second cancel, or a cancel after the end, does
nothing).

    job = ProcessJob(plan_fn, args)         # starts at once
    job.done(); job.progress; job.message   # poll
    job.outcome()                           # Outcome(ok, value, code, message) once done
    job.cancel()                            # stop it (idempotent, never blocks)
"""

from __future__ import annotations

import multiprocessing
import threading
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol


@dataclass(frozen=True)
class Outcome:
    """How a piece of work ended: `ok`; its `value`; on failure an error `code` (the task
    interface's codes, e.g. "model_failed") and a one-line `message`."""

    ok: bool
    value: Any = None
    code: str | None = None
    message: str = ""


class Failed(Exception):
    """Raised by a job's function to end with a named error `code` and a message."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code, self.message = code, message


class Pending(Protocol):
    progress: float
    message: str

    def done(self) -> bool: ...

    def outcome(self) -> Outcome: ...

    def cancel(self) -> None: ...


Progress = Callable[[float, str], None]
"""progress(fraction 0…1, message) — called by a job's function as it goes."""


class Finished:
    """A pending that is already over (e.g. a step that needs no device)."""

    def __init__(self, outcome: Outcome) -> None:
        self._outcome, self.progress, self.message = outcome, 1.0, outcome.message

    def done(self) -> bool:
        return True

    def outcome(self) -> Outcome:
        return self._outcome

    def cancel(self) -> None:
        pass


def _run(fn: Callable[..., Any], args: tuple[Any, ...], say: Progress,
         cancelled: threading.Event | None) -> Outcome:
    try:
        value = fn(*args, say, cancelled) if cancelled is not None else fn(*args, say)
        return Outcome(True, value)
    except Failed as exc:
        return Outcome(False, None, exc.code, exc.message)
    except Exception as exc:  # noqa: BLE001 - a worker's crash becomes a named failure
        last = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return Outcome(False, None, "internal_error", last)


class ThreadJob:
    """`fn(*args, progress, cancelled_event)` in a daemon thread. Cancel sets the event
    (the function should look at it between steps); the job is done at once for the
    caller, whatever the function still does."""

    def __init__(self, fn: Callable[..., Any], *args: Any, name: str = "job") -> None:
        self.progress, self.message = 0.0, ""
        self._cancelled = threading.Event()
        self._lock = threading.Lock()
        self._outcome: Outcome | None = None
        self._thread = threading.Thread(target=self._main, args=(fn, args), daemon=True,
                                        name=name)
        self._thread.start()

    def _say(self, fraction: float, message: str) -> None:
        self.progress, self.message = min(max(float(fraction), 0.0), 1.0), message

    def _main(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> None:
        out = _run(fn, args, self._say, self._cancelled)
        with self._lock:
            if self._outcome is None:
                self._outcome = out

    def done(self) -> bool:
        return self._outcome is not None

    def outcome(self) -> Outcome:
        assert self._outcome is not None, "outcome() before done()"
        return self._outcome

    def cancel(self) -> None:
        with self._lock:
            if self._outcome is None:
                self._outcome = Outcome(False, None, "canceled", "canceled")
        self._cancelled.set()


def _child(conn: Any, fn: Callable[..., Any], args: tuple[Any, ...]) -> None:
    def say(fraction: float, message: str) -> None:
        conn.send(("progress", float(fraction), str(message)))

    try:
        conn.send(("outcome", _run(fn, args, say, None)))
        conn.close()
    except (BrokenPipeError, EOFError, OSError):
        pass  # the job was cancelled: nobody listens any more


class ProcessJob:
    """`fn(*args, progress)` in a separate (spawned) process, so that a long numpy /
    pycolmap computation never holds the daemon's GIL: the tree keeps ticking at its rate.
    `fn` and its arguments must be picklable (module-level function, arrays, dataclasses).
    Cancel terminates the process; a reaper thread joins it."""

    _context = multiprocessing.get_context("spawn")

    def __init__(self, fn: Callable[..., Any], *args: Any, name: str = "job") -> None:
        self.progress, self.message = 0.0, "starting worker"
        self._outcome: Outcome | None = None
        self._conn, child = self._context.Pipe(duplex=False)
        self._proc = self._context.Process(target=_child, args=(child, fn, args), name=name,
                                           daemon=True)
        self._proc.start()
        child.close()

    def _drain(self) -> None:
        try:
            while self._outcome is None and self._conn.poll():
                msg = self._conn.recv()
                if msg[0] == "progress":
                    self.progress, self.message = min(max(msg[1], 0.0), 1.0), msg[2]
                else:
                    self._outcome = msg[1]
                    self._reap()
        except (EOFError, OSError):
            if self._outcome is None:
                self._outcome = Outcome(False, None, "internal_error",
                                        f"worker process ended (exit code {self._proc.exitcode})")
                self._reap()

    def done(self) -> bool:
        if self._outcome is None:
            self._drain()
        return self._outcome is not None

    def outcome(self) -> Outcome:
        assert self.done(), "outcome() before done()"
        assert self._outcome is not None
        return self._outcome

    def _reap(self) -> None:
        proc, conn = self._proc, self._conn

        def reap() -> None:
            proc.join(5.0)
            if proc.is_alive():
                proc.kill()
                proc.join(2.0)
            conn.close()

        threading.Thread(target=reap, daemon=True, name="job-reaper").start()

    def cancel(self) -> None:
        if self._outcome is not None:
            return
        self._outcome = Outcome(False, None, "canceled", "canceled")
        try:
            self._proc.terminate()
        except (OSError, ValueError, AttributeError):
            pass
        self._reap()
