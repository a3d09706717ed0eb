"""Motor motions of the emulator as closed-form functions of emulated time t (s), in
encoder ticks: a move at constant speed (`C` targets, calibration searches) and a chain of
polynomial segments (`G`, `H`).

A segment's position u firmware ticks (10 ms) after its start is
``p0 + p1·u/64 + p2·u²/1024 + p3·u³/32768`` (docs/katana.md, "Emulator")."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .constants import TICK


@dataclass(frozen=True)
class Segment:
    """One motor's polynomial segment: end target and coefficients (ticks), duration (10 ms
    units)."""

    target: int
    duration: int
    p0: int
    p1: int
    p2: int
    p3: int

    def position(self, u: float | np.ndarray) -> float | np.ndarray:
        """Ticks at u (10 ms units since the segment's start, clamped to the segment)."""
        u = np.clip(u, 0.0, float(self.duration))
        return self.p0 + u * (self.p1 / 64 + u * (self.p2 / 1024 + u * self.p3 / 32768))

    def velocity(self, u: float | np.ndarray) -> float | np.ndarray:
        """Ticks per 10 ms at u (10 ms units since the segment's start)."""
        return self.p1 / 64 + u * (2 * self.p2 / 1024 + u * 3 * self.p3 / 32768)

    def peak_speed(self) -> float:
        """The largest |velocity| over the segment (ticks per 10 ms)."""
        us = [0.0, float(self.duration)]
        if self.p3:  # the velocity's extremum: d/du = 0
            u = -(2 * self.p2 / 1024) / (2 * 3 * self.p3 / 32768)
            if 0.0 < u < self.duration:
                us.append(u)
        return max(abs(float(self.velocity(u))) for u in us)


@dataclass(frozen=True)
class Linear:
    """From `start` to `target` (ticks) at `speed` (ticks/s), beginning at `t0` (s)."""

    start: float
    target: float
    t0: float
    speed: float

    @property
    def end_time(self) -> float:
        return self.t0 + abs(self.target - self.start) / self.speed

    @property
    def direction(self) -> int:
        return 1 if self.target >= self.start else -1

    def position(self, t: float | np.ndarray) -> float | np.ndarray:
        run = np.clip(
            (np.asarray(t, dtype=float) - self.t0) * self.speed, 0.0, abs(self.target - self.start)
        )
        out = self.start + self.direction * run
        return float(out) if np.ndim(out) == 0 else out

    def velocity(self, t: float) -> float:
        """Ticks per 10 ms."""
        return self.direction * self.speed * TICK if self.t0 <= t < self.end_time else 0.0

    def time_at(self, position: float) -> float | None:
        """When the motion passes `position` (None if it never does)."""
        lo, hi = sorted((self.start, self.target))
        if not lo <= position <= hi:
            return None
        return self.t0 + abs(position - self.start) / self.speed


@dataclass(frozen=True)
class Polynomial:
    """Segments executed back to back from `t0` (s)."""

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

    def position(self, t: float | np.ndarray) -> float | np.ndarray:
        u = np.maximum((np.asarray(t, dtype=float) - self.t0) / TICK, 0.0)
        out = np.full(u.shape, float(self.segments[-1].target))
        start = 0.0
        for seg in self.segments:
            inside = (u >= start) & (u < start + seg.duration)
            out[inside] = seg.position(u[inside] - start)
            start += seg.duration
        return float(out) if out.ndim == 0 else out

    def velocity(self, t: float) -> float:
        """Ticks per 10 ms."""
        hit = self._locate(t)
        return 0.0 if hit is None else float(hit[0].velocity(hit[1]))

    def extended(self, more: Sequence[Segment]) -> Polynomial:
        return Polynomial(self.segments + tuple(more), self.t0)


Motion = Linear | Polynomial
