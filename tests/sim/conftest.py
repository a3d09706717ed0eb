"""Fixtures of the simulated-world tests.

- `rig(config)`: a factory of (driver, firmware, world, coupling): the Katana emulator's
  firmware calibrated and served on a real pty, the real Katana driver on that pty, a
  world of `config` and the coupling between them (stepped by the test with
  `run_until`, so nothing runs behind the test's back). Everything is closed at the end.
- `run_until(coupling, done, deadline)`: sync until `done()` holds, within a wall-clock
  deadline (every wait in these tests has one).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import time  # noqa: E402
from collections.abc import Callable, Iterator  # noqa: E402

import pytest  # noqa: E402

from hardware.katana.arm import Katana  # noqa: E402
from sim_stubs.world.config import WorldConfig  # noqa: E402
from sim_stubs.world.coupling import Coupling  # noqa: E402
from sim_stubs.world.emulators import make_katana  # noqa: E402
from sim_stubs.world.physics import World  # noqa: E402

FAST = 10.0
"""Emulated seconds per wall second in these tests."""
SMALL_TEXTURES = 256
"""Texels per texture side: the tests do not need sharp images."""

Rig = tuple[Katana, object, World, Coupling]


def run_until(coupling: Coupling, done: Callable[[], bool], deadline: float = 30.0,
              period: float = 0.005) -> None:
    """Sync the world with the emulators until `done()` holds; fail after `deadline` s."""
    end = time.monotonic() + deadline
    while not done():
        if time.monotonic() > end:
            raise AssertionError(f"condition not met within {deadline} s")
        coupling.sync()
        time.sleep(period)


def settled(coupling: Coupling, katana: object, rounds: int = 10) -> Callable[[], bool]:
    """A `done` for `run_until`: the encoders have not changed for `rounds` syncs."""
    last: list[tuple[int, ...]] = []

    def done() -> bool:
        last.append(katana.motor_encoders())  # type: ignore[attr-defined]
        return len(last) > rounds and len(set(last[-rounds:])) == 1

    return done


@pytest.fixture
def rig() -> Iterator[Callable[..., Rig]]:
    made: list[tuple[Katana, object]] = []

    def make(config: WorldConfig | None = None, time_scale: float = FAST) -> Rig:
        firmware = make_katana(time_scale, calibrated=True)
        driver = Katana.open(firmware.serve_pty())
        made.append((driver, firmware))
        world = World(config or WorldConfig(texture_size=SMALL_TEXTURES))
        return driver, firmware, world, Coupling(world, firmware)

    yield make
    for driver, firmware in made:
        driver.close()
        firmware.close()  # type: ignore[attr-defined]
