"""The emulators the world follows, behind the in-process API it relies on (docs/sim.md,
"Launching").

The world needs from the arm emulator (``sim_stubs.katana.KatanaFirmware``):
``motor_encoders()``, ``joint_angles()`` (KNI convention, rad), ``block_motor(index,
encoder | None)``, ``crash_motor(index)``, ``serve_pty()``, ``serve_tcp(port)``, ``now()``,
``time_scale``, ``close()``; from the base emulator (``sim_stubs.base.PioneerEmulator``):
``true_pose()``, ``set_true_pose(x, y, θ)``, ``stall(on)``, ``serve_pty()``,
``serve_tcp(port)``, ``now()``, ``close()``. The protocols below name exactly that, so a
test double or another emulator can stand in.
"""

from __future__ import annotations

from typing import Protocol


class KatanaLike(Protocol):
    """What the world uses of the arm emulator."""

    @property
    def time_scale(self) -> float: ...
    def now(self) -> float: ...
    def motor_encoders(self) -> tuple[int, ...]: ...
    def joint_angles(self) -> tuple[float, ...]: ...
    def block_motor(self, index: int, encoder: int | None) -> None: ...
    def crash_motor(self, index: int) -> None: ...
    def serve_pty(self) -> str: ...
    def serve_tcp(self, port: int = 0, host: str = "127.0.0.1") -> int: ...
    def close(self) -> None: ...


class BaseLike(Protocol):
    """What the world uses of the base emulator."""

    def now(self) -> float: ...
    def true_pose(self) -> tuple[float, float, float]: ...
    def set_true_pose(self, x: float, y: float, theta: float) -> None: ...
    def stall(self, on: bool) -> None: ...
    def serve_pty(self) -> str: ...
    def serve_tcp(self, port: int = 0, host: str = "127.0.0.1") -> int: ...
    def close(self) -> None: ...


def make_katana(time_scale: float = 1.0, calibrated: bool = False, faults: object = None
                ) -> KatanaLike:
    """The Katana emulator's firmware model, in-process, its clock running ``time_scale``
    times the wall clock; ``calibrated``: start as if calibrated; ``faults``: its
    ``sim_stubs.katana.Faults`` (None: none)."""
    from sim_stubs.katana import KatanaFirmware

    return KatanaFirmware(time_scale=time_scale, calibrated=calibrated,
                          faults=faults)  # type: ignore[arg-type]


def make_base(time_scale: float = 1.0, seed: int = 0,
              start: tuple[float, float, float] = (0.0, 0.0, 0.0), drift: object = None,
              faults: object = None) -> BaseLike:
    """The base emulator, in-process, with the odometry drift of ``seed`` (its
    ``DriftModel`` ``drift``, None: the default) and its ``sim_stubs.base.Faults``,
    placed at ``start`` (x, y, θ in map)."""
    from sim_stubs.base import PioneerEmulator

    base = PioneerEmulator(seed=seed, time_scale=time_scale, drift=drift,  # type: ignore[arg-type]
                           faults=faults)  # type: ignore[arg-type]
    base.set_true_pose(*start)
    return base
