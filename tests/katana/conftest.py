"""Fixtures of the Katana tests: the emulator served in a thread on a real pty, and the
real driver opened on that pty's path."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from hardware.katana.arm import Katana
from sim_stubs.katana import Faults, KatanaEmulator, PtyServer

FAST = 25.0  # emulated clock speed-up in the tests


@pytest.fixture
def emulated_arm() -> Iterator[Callable[..., tuple[Katana, KatanaEmulator]]]:
    """A factory: `emulated_arm(calibrated=True, faults=Faults(...), model=...)` → (driver,
    emulator); everything is closed at the end of the test."""
    opened: list[tuple[Katana, PtyServer]] = []

    def make(
        calibrated: bool = True,
        faults: Faults | None = None,
        model=None,
        timeout: float = 0.3,
        time_scale: float = FAST,
    ) -> tuple[Katana, KatanaEmulator]:
        emu = KatanaEmulator(model, time_scale=time_scale, calibrated=calibrated, faults=faults)
        server = PtyServer(emu)
        arm = Katana.open(
            server.path, model=model, timeout=timeout, poll_interval=0.01, calibration_poll=0.02
        )
        opened.append((arm, server))
        return arm, emu

    yield make
    for arm, server in opened:
        arm.close()
        server.stop()
