"""The base node's cmd_vel timeout.

`CmdVelTimeout`: a velocity put on cmd_vel holds for `timeout` s (RosAria: 0.6 s); when
no new one comes the base is stopped, once per stream of commands. (The goto's
heartbeat watchdog is nodekit's, inside the node's `CommandServer`.)
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

__all__ = ["CmdVelTimeout"]

log = logging.getLogger(__name__)


class CmdVelTimeout:
    def __init__(self, timeout: float, on_timeout: Callable[[float], object]) -> None:
        self.timeout = timeout
        self._on_timeout = on_timeout
        self._lock = threading.Lock()
        self._last: float | None = None
        self._running = threading.Event()
        self._thread: threading.Thread | None = None

    def fed(self) -> None:
        """A cmd_vel arrived now."""
        with self._lock:
            self._last = time.monotonic()

    def cancel(self) -> None:
        """No velocity stream is active any more (stop, goto, e-stop)."""
        with self._lock:
            self._last = None

    @property
    def active(self) -> bool:
        with self._lock:
            return self._last is not None

    def start(self) -> None:
        self._running.set()
        self._thread = threading.Thread(target=self._loop, daemon=True, name="base-cmd-vel")
        self._thread.start()

    def close(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(2.0)

    def _loop(self) -> None:
        period = min(0.05, self.timeout / 4)
        while self._running.is_set():
            time.sleep(period)
            with self._lock:
                last = self._last
                expired = last is not None and time.monotonic() - last > self.timeout
                if expired:
                    self._last = None
            if expired and last is not None:
                try:
                    self._on_timeout(time.monotonic() - last)
                except Exception:  # noqa: BLE001 - keep watching
                    log.exception("cmd_vel timeout action failed")
