"""Fixtures of the simulated-world tests.

- `rig(config)`: a factory of (driver, firmware, world, coupling): the Katana emulator's
  firmware calibrated and served on a real pty, the real Katana driver on that pty, a
  world of `config` and the coupling between them. The firmware's clock (and a base
  emulator's, when one is attached with `coupling.attach_base`) is the test's: every
  `coupling.sync()` advances it by `STEP` emulated seconds first, so what the physics
  sees does not depend on how loaded the machine is. Everything is closed at the end.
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
from sim_stubs.katana import KatanaFirmware  # noqa: E402
from sim_stubs.world.config import WorldConfig  # noqa: E402
from sim_stubs.world.coupling import Coupling  # noqa: E402
from sim_stubs.world.physics import World  # noqa: E402

FAST = 10.0
"""Emulated seconds per wall second where an emulator runs on the wall clock."""
STEP = 0.02
"""Emulated seconds per sync on the test's clock."""
SMALL_TEXTURES = 256
"""Texels per texture side: the tests do not need sharp images."""



class SteppedCoupling(Coupling):
    """A coupling whose emulators run on the test's clock: each sync first advances the
    firmware's clock, and a non-realtime base emulator, by `STEP`."""

    def __init__(self, world: World, firmware: object, clock: list[float]) -> None:
        super().__init__(world, firmware)  # type: ignore[arg-type]
        self.clock = clock

    def attach_base(self, base: object) -> None:
        self.base = base  # type: ignore[assignment]

    def sync(self):  # type: ignore[no-untyped-def]
        self.clock[0] += STEP
        if self.base is not None:
            self.base.step(STEP)  # type: ignore[attr-defined]
        return super().sync()


Rig = tuple[Katana, object, World, SteppedCoupling]


def run_until(coupling: Coupling, done: Callable[[], bool], deadline: float = 60.0,
              period: float = 0.0) -> None:
    """Sync the world with the emulators until `done()` holds; fail after `deadline` s."""
    end = time.monotonic() + deadline
    while not done():
        if time.monotonic() > end:
            raise AssertionError(f"condition not met within {deadline} s")
        coupling.sync()
        if period:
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

    def make(config: WorldConfig | None = None) -> Rig:
        clock = [0.0]
        firmware = KatanaFirmware(calibrated=True, clock=lambda: clock[0])
        driver = Katana.open(firmware.serve_pty())
        made.append((driver, firmware))
        world = World(config or WorldConfig(texture_size=SMALL_TEXTURES))
        return driver, firmware, world, SteppedCoupling(world, firmware, clock)

    yield make
    for driver, firmware in made:
        driver.close()
        firmware.close()  # type: ignore[attr-defined]
