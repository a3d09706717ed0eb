"""The base's pose estimate in the `map` frame (REP-105): an extended Kalman filter
(filterpy) over (x, y, theta), predicted from odometry increments and corrected by the
measured pose of a known landmark (the object the pick task re-observes with the wrist
camera). Pure: numpy arrays in, numpy arrays out; no I/O. Model and identification:
docs/base.md.

    ekf = BasePoseEKF(x0=(0, 0, 0), P0=np.diag([1e-6, 1e-6, 1e-6]), noise=MotionNoise())
    ekf.predict((0.03, 0.0, 0.001))                       # from the driver, per SIP
    ekf.update_landmark(seen_in_base, landmark_in_map, R)  # (x, y, theta) each
    ekf.mean, ekf.covariance
    predict_covariance(P0, start, goal, noise)            # at a future stop pose
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import ArrayLike, NDArray

from .geometry import compose, relative, wrap_angle
from .noise import NOISE_FILE, MotionNoise

__all__ = [
    "NOISE_FILE",
    "BasePoseEKF",
    "MotionNoise",
    "planned_poses",
    "predict_covariance",
    "propagate_covariance",
    "relative",
    "compose",
]


def _vector(value: ArrayLike, name: str, n: int = 3) -> NDArray[np.float64]:
    a = np.asarray(value, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must have {n} numbers, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a}")
    return a


def _covariance(value: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(value, dtype=float)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite 3 × 3 matrix, got shape {a.shape}")
    if not np.allclose(a, a.T, atol=1e-12) or np.linalg.eigvalsh((a + a.T) / 2).min() < -1e-12:
        raise ValueError(f"{name} must be symmetric positive semi-definite")
    return (a + a.T) / 2


def motion_jacobians(
    pose: Sequence[float], delta: Sequence[float]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """F = ∂compose/∂pose and G = ∂compose/∂delta at (pose, delta)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = delta[0], delta[1]
    F = np.array([[1.0, 0.0, -s * dx - c * dy], [0.0, 1.0, c * dx - s * dy], [0.0, 0.0, 1.0]])
    G = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return F, G


def _landmark_h(x: NDArray[np.float64], landmark: NDArray[np.float64]) -> NDArray[np.float64]:
    """The landmark's pose seen from base_link when the base is at x (column vectors)."""
    return np.array(relative(x[:, 0], landmark)).reshape(3, 1)


def _landmark_H(x: NDArray[np.float64], landmark: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = math.cos(x[2, 0]), math.sin(x[2, 0])
    ex, ey = landmark[0] - x[0, 0], landmark[1] - x[1, 0]
    return np.array([[-c, -s, -s * ex + c * ey], [s, -c, -c * ex - s * ey], [0.0, 0.0, -1.0]])


def _residual(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    r = a - b
    r[2, 0] = wrap_angle(float(r[2, 0]))
    return r


class BasePoseEKF:
    """State (x, y, theta) of base_link in `map` (m, rad) and its covariance."""

    def __init__(self, x0: ArrayLike, P0: ArrayLike, noise: MotionNoise | None = None) -> None:
        self.noise = noise or MotionNoise()
        self._kf = ExtendedKalmanFilter(dim_x=3, dim_z=3)
        x = _vector(x0, "x0")
        x[2] = wrap_angle(x[2])
        self._kf.x = x.reshape(3, 1)
        self._kf.P = _covariance(P0, "P0")
        self._delta = np.zeros(3)
        self._kf.predict_x = self._predict_x
        self.last_nis: float | None = None

    @property
    def mean(self) -> NDArray[np.float64]:
        """(3,) x, y (m), theta (rad) in map."""
        return self._kf.x[:, 0].copy()

    @property
    def covariance(self) -> NDArray[np.float64]:
        """(3, 3) over (x, y, theta) in map."""
        return self._kf.P.copy()

    def _predict_x(self, u: object = 0) -> None:
        self._kf.x = np.array(compose(self._kf.x[:, 0], self._delta)).reshape(3, 1)

    def predict(self, odom_delta: ArrayLike) -> None:
        """Move by the odometry increment (dx, dy, dtheta) given in the previous base
        frame (m, rad); the covariance grows by the motion noise of that increment."""
        delta = _vector(odom_delta, "odom_delta")
        F, G = motion_jacobians(self._kf.x[:, 0], delta)
        self._kf.F = F
        self._kf.Q = G @ self.noise.increment_covariance(delta) @ G.T
        self._delta = delta
        self._kf.predict()

    def update_landmark(
        self,
        measured_in_base: ArrayLike,
        landmark_in_map: ArrayLike,
        R: ArrayLike,
        gate: float | None = None,
    ) -> bool:
        """Correct with a landmark's pose (x, y, theta) measured in base_link, whose pose
        in map is known, with measurement covariance R (3 × 3, m², rad²). `gate`: skip
        the update (state untouched, False returned) when the normalised innovation
        squared exceeds it (e.g. 16.27, χ²₃ at 0.999: a wrong registration). The NIS is
        kept in `last_nis` either way."""
        z = _vector(measured_in_base, "measured_in_base").reshape(3, 1)
        landmark = _vector(landmark_in_map, "landmark_in_map")
        R = _covariance(R, "R")
        kf = self._kf
        x = kf.x
        y = _residual(z, _landmark_h(x, landmark))
        H = _landmark_H(x, landmark)
        S = H @ kf.P @ H.T + R
        self.last_nis = float((y.T @ np.linalg.solve(S, y))[0, 0])
        if gate is not None and self.last_nis > gate:
            return False
        kf.update(
            z,
            _landmark_H,
            _landmark_h,
            R,
            args=(landmark,),
            hx_args=(landmark,),
            residual=_residual,
        )
        kf.x[2, 0] = wrap_angle(float(kf.x[2, 0]))
        kf.P = (kf.P + kf.P.T) / 2
        return True

    def update_pose(self, measured: ArrayLike, R: ArrayLike, gate: float | None = None
                    ) -> bool:
        """Correct with a direct measurement of the base's pose (x, y, theta) in map and
        its covariance R (3 × 3, m², rad²): e.g. the pose that brings the object seen from
        here onto its model, where the object's model is the map's landmark. `gate` and
        `last_nis` as :meth:`update_landmark`."""
        z = _vector(measured, "measured").reshape(3, 1)
        R = _covariance(R, "R")
        kf = self._kf
        y = _residual(z, kf.x)
        S = kf.P + R
        self.last_nis = float((y.T @ np.linalg.solve(S, y))[0, 0])
        if gate is not None and self.last_nis > gate:
            return False
        kf.update(z, _identity_H, _identity_h, R, residual=_residual)
        kf.x[2, 0] = wrap_angle(float(kf.x[2, 0]))
        kf.P = (kf.P + kf.P.T) / 2
        return True


def _identity_H(x: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.eye(3)


def _identity_h(x: NDArray[np.float64]) -> NDArray[np.float64]:
    return x


def propagate_covariance(
    P0: ArrayLike, poses: ArrayLike, noise: MotionNoise
) -> NDArray[np.float64]:
    """Covariance after driving through `poses` (N × 3, map, the first is the start)
    from covariance `P0`, with odometry increments between consecutive poses."""
    P = _covariance(P0, "P0")
    path = np.asarray(poses, dtype=float)
    if path.ndim != 2 or path.shape[1] != 3 or not np.all(np.isfinite(path)):
        raise ValueError(f"poses must be a finite N × 3 array, got shape {path.shape}")
    for a, b in zip(path[:-1], path[1:], strict=True):
        delta = relative(a, b)
        F, G = motion_jacobians(a, delta)
        P = F @ P @ F.T + G @ noise.increment_covariance(delta) @ G.T
    return (P + P.T) / 2


def planned_poses(
    start: ArrayLike, goal: ArrayLike, step: float = 0.01, turn_step: float = math.radians(1)
) -> NDArray[np.float64]:
    """The drive a base takes from `start` to `goal` (map): turn to face the goal, drive
    straight, turn to the goal heading; sampled every `step` m and `turn_step` rad."""
    s, g = _vector(start, "start"), _vector(goal, "goal")
    dist = math.hypot(g[0] - s[0], g[1] - s[1])
    poses = [tuple(s)]

    def turn_to(heading: float) -> None:
        th0 = poses[-1][2]
        dth = wrap_angle(heading - th0)
        n = max(1, math.ceil(abs(dth) / turn_step))
        x, y = poses[-1][0], poses[-1][1]
        poses.extend((x, y, wrap_angle(th0 + dth * k / n)) for k in range(1, n + 1))

    if dist > 1e-3:
        heading = math.atan2(g[1] - s[1], g[0] - s[0])
        turn_to(heading)
        n = max(1, math.ceil(dist / step))
        x0, y0 = poses[-1][0], poses[-1][1]
        c, sn = math.cos(heading), math.sin(heading)
        poses.extend(
            (x0 + c * dist * k / n, y0 + sn * dist * k / n, heading) for k in range(1, n + 1)
        )
    turn_to(g[2])
    return np.array(poses)


def predict_covariance(
    P0: ArrayLike, start: ArrayLike, goal: ArrayLike, noise: MotionNoise | None = None
) -> NDArray[np.float64]:
    """The covariance (3 × 3, map) the filter will hold at the stop pose `goal` after the
    planned drive from `start` (turn, straight, turn) without any re-observation."""
    return propagate_covariance(P0, planned_poses(start, goal), noise or MotionNoise())
