"""One emulated motor: where it truly is, what its encoder reads, the motion it follows
and the obstacles that stop it (its mechanical stops, a block set by the simulated world).
Positions in ticks, times in emulated seconds (docs/katana.md, "Emulator")."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .constants import MSF_IDLE, MSF_MECH_STOP, MSF_MOVING, MSF_POLY_DONE, TICK, VELOCITY_LIMIT
from .encoders import JointSpec
from .spline import Linear, Motion, Segment

AT_STOP = 10  # ticks: a motor this close to a mechanical stop stands at it
CRASH_LIMIT = 800  # ticks: default set-point lag past an obstacle that counts as a crash


@dataclass
class Motor:
    """One motor's state: true position (ticks) between its mechanical stops, the offset of
    its encoder reading, its motion (a function of emulated time, in true ticks), flags,
    limits, and an obstacle the world may put in its way."""

    spec: JointSpec
    pos: float  # true position (ticks) while no motion runs
    calibrated: bool
    shift: float = 0.0  # the encoder reads true position + shift
    msf: int = MSF_IDLE
    motion: Motion | None = None  # in true ticks
    kind: str = ""  # "move" | "poly" | "search" | "calibrate"
    crashed: bool = False
    on: bool = True
    gbuf: list[Segment] = field(default_factory=list)
    speed_up: int = VELOCITY_LIMIT  # ticks per 10 ms towards larger encoder values
    speed_down: int = VELOCITY_LIMIT
    crash_limit: int = CRASH_LIMIT
    crash_check: bool = False  # crash limits on (`A`)
    block: tuple[float, int] | None = None  # (true ticks, direction it blocks)
    last_dir: int = -1  # direction of the last motion (+1: towards larger values)
    checked_since: float = 0.0  # when the crash check or the block last began (emulated s)
    params: dict[int, bytes] = field(default_factory=dict)  # `S` blocks as last set
    held: float | None = None  # target of a move that ended stopped at a block (true ticks)

    def bounds(self) -> tuple[float, float]:
        lo, hi = float(self.spec.encoder_min), float(self.spec.encoder_max)
        if self.block is not None:
            at, d = self.block
            lo, hi = (lo, min(hi, at)) if d > 0 else (max(lo, at), hi)
        return lo, hi

    def nominal(self, t: float) -> float:
        return self.pos if self.motion is None else float(self.motion.position(t))

    def position(self, t: float) -> float:
        lo, hi = self.bounds()
        return min(max(self.nominal(t), lo), hi)

    def velocity(self, t: float) -> float:
        if self.motion is None or self.position(t) != self.nominal(t):
            return 0.0
        return self.motion.velocity(t)

    def reading(self, t: float) -> float:
        return self.position(t) + self.shift

    def at_stop(self) -> int | None:
        """The encoder value of the mechanical stop the motor stands at, if any."""
        for stop in (self.spec.encoder_min, self.spec.encoder_max):
            if abs(self.pos - stop) <= AT_STOP:
                return stop
        return None

    def halt(self, t: float) -> None:
        self.held = None
        here = self.position(t)
        if self.motion is not None and here != self.motion.position(self.motion.t0):
            self.last_dir = 1 if here > self.motion.position(self.motion.t0) else -1
        self.pos = here
        self.motion = None
        self.kind = ""

    def crash_time(self) -> float | None:
        """When the set point of a crash-checked motor gets `crash_limit` past an obstacle
        (None: it does not, or the crash check is off)."""
        m = self.motion
        if m is None or not self.crash_check:
            return None
        lo, hi = self.bounds()
        lo, hi = lo - self.crash_limit, hi + self.crash_limit
        if isinstance(m, Linear):
            tc = m.time_at(hi if m.direction > 0 else lo)
        else:
            ts = np.arange(m.t0, m.end_time + TICK, TICK)
            pos = np.asarray(m.position(ts))
            hit = np.flatnonzero((pos > hi) | (pos < lo))
            tc = float(ts[hit[0]]) if hit.size else None
        return None if tc is None else max(tc, self.checked_since)

    def finish(self) -> None:
        """End the motion at its end time, with the flag the firmware shows then."""
        assert self.motion is not None
        kind, target = self.kind, self.motion.position(self.motion.end_time)
        self.halt(self.motion.end_time)
        stalled = kind == "search" or (kind == "move" and self.pos != target)
        if kind == "move" and stalled and self.block is not None:
            self.held = float(target)  # the controller still holds its set point
        if kind == "poly":
            self.msf = MSF_POLY_DONE
        elif kind == "calibrate":
            self.calibrated, self.shift, self.msf = True, 0.0, MSF_IDLE
        elif stalled and self.at_stop() is not None:
            self.msf = MSF_MECH_STOP
        else:
            self.msf = MSF_IDLE

    def set_block(self, at: float, t: float) -> None:
        """An obstacle at true position `at` in the direction of travel (standing still:
        towards `at`, or the last direction when standing at it)."""
        here, m = self.position(t), self.motion
        if m is not None and here != m.position(m.end_time):  # travelling
            d = 1 if m.position(m.end_time) > here else -1
        else:
            d = self.last_dir if at == here else (1 if at > here else -1)
        self.block, self.checked_since = (float(at), d), t  # one already past is held back

    def clear_block(self, t: float) -> None:
        """Remove the obstacle: a move it held up goes on to its target from here (also
        one whose nominal time has ended: its set point is still the target, as the real
        position controller's is); a polynomial ends where it stands."""
        here, m = self.position(t), self.motion
        self.block = None
        if m is None and self.held is not None:
            target, self.held = self.held, None
            if target != here:
                limit = self.speed_up if target > here else self.speed_down
                self.motion, self.kind = Linear(here, target, t, limit / TICK), "move"
                self.msf = MSF_MOVING
            return
        if isinstance(m, Linear) and t < m.end_time:
            self.motion = Linear(here, m.target, t, m.speed)
        elif m is not None:
            self.halt(t)
            self.msf = MSF_POLY_DONE
