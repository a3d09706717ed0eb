"""Joint trajectories as polynomial segments in encoder ticks (the `G` / `H` commands).

A trajectory is a list of waypoints (times in s since the start, joint angles in rad)
starting from the arm's current position. Each span between waypoints becomes one cubic
Hermite segment per motor: position(t) = p0 + p1·t/64 + p2·t²/1024 + p3·t³/32768 ticks,
t in 10 ms ticks since the segment's start. Velocities at the waypoints are given or
estimated (central differences, zero at both ends). Every segment is checked against
the encoder limits, the firmware speed limit and the 16-bit coefficient fields before
anything is sent (`TargetOutOfRange`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .errors import TargetOutOfRange
from .model import NUM_JOINTS, ArmModel
from .protocol import Segment

TICK = 0.01  # s per firmware time unit
_SAMPLES = 33  # per segment, for the limit and speed checks
START_TOLERANCE = 0.1  # rad: a waypoint at t = 0 must lie this close to the current joints


@dataclass(frozen=True)
class SegmentPlan:
    """The planned segments: `segments[k][j]` for span k and motor j + 1 (j < 5), and the
    durations (s) of the spans after rounding to 10 ms."""

    segments: tuple[tuple[Segment, ...], ...]
    durations: tuple[float, ...]

    @property
    def total_time(self) -> float:
        return float(sum(self.durations))

    def final_targets(self) -> tuple[int, ...]:
        return tuple(s.target for s in self.segments[-1])


def plan(
    model: ArmModel,
    start_encoders: Sequence[int],
    times: ArrayLike,
    points: ArrayLike,
    velocities: ArrayLike | None = None,
) -> SegmentPlan:
    """Plan segments from the current encoder positions (≥ 5) through waypoints `points`
    (K, 5, rad) at `times` (K,, s, strictly increasing, ≥ 0; a waypoint at 0 must be
    within 0.1 rad of the current joints and is taken as the start)."""
    t = np.asarray(times, dtype=float).reshape(-1)
    q = np.asarray(points, dtype=float)
    if q.ndim != 2 or q.shape != (len(t), NUM_JOINTS) or len(t) == 0:
        raise TargetOutOfRange(
            f"need K times and K × {NUM_JOINTS} points, got {t.shape} and {q.shape}"
        )
    if not np.all(np.isfinite(t)) or t[0] < 0 or np.any(np.diff(t) <= 0):
        raise TargetOutOfRange("trajectory times must be finite, ≥ 0 and strictly increasing")
    model.check_joints(q)
    enc0 = np.asarray(start_encoders[:NUM_JOINTS], dtype=float)
    enc = np.array(
        [[m.encoder_of_ros(qi[j]) for j, m in enumerate(model.motors[:NUM_JOINTS])] for qi in q]
    )
    q_now = model.joints_from_encoders(enc0)
    if t[0] == 0.0:
        if np.max(np.abs(q[0] - q_now)) > START_TOLERANCE:
            raise TargetOutOfRange(
                "the waypoint at t = 0 is more than 0.1 rad from the current joints"
            )
        enc[0] = enc0
    else:
        t = np.concatenate([[0.0], t])
        enc = np.vstack([enc0, enc])
        if velocities is not None:
            velocities = np.vstack([np.zeros(NUM_JOINTS), np.asarray(velocities, float)])
    ticks = np.maximum(1, np.round(np.diff(t) / TICK)).astype(int)
    if velocities is None:
        vel = _estimate_velocities(enc, ticks)
    else:
        v = np.asarray(velocities, dtype=float)
        if v.shape != enc.shape:
            raise TargetOutOfRange(f"velocities must have shape {q.shape}")
        # rad/s → ticks per 10 ms (the sign follows the encoder direction)
        d_enc_dq = (
            np.array(
                [m.encoder_of_ros(0.001) - m.encoder_of_ros(0.0) for m in model.motors[:NUM_JOINTS]]
            )
            / 0.001
        )
        vel = v * d_enc_dq * TICK
    segs = [
        tuple(
            _segment(model, j, enc[k, j], enc[k + 1, j], vel[k, j], vel[k + 1, j], int(ticks[k]), k)
            for j in range(NUM_JOINTS)
        )
        for k in range(len(ticks))
    ]
    if len(segs) > model.max_segments:
        raise TargetOutOfRange(f"{len(segs)} segments exceed the firmware's {model.max_segments}")
    return SegmentPlan(tuple(segs), tuple(float(n) * TICK for n in ticks))


def _estimate_velocities(enc: np.ndarray, ticks: np.ndarray) -> np.ndarray:
    vel = np.zeros_like(enc)
    if len(enc) > 2:
        vel[1:-1] = (enc[2:] - enc[:-2]) / (ticks[1:] + ticks[:-1])[:, None]
        # no overshoot where the motion reverses
        slopes = np.diff(enc, axis=0)
        vel[1:-1][slopes[1:] * slopes[:-1] <= 0] = 0.0
    return vel


def _segment(
    model: ArmModel, j: int, a: float, b: float, va: float, vb: float, n: int, k: int
) -> Segment:
    d = b - a
    a2 = (3 * d - (2 * va + vb) * n) / n**2
    a3 = (-2 * d + (va + vb) * n) / n**3
    coeffs = (round(a), round(64 * va), round(1024 * a2), round(32768 * a3))
    if any(not -32768 <= c <= 32767 for c in coeffs):
        raise TargetOutOfRange(
            f"segment {k + 1} of joint {j + 1} does not fit the 16-bit coefficients "
            "(too short for its distance): give it more time"
        )
    seg = Segment(int(round(b)), n, *coeffs)
    ts = np.linspace(0.0, n, _SAMPLES)
    pos = np.array([seg.position(x) for x in ts])
    m = model.motors[j]
    if pos.min() < m.encoder_min - 0.5 or pos.max() > m.encoder_max + 0.5:
        raise TargetOutOfRange(f"segment {k + 1} of joint {j + 1} leaves the encoder range")
    speed = np.abs(va + 2 * a2 * ts + 3 * a3 * ts**2).max()
    if speed > model.velocity_limit:
        raise TargetOutOfRange(
            f"segment {k + 1} of joint {j + 1} needs {speed:.0f} ticks per 10 ms "
            f"(limit {model.velocity_limit}): give it more time"
        )
    model.check_encoder(j + 1, seg.target)
    return seg


def hold_segment(position: int, duration: int) -> Segment:
    """A segment that holds `position` (ticks) for `duration` (10 ms units)."""
    return Segment(position, duration, position, 0, 0, 0)
