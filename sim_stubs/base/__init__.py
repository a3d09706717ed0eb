"""An emulated Pioneer base speaking ARCOS (docs/base.md): `PioneerEmulator` for
in-process use (tests, the simulated world) and `python -m sim_stubs.base --pty | --tcp
PORT`. Shares no code with the driver in hardware/base."""

from .emulator import EmulatorStats, Faults, PioneerEmulator
from .models import MODELS, NO_DRIFT, P3AT, P3DX, DriftModel, RobotModel

__all__ = [
    "MODELS",
    "NO_DRIFT",
    "P3AT",
    "P3DX",
    "DriftModel",
    "EmulatorStats",
    "Faults",
    "PioneerEmulator",
    "RobotModel",
]
