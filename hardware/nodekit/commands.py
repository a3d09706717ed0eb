"""Serving commands: a bounded worker pool and idempotency by request id (the JSON
replies are `common.queries`).

- `WorkerPool(workers, backlog)`: at most `workers` commands run at once and `backlog`
  wait; `submit` returns False when both are full (the caller answers `busy`). A job's
  exception is logged and never ends a worker.
- `RequestLedger(history)`: the same request id is executed once. A repeat while the
  first still runs waits for its result; a repeat afterwards gets the recorded result
  again (the last `history` finished ids are kept); the same id for another command is a
  conflict.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

log = logging.getLogger(__name__)
Answer = Callable[[dict[str, Any], bool], None]  # (result body, ok)


class WorkerPool:
    """A fixed set of daemon threads serving a bounded queue of jobs."""

    def __init__(self, workers: int, backlog: int, name: str = "node-worker") -> None:
        if workers < 1 or backlog < 0:
            raise ValueError("a pool needs ≥ 1 worker and a backlog ≥ 0")
        # unbounded queue: the semaphore bounds what is running plus what waits
        self._jobs: queue.Queue[tuple[Callable[..., Any], tuple[Any, ...]] | None] = queue.Queue()
        self._slots = threading.BoundedSemaphore(workers + backlog)
        self._threads = [
            threading.Thread(target=self._work, daemon=True, name=f"{name}-{i}")
            for i in range(workers)
        ]
        for th in self._threads:
            th.start()

    def submit(self, fn: Callable[..., Any], *args: Any) -> bool:
        """Queue `fn(*args)`; False (nothing queued) when the pool is full."""
        if not self._slots.acquire(blocking=False):
            return False
        self._jobs.put((fn, args))
        return True

    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            fn, args = job
            try:
                fn(*args)
            except Exception:  # noqa: BLE001 - a job must never end a worker
                log.exception("job %s failed", getattr(fn, "__name__", fn))
            finally:
                self._slots.release()

    def close(self, timeout: float = 2.0) -> None:
        """Let queued jobs finish (up to `timeout` s per worker), then end the workers."""
        for _ in self._threads:
            self._jobs.put(None)
        for th in self._threads:
            th.join(timeout)


class Begin(Enum):
    NEW = "new"  # run it, then call finish()
    WAITING = "waiting"  # the same id is running: its answer will be sent to this caller too
    DONE = "done"  # answered at once with the recorded result
    CONFLICT = "conflict"  # the id was used for another command


@dataclass
class _Entry:
    command: str
    result: tuple[dict[str, Any], bool] | None = None
    waiters: list[Answer] = field(default_factory=list)


class RequestLedger:
    """Idempotency by request id over a bounded history of finished requests."""

    def __init__(self, history: int = 256) -> None:
        self._history = max(history, 1)
        self._lock = threading.Lock()
        self._entries: OrderedDict[str, _Entry] = OrderedDict()

    def begin(self, rid: str, command: str, answer: Answer) -> Begin:
        """Register request `rid` for `command`; see `Begin` for what the caller does."""
        with self._lock:
            entry = self._entries.get(rid)
            if entry is None:
                self._entries[rid] = _Entry(command)
                return Begin.NEW
            if entry.command != command:
                return Begin.CONFLICT
            if entry.result is None:
                entry.waiters.append(answer)
                return Begin.WAITING
            body, ok = entry.result
        answer(body, ok)
        return Begin.DONE

    def finish(self, rid: str, body: dict[str, Any], ok: bool, record: bool = True) -> None:
        """The result of `rid`: answer every waiting repeat; keep it for later repeats
        (`record`), or forget the id (a `busy` rejection: the same id may be sent again)."""
        with self._lock:
            entry = self._entries.get(rid)
            if entry is None:
                return
            waiters, entry.waiters = entry.waiters, []
            if record:
                entry.result = (body, ok)
                self._entries.move_to_end(rid)
                self._evict()
            else:
                del self._entries[rid]
        for answer in waiters:
            try:
                answer(body, ok)
            except Exception:  # noqa: BLE001 - one bad waiter must not starve the others
                log.exception("answering a repeated request %s failed", rid)

    def _evict(self) -> None:
        finished = [k for k, e in self._entries.items() if e.result is not None]
        for key in finished[: max(len(finished) - self._history, 0)]:
            del self._entries[key]

    def __len__(self) -> int:
        with self._lock:
            return len(self._entries)


