"""The arm's state stream and the device's health.

`DeviceLoop` owns the periodic reads (positions every cycle, flags when the cycle has
time left, at least every `MAX_FLAG_SKIP` cycles) and hands every `Sample` to a
callback. When the port fails (`DeviceLost`) or every read has failed for
`lost_after` s, the device is *lost*: the loop says so once (`on_lost`), keeps
publishing samples with the error, and reopens the port with exponential backoff
(`BACKOFF_FIRST` … `BACKOFF_MAX` s) until the arm answers again (`on_restored`). No
exception ends the loop. `SampleCache` lets command threads wait for the next sample
instead of polling the bus themselves.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from ..arm import ArmState, Katana, Reader
from ..errors import DeviceLost, DeviceTimeout, KatanaError

log = logging.getLogger(__name__)
MAX_FLAG_SKIP = 5
BACKOFF_FIRST = 0.2  # s
BACKOFF_MAX = 2.0  # s


@dataclass(frozen=True)
class Sample:
    """One state sample: sequence number, monotonic stamp of the encoder read (s), wall
    clock (unix s), the state (None when the read failed), monotonic stamp of the flags
    read, the error (one line) and whether the device is lost."""

    seq: int
    stamp: float
    wall: float
    state: ArmState | None
    flags_stamp: float
    error: str | None
    lost: bool = False


class SampleCache:
    """The latest sample; `wait_next` blocks until a newer one arrives."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._latest: Sample | None = None

    @property
    def latest(self) -> Sample | None:
        with self._cond:
            return self._latest

    def put(self, sample: Sample) -> None:
        with self._cond:
            self._latest = sample
            self._cond.notify_all()

    def wait_next(self, after_seq: int, timeout: float) -> Sample | None:
        """The first sample newer than `after_seq`, or None after `timeout` s."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._latest is None or self._latest.seq <= after_seq:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            return self._latest

    def reader(self, arm: Katana, since: float, stall_timeout: float) -> Reader:
        """States for `Katana.wait_for`: each call waits for the next sample; flags read
        before `since` (the command) do not count. A lost device raises DeviceLost, a
        failed read DeviceTimeout (a link error: the wait tolerates a few), a stream
        silent for `stall_timeout` s DeviceLost."""
        last = [-1]

        def read() -> ArmState:
            s = self.wait_next(last[0], stall_timeout)
            if s is None:
                raise DeviceLost(f"no arm state for {stall_timeout:.1f} s")
            last[0] = s.seq
            if s.lost:
                raise DeviceLost(s.error or "device lost")
            if s.state is None:
                raise DeviceTimeout(f"arm state unavailable: {s.error}")
            flags = s.state.flags if s.flags_stamp > since else None
            return arm.make_state(s.state.encoders, flags)

        return read


class DeviceLoop:
    """The state loop of one arm (see the module docstring)."""

    def __init__(
        self,
        arm: Katana,
        rate: float,
        on_sample: Callable[[Sample], None],
        on_lost: Callable[[str], None],
        on_restored: Callable[[], None],
        lost_after: float = 2.0,
    ) -> None:
        self.arm, self.period = arm, 1.0 / rate
        self.cache = SampleCache()
        self._on_sample, self._on_lost, self._on_restored = on_sample, on_lost, on_restored
        self.lost_after = lost_after
        self._lost = threading.Event()
        self._lost_reason = ""
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._seq = 0
        self._flags: tuple[int, ...] | None = None
        self._flags_stamp = 0.0
        self._flag_cost = 0.0
        self._skipped = MAX_FLAG_SKIP
        self._failing_since: float | None = None
        self._backoff = BACKOFF_FIRST
        self._next_reopen = 0.0

    @property
    def lost(self) -> bool:
        return self._lost.is_set()

    @property
    def lost_reason(self) -> str:
        return self._lost_reason

    def start(self) -> None:
        self._running.set()
        self._thread = threading.Thread(target=self._loop, daemon=True, name="katana-state")
        self._thread.start()

    def close(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(5.0)

    def mark_lost(self, reason: str) -> None:
        """Declare the device lost (also called by command threads that met DeviceLost)."""
        if self._lost.is_set() or not self._running.is_set():
            return
        self._lost_reason = " ".join(reason.split())
        self._lost.set()
        self._backoff, self._next_reopen = BACKOFF_FIRST, time.monotonic()
        log.warning("katana device lost: %s", self._lost_reason)
        try:
            self._on_lost(self._lost_reason)
        except Exception:  # noqa: BLE001
            log.exception("on_lost failed")

    def _loop(self) -> None:
        next_t = time.monotonic()
        while self._running.is_set():
            try:
                self._cycle(next_t)
            except Exception:  # noqa: BLE001 - nothing ends the state loop
                log.exception("katana state cycle failed")
            next_t += self.period
            delay = next_t - time.monotonic()
            if delay < -self.period:  # fell behind: do not try to catch up
                next_t = time.monotonic()
            else:
                time.sleep(max(delay, 0.0))

    def _cycle(self, next_t: float) -> None:
        if self._lost.is_set():
            self._try_reopen()
            if self._lost.is_set():
                self._emit(None, time.monotonic(), f"device_lost: {self._lost_reason}", True)
                return
        start = time.monotonic()
        try:
            enc = self.arm.read_encoders()
            stamp = time.monotonic()
            left = next_t + self.period - stamp
            if (
                self._flags is None
                or self._skipped >= MAX_FLAG_SKIP
                or left > 1.5 * self._flag_cost
            ):
                self._flags = self.arm.read_flags()
                self._flags_stamp = time.monotonic()
                self._flag_cost, self._skipped = self._flags_stamp - stamp, 0
            else:
                self._skipped += 1
            state = self.arm.make_state(enc, self._flags)
        except DeviceLost as e:
            self.mark_lost(str(e))
            self._emit(None, start, f"device_lost: {self._lost_reason}", True)
            return
        except KatanaError as e:
            now = time.monotonic()
            self._failing_since = self._failing_since or now
            if now - self._failing_since >= self.lost_after:
                self.mark_lost(f"every read failed for {now - self._failing_since:.1f} s: {e}")
            self._emit(None, start, " ".join(f"{type(e).__name__}: {e}".split()), self.lost)
            return
        self._failing_since = None
        self._emit(state, stamp, None, False)

    def _emit(self, state: ArmState | None, stamp: float, error: str | None, lost: bool) -> None:
        self._seq += 1
        sample = Sample(self._seq, stamp, time.time(), state, self._flags_stamp, error, lost)
        self.cache.put(sample)
        self._on_sample(sample)

    def _try_reopen(self) -> None:
        now = time.monotonic()
        if now < self._next_reopen:
            return
        try:
            self.arm.reopen()
            self.arm.ping()
        except KatanaError as e:
            self._next_reopen = now + self._backoff
            log.info("katana reopen failed (next try in %.1f s): %s", self._backoff, e)
            self._backoff = min(self._backoff * 2, BACKOFF_MAX)
            return
        self._flags, self._failing_since = None, None
        self._lost.clear()
        log.warning("katana device back")
        try:
            self._on_restored()
        except Exception:  # noqa: BLE001
            log.exception("on_restored failed")
