"""The arm node's command-link watchdog (nodekit `CommandWatchdog`).

A motion command names its commander (`client`, the id its heartbeats carry). When the
command becomes active the watchdog binds to that client; if that client's heartbeats
stop (or their sequence number stops increasing) for more than `timeout` s while the
command runs, the arm is stopped and the command ends `stopped`. Heartbeats of any other
client (a state viewer, a second tool) never keep the command alive.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from hardware.nodekit.watchdog import CommandWatchdog

log = logging.getLogger(__name__)


def arm_watchdog(timeout: float, on_silent: Callable[[str, str], None]) -> CommandWatchdog:
    """A CommandWatchdog that, when the commander falls silent, calls `on_silent(client,
    reason)`: stop the arm and report it (`reason` is the one-line text for both)."""

    def silent(client: str, silent_for: float) -> None:
        reason = (
            f"command link silent: no heartbeat from client {client} for {silent_for:.1f} s "
            f"(limit {timeout} s): arm stopped"
        )
        log.warning(reason)
        on_silent(client, reason)

    return CommandWatchdog(timeout, silent)
