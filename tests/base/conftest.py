"""Fixtures of the base tests: the emulator served from a thread on a real pty, and the
real driver opened on that pty's path. Every wait has its own deadline."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import pytest

from hardware.base.driver import PioneerBase
from sim_stubs.base import Faults, PioneerEmulator

FAST = 5.0  # emulated clock speed-up in the tests


def wait_until(predicate: Callable[[], object], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.01)


@pytest.fixture
def emulated_base() -> Iterator[Callable[..., tuple[PioneerBase, PioneerEmulator]]]:
    """A factory: `emulated_base(faults=..., seed=..., time_scale=...)` → (driver,
    emulator); all closed at the end of the test."""
    opened: list[tuple[PioneerBase, PioneerEmulator]] = []

    def make(
        faults: Faults | None = None, seed: int = 0, time_scale: float = FAST, **kw: float
    ) -> tuple[PioneerBase, PioneerEmulator]:
        emu = PioneerEmulator(seed=seed, time_scale=time_scale, faults=faults)
        path = emu.serve_pty()
        try:
            base = PioneerBase.open(path, **kw)
        except BaseException:
            emu.close()
            raise
        opened.append((base, emu))
        return base, emu

    yield make
    for base, emu in opened:
        base.close()
        emu.close()
