"""Motor motions of the Katana emulator, as closed-form functions of the emulated time
(s): a move at constant speed to a target (`C`), a chain of polynomial segments (`G`,
`H`), a slow calibration search that ends at a mechanical stop. Positions in ticks."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from hardware.katana.protocol import Segment

TICK = 0.01  # s per firmware time unit


@dataclass(frozen=True)
class Linear:
    """From `start` to `target` at `speed` ticks/s, starting at `t0`."""

    start: float
    target: float
    t0: float
    speed: float

    @property
    def end_time(self) -> float:
        return self.t0 + abs(self.target - self.start) / self.speed

    def position(self, t: float) -> float:
        travelled = min(max(t - self.t0, 0.0) * self.speed, abs(self.target - self.start))
        return self.start + travelled if self.target >= self.start else self.start - travelled

    def velocity(self, t: float) -> float:
        """ticks per 10 ms"""
        if not self.t0 <= t < self.end_time:
            return 0.0
        return (self.speed if self.target >= self.start else -self.speed) * TICK


@dataclass(frozen=True)
class Polynomial:
    """Segments executed back to back from `t0`."""

    segments: tuple[Segment, ...]
    t0: float

    @property
    def end_time(self) -> float:
        return self.t0 + sum(s.duration for s in self.segments) * TICK

    def _locate(self, t: float) -> tuple[Segment, float] | None:
        u = (t - self.t0) / TICK
        for seg in self.segments:
            if u < seg.duration:
                return seg, max(u, 0.0)
            u -= seg.duration
        return None

    def position(self, t: float) -> float:
        hit = self._locate(t)
        return float(self.segments[-1].target) if hit is None else hit[0].position(hit[1])

    def velocity(self, t: float) -> float:
        hit = self._locate(t)
        if hit is None:
            return 0.0
        seg, u = hit
        return seg.p1 / 64 + 2 * seg.p2 * u / 1024 + 3 * seg.p3 * u * u / 32768

    def extended(self, more: Sequence[Segment]) -> Polynomial:
        return Polynomial(self.segments + tuple(more), self.t0)


Motion = Linear | Polynomial
