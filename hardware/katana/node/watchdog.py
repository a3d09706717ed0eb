"""The arm node's command-link watchdog (nodekit `Heartbeats` + `Watchdog`).

A motion command names its commander (`client`, the id its heartbeats carry). When the
command becomes active the watchdog binds to that client; if that client's heartbeats
stop (or their sequence number stops increasing) for more than `timeout` s while the
command runs, the arm is stopped and the command ends `stopped`. Heartbeats of any other
client (a state viewer, a second tool) never keep the command alive.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from hardware.nodekit.watchdog import Heartbeats, Watchdog

log = logging.getLogger(__name__)


class CommandWatchdog:
    """Heartbeats of every client and the watchdog of the active command.
    `stop(reason)` stops the arm; `on_stopped(client, reason)` reports it."""

    def __init__(
        self,
        timeout: float,
        stop: Callable[[str], object],
        on_stopped: Callable[[str, str], None],
    ) -> None:
        self.timeout = timeout
        self.heartbeats = Heartbeats()
        self._stop, self._on_stopped = stop, on_stopped
        self._dog = Watchdog(self.heartbeats, timeout, self._silent)

    @property
    def enabled(self) -> bool:
        return self.timeout > 0

    def start(self) -> None:
        self._dog.start()

    def close(self) -> None:
        self._dog.close()

    def on_heartbeat(self, raw: bytes) -> None:
        self.heartbeats.on_sample(raw)

    def link_alive(self, client: str | None) -> bool:
        """Whether `client` beats now or within one timeout (a command may overtake its
        client's first heartbeat). Always true with the watchdog off."""
        if not self.enabled:
            return True
        if client is None:
            return False
        return self.heartbeats.wait_fresh(client, self.timeout, self.timeout)

    def bind(self, client: str | None) -> None:
        if self.enabled and client is not None:
            self._dog.bind(client)

    def release(self, client: str | None) -> None:
        self._dog.release(client)

    def _silent(self, client: str, silent_for: float) -> None:
        reason = (
            f"command link silent: no heartbeat from client {client} for {silent_for:.1f} s "
            f"(limit {self.timeout} s): arm stopped"
        )
        log.warning(reason)
        try:
            self._stop(reason)
        finally:
            self._on_stopped(client, reason)
