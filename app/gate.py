"""The daemon's safety gate: the latched e-stop and the drivers' health, shared between
Zenoh callback threads (which engage the e-stop at once) and the tick thread. Every
motion the daemon sends asks `blocked()` first (docs/app.md "Safety")."""

from __future__ import annotations

import threading
import time


class Gate:
    """Thread-safe. `engage()` latches until `release()`; `set_health(device, ok, why)`
    records a driver going down / coming back."""

    def __init__(self, devices: tuple[str, ...]) -> None:
        self._lock = threading.Lock()
        self._estop = False
        self.engaged_at: float | None = None
        self._health: dict[str, tuple[bool, str]] = {d: (False, "not seen yet") for d in devices}

    def engage(self) -> bool:
        """Latch; True if it was not engaged before."""
        with self._lock:
            first = not self._estop
            self._estop = True
            if first:
                self.engaged_at = time.monotonic()
            return first

    def release(self) -> None:
        with self._lock:
            self._estop = False
            self.engaged_at = None

    @property
    def engaged(self) -> bool:
        with self._lock:
            return self._estop

    def set_health(self, device: str, ok: bool, why: str = "") -> bool:
        """Record `device`'s health; True when it changed."""
        with self._lock:
            before = self._health.get(device)
            self._health[device] = (ok, why)
            return before is None or before[0] != ok

    def health(self) -> dict[str, bool]:
        with self._lock:
            return {d: ok for d, (ok, _) in self._health.items()}

    def down(self) -> dict[str, str]:
        """Devices down and why."""
        with self._lock:
            return {d: why for d, (ok, why) in self._health.items() if not ok}

    def blocked(self, device: str | None = None) -> tuple[str, str] | None:
        """(code, message) why nothing may move now (device: also that one's health)."""
        with self._lock:
            if self._estop:
                return "estop", "the e-stop is engaged"
            items = self._health.items() if device is None else [(device, self._health.get(
                device, (False, "unknown device")))]
            for d, (ok, why) in items:
                if not ok:
                    return "driver_down", f"the {d} driver is down: {why}"
            return None
