"""The base node's cmd_vel timeout.

`CmdVelTimeout`: a velocity put on cmd_vel holds for `timeout` s (RosAria: 0.6 s); when
no new one comes the base is stopped, once per stream of commands. It is nodekit's
`Watchdog` following one "client", the cmd_vel stream: every cmd_vel is a beat, a stop,
a goto or an e-stop releases it. (The goto's heartbeat watchdog is nodekit's too, inside
the node's `CommandServer`.)
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from hardware.nodekit.watchdog import Heartbeats, Watchdog

__all__ = ["CmdVelTimeout"]

STREAM = "cmd_vel"  # the one client this watchdog follows


class CmdVelTimeout:
    """Calls `on_timeout(silent_for)` (s) once when cmd_vel falls silent for more than
    `timeout` s while a velocity stream is active."""

    def __init__(self, timeout: float, on_timeout: Callable[[float], object]) -> None:
        self.timeout = timeout
        self._lock = threading.Lock()
        self._seq = 0
        self._beats = Heartbeats(max_clients=1)
        self._dog = Watchdog(
            self._beats,
            timeout,
            lambda _client, silent_for: on_timeout(silent_for),
            name="base-cmd-vel",
        )

    def fed(self) -> None:
        """A cmd_vel arrived now."""
        with self._lock:
            self._seq += 1
            self._beats.beat(STREAM, self._seq)
            self._dog.bind(STREAM)

    def cancel(self) -> None:
        """No velocity stream is active any more (stop, goto, e-stop)."""
        self._dog.release()

    @property
    def active(self) -> bool:
        return self._dog.bound is not None

    def start(self) -> None:
        self._dog.start()

    def close(self) -> None:
        self._dog.close()
