"""Heartbeats per client and a watchdog bound to the client that issued the active
command.

A commander publishes `{"client": ID, "seq": N, ...}` with N increasing; a repeated or
decreasing N is no beat (a stuck or replayed publisher). `Heartbeats` keeps the last
beat of a bounded number of clients. `Watchdog` checks, every `period` s, whether the
client bound to the active command has been silent for more than `timeout` s and, if so,
calls `on_silent(client, silent_for)` once for that command. Another client's beats never
keep a command alive.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

from common.payload import BadRequest, decode_object, number, validate_id

log = logging.getLogger(__name__)
MAX_CLIENTS = 256


class Heartbeats:
    """The monotonic time (s) of each client's last valid beat."""

    def __init__(self, max_clients: int = MAX_CLIENTS) -> None:
        self._max = max_clients
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._last: OrderedDict[str, tuple[int, float]] = OrderedDict()  # client → (seq, t)

    def beat(self, client: str, seq: int, now: float | None = None) -> bool:
        """Record a beat; False when `seq` does not increase (not counted)."""
        t = time.monotonic() if now is None else now
        with self._cond:
            prev = self._last.get(client)
            if prev is not None and seq <= prev[0]:
                return False
            self._last[client] = (seq, t)
            self._last.move_to_end(client)
            while len(self._last) > self._max:
                self._last.popitem(last=False)
            self._cond.notify_all()
            return True

    def on_sample(self, raw: bytes) -> bool:
        """Record a heartbeat message (JSON `{"client", "seq"}`); False when it is
        malformed or stale (logged at debug level: a heartbeat never gets a reply)."""
        try:
            msg = decode_object(raw, max_bytes=1024, max_depth=2)
            client = validate_id(msg.get("client"), "client")
            seq = number(msg, "seq")
            if seq is None or seq != int(seq):
                raise BadRequest("seq", "must be an integer")
        except BadRequest as e:
            log.debug("heartbeat ignored: %s", e)
            return False
        return self.beat(client, int(seq))

    def age(self, client: str, now: float | None = None) -> float:
        """Seconds since `client`'s last beat (inf if never)."""
        t = time.monotonic() if now is None else now
        with self._lock:
            prev = self._last.get(client)
        return float("inf") if prev is None else t - prev[1]

    def wait_fresh(self, client: str, max_age: float, timeout: float) -> bool:
        """Wait up to `timeout` s for a beat of `client` younger than `max_age` s (a
        command may overtake its client's first heartbeat)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                prev = self._last.get(client)
                now = time.monotonic()
                if prev is not None and now - prev[1] <= max_age:
                    return True
                if now >= deadline:
                    return False
                self._cond.wait(deadline - now)


class Watchdog:
    """Calls `on_silent(client, silent_for)` when the client bound to the active command
    stops beating for more than `timeout` s (once per binding)."""

    def __init__(
        self,
        heartbeats: Heartbeats,
        timeout: float,
        on_silent: Callable[[str, float], Any],
        period: float | None = None,
        name: str = "node-watchdog",
    ) -> None:
        self.heartbeats, self.timeout, self._on_silent = heartbeats, timeout, on_silent
        self.name = name
        self.period = period if period is not None else min(0.05, max(timeout, 0.01) / 4)
        self._lock = threading.Lock()
        self._bound: str | None = None
        self._running = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def enabled(self) -> bool:
        return self.timeout > 0

    def bind(self, client: str) -> None:
        """Follow `client` (the issuer of the command that just became active)."""
        with self._lock:
            self._bound = client

    def release(self, client: str | None = None) -> None:
        """Stop following (only if still bound to `client`, when given)."""
        with self._lock:
            if client is None or self._bound == client:
                self._bound = None

    @property
    def bound(self) -> str | None:
        with self._lock:
            return self._bound

    def start(self) -> None:
        if not self.enabled or self._thread is not None:
            return
        self._running.set()
        self._thread = threading.Thread(target=self._loop, daemon=True, name=self.name)
        self._thread.start()

    def close(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(2.0)

    def check(self, now: float | None = None) -> str | None:
        """One check: the client that fell silent (and is now released), or None."""
        with self._lock:
            client = self._bound
        if client is None:
            return None
        silent_for = self.heartbeats.age(client, now)
        if silent_for <= self.timeout:
            return None
        with self._lock:
            if self._bound != client:
                return None
            self._bound = None
        try:
            self._on_silent(client, silent_for)
        except Exception:  # noqa: BLE001 - the watchdog must keep watching
            log.exception("watchdog action failed")
        return client

    def _loop(self) -> None:
        while self._running.is_set():
            time.sleep(self.period)
            try:
                self.check()
            except Exception:  # noqa: BLE001
                log.exception("watchdog check failed")


class CommandWatchdog:
    """What a node needs for its motion commands: the heartbeats of every client and a
    watchdog bound to the client of the active command. `on_silent(client, silent_for)`
    runs (in the watchdog thread) when that client falls silent. A `timeout` of 0
    disables both the requirement and the watchdog."""

    def __init__(self, timeout: float, on_silent: Callable[[str, float], Any]) -> None:
        self.timeout = timeout
        self.heartbeats = Heartbeats()
        self._dog = Watchdog(self.heartbeats, timeout, on_silent)

    @property
    def enabled(self) -> bool:
        return self.timeout > 0

    def start(self) -> None:
        self._dog.start()

    def close(self) -> None:
        self._dog.close()

    def on_heartbeat(self, raw: bytes) -> None:
        """Feed one heartbeat message (the subscriber callback)."""
        self.heartbeats.on_sample(raw)

    def link_alive(self, client: str | None) -> bool:
        """Whether `client` beats now or within one timeout (a command may overtake its
        client's first heartbeat). Always true when disabled; false without a client."""
        if not self.enabled:
            return True
        if client is None:
            return False
        return self.heartbeats.wait_fresh(client, self.timeout, self.timeout)

    def bind(self, client: str | None) -> None:
        """Follow `client` while its command is active."""
        if self.enabled and client is not None:
            self._dog.bind(client)

    def release(self, client: str | None) -> None:
        self._dog.release(client)
