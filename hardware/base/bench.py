"""Benchmarks of the base's pose estimate against the emulator (prints numbers; `--json`
for machine output):

    python -m hardware.base.bench drift [--seeds N] [--json] [--plot F.png]  # drift table
    python -m hardware.base.bench consistency [--seeds N] [--json]
    python -m hardware.base.bench identify [--seeds N] [--json]  # MotionNoise from drift

The emulator runs in-process on its own clock (no wall-clock waits). Each run places the
base at the map origin, drives a profile with odometry increments fed to the EKF every
SIP period (0.1 s), and optionally re-observes a landmark (the object) at the end.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from common.cli import OneLineParser

from .ekf import BasePoseEKF, MotionNoise, motion_jacobians
from .geometry import compose, relative, wrap_angle

SIP_PERIOD = 0.1
EVAL_SEED = 100_000
SPEED = 0.4  # m/s
TURN_RATE = 0.6  # rad/s
P0 = np.diag([1e-10, 1e-10, 1e-10])
LANDMARK = (0.6, 0.0, 0.0)  # the object, 0.6 m ahead of the stop pose (in its frame)
LANDMARK_R = np.diag([0.002**2, 0.002**2, math.radians(0.5) ** 2])  # camera + ICP


@dataclass(frozen=True)
class Run:
    """Final true pose, odometry pose (map, aligned at start), EKF mean and covariance,
    and the odometry increments the filter was fed (N × 3)."""

    truth: NDArray[np.float64]
    odometry: NDArray[np.float64]
    mean: NDArray[np.float64]
    covariance: NDArray[np.float64]
    increments: NDArray[np.float64]

    def error(self, which: str = "ekf") -> NDArray[np.float64]:
        est = self.mean if which == "ekf" else self.odometry
        e = self.truth - est
        e[2] = wrap_angle(e[2])
        return e

    def nees(self) -> float:
        e = self.error()
        return float(e @ np.linalg.solve(self.covariance, e))

    def in_ellipse(self, probability_bound: float = 5.991) -> bool:
        """True position inside the 95 % ellipse (χ²₂ 0.95 = 5.991)."""
        e = self.error()[:2]
        return bool(e @ np.linalg.solve(self.covariance[:2, :2], e) <= probability_bound)


def _segments(profile: str, distance: float) -> list[tuple[float, float, float]]:
    """(v, w, seconds) pieces of a profile."""
    if profile == "straight":
        return [(SPEED, 0.0, distance / SPEED)]
    if profile == "turn":
        return [(0.0, TURN_RATE, (math.pi / 2) / TURN_RATE), (SPEED, 0.0, distance / SPEED)]
    if profile == "arc":
        return [(SPEED, SPEED / 1.5, distance / SPEED)]
    raise ValueError(f"unknown profile {profile!r}")


def simulate(
    seed: int,
    distance: float,
    profile: str = "straight",
    noise: MotionNoise | None = None,
    reobserve: bool = False,
) -> Run:
    """One drive on a fresh emulator (seeded drift)."""
    from sim_stubs.base import PioneerEmulator  # lazy: a benchmark may compose layers

    emu = PioneerEmulator(seed=seed, realtime=False)
    ekf = BasePoseEKF((0.0, 0.0, 0.0), P0, noise or MotionNoise())
    last = emu.odometry_pose()
    increments: list[tuple[float, float, float]] = []

    def advance(seconds: float) -> None:
        nonlocal last
        for _ in range(max(1, round(seconds / SIP_PERIOD))):
            emu.step(SIP_PERIOD)
            now = emu.odometry_pose()
            increments.append(relative(last, now))
            ekf.predict(increments[-1])
            last = now

    for v, w, seconds in _segments(profile, distance):
        emu.set_velocity(v, w)
        advance(seconds)
        emu.set_velocity(0.0, 0.0)
        advance(2.0)  # decelerate to a stop
    truth = np.array(emu.true_pose())
    if reobserve:
        rng = np.random.default_rng(10_000 + seed)
        c, s = math.cos(truth[2]), math.sin(truth[2])
        lm = (truth[0] + c * LANDMARK[0], truth[1] + s * LANDMARK[0], truth[2])
        z = np.array(relative(truth, lm)) + rng.multivariate_normal(np.zeros(3), LANDMARK_R)
        ekf.update_landmark(z, lm, LANDMARK_R)
    emu.close()
    odometry = np.array(emu.odometry_pose())
    return Run(truth, odometry, ekf.mean, ekf.covariance, np.array(increments))


def consistency(
    runs: Sequence[Run],
) -> dict[str, float]:
    """ANEES with its two-sided 95 % χ² bounds, and the 95 %-ellipse coverage."""
    from scipy.stats import chi2

    n = len(runs)
    nees = np.array([r.nees() for r in runs])
    return {
        "runs": n,
        "anees": float(nees.mean()),
        "anees_low": float(chi2.ppf(0.025, 3 * n) / n),
        "anees_high": float(chi2.ppf(0.975, 3 * n) / n),
        "ellipse95_coverage": float(np.mean([r.in_ellipse() for r in runs])),
    }


PROFILES = tuple((p, d) for p in ("straight", "turn", "arc") for d in (1.0, 2.0, 5.0))


def identify(seeds: int) -> MotionNoise:
    """MotionNoise by moment matching over the PROFILES: the filter's final covariance
    is linear in the noise parameters (P0 = 0), so each parameter's covariance is
    propagated alone along each run's own increments, and the non-negative
    combination that best matches the odometry's empirical error moments (each
    profile's entries normalised by its variances) is taken."""
    from scipy.optimize import nnls

    names = [f.name for f in fields(MotionNoise)]
    unit = [MotionNoise(**{n: float(n == k) for n in names}) for k in names]
    rows, target = [], []
    for profile, dist in PROFILES:
        runs = [simulate(s, dist, profile) for s in range(seeds)]
        errors = np.array([r.error("odometry") for r in runs])
        moment = errors.T @ errors / len(runs)
        basis = sum(_unit_covariances(r.increments, unit) for r in runs) / len(runs)
        scale = np.sqrt(np.outer(np.diag(moment), np.diag(moment)))
        for i, j in zip(*np.triu_indices(3), strict=True):
            rows.append(basis[:, i, j] / scale[i, j])
            target.append(moment[i, j] / scale[i, j])
    p, _ = nnls(np.array(rows), np.array(target))
    return MotionNoise(**{n: float(v) for n, v in zip(names, p, strict=True)})


def _unit_covariances(
    increments: NDArray[np.float64], unit: Sequence[MotionNoise]
) -> NDArray[np.float64]:
    """(K, 3, 3): the covariance after `increments` from P0 = 0 with each noise model of
    `unit` alone (the same propagation as `ekf.propagate_covariance`, batched over K)."""
    P = np.zeros((len(unit), 3, 3))
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    for d in increments:
        F, G = motion_jacobians(pose, d)
        Q = np.array([G @ u.increment_covariance(d) @ G.T for u in unit])
        P = F @ P @ F.T + Q
        pose = compose(pose, d)
    return P


def _eval_seeds(n: int) -> range:
    """Seeds for evaluation, disjoint from the identification's (0 …)."""
    return range(EVAL_SEED, EVAL_SEED + n)


def drift_table(
    seeds: int, distances: Sequence[float] = (1.0, 2.0, 5.0), plot: str | None = None
) -> list[dict]:
    """One row per distance, without and with a re-observation; `plot`: also draw the
    final errors and the filter's 95 % ellipses into that PNG."""
    rows, groups = [], {}
    for dist in distances:
        for reobs in (False, True):
            print(f"drift: {dist:g} m, re-observed {reobs}", file=sys.stderr)
            runs = [simulate(s, dist, reobserve=reobs) for s in _eval_seeds(seeds)]
            groups[dist, reobs] = runs
            pos = lambda r, w: float(np.hypot(*r.error(w)[:2]))  # noqa: E731
            rows.append(
                {
                    "distance_m": dist,
                    "reobserved": reobs,
                    "odometry_rms_m": float(np.sqrt(np.mean([pos(r, "odom") ** 2 for r in runs]))),
                    "ekf_rms_m": float(np.sqrt(np.mean([pos(r, "ekf") ** 2 for r in runs]))),
                    "ekf_max_m": float(max(pos(r, "ekf") for r in runs)),
                    "predicted_sigma_m": float(
                        np.mean([math.sqrt(np.trace(r.covariance[:2, :2])) for r in runs])
                    ),
                    "heading_rms_rad": float(
                        np.sqrt(np.mean([r.error("ekf")[2] ** 2 for r in runs]))
                    ),
                    **{k: v for k, v in consistency(runs).items() if k != "runs"},
                }
            )
    if plot:
        _plot_drift(groups, distances, plot)
    return rows


def _plot_drift(groups: dict, distances: Sequence[float], path: str) -> None:
    """Final position errors (truth − estimate, mm, map x/y) per distance: odometry only
    and after one re-observation, each with the filter's mean 95 % ellipse."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(distances), figsize=(4.2 * len(distances), 4.4))
    t = np.linspace(0, 2 * np.pi, 100)
    circle = np.vstack([np.cos(t), np.sin(t)]) * math.sqrt(5.991)
    for ax, dist in zip(np.atleast_1d(axes), distances, strict=True):
        for reobs, colour, label in ((False, "0.55", "odometry only"), (True, "C0", "re-observed")):
            runs = groups[dist, reobs]
            e = np.array([r.error()[:2] for r in runs]) * 1000
            ax.scatter(e[:, 0], e[:, 1], s=6, color=colour, alpha=0.6, label=label)
            P = np.mean([r.covariance[:2, :2] for r in runs], axis=0) * 1e6
            ell = np.linalg.cholesky(P) @ circle
            ax.plot(ell[0], ell[1], color=colour, lw=1.5)
        ax.set_title(f"{dist:g} m straight drive")
        ax.set_xlabel("error along x (mm)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("error along y (mm)")
    np.atleast_1d(axes)[0].legend(loc="upper left", fontsize=8)
    fig.suptitle("Base pose error at the stop pose, with the EKF's 95 % ellipse")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    ap = OneLineParser(prog="python -m hardware.base.bench", description=__doc__)
    ap.add_argument("what", choices=("drift", "consistency", "identify"))
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--plot", metavar="FILE.png", help="drift: also draw the errors")
    args = ap.parse_args(argv)
    if args.seeds < 2:
        ap.error("--seeds must be at least 2")
    if args.what == "identify":
        result: object = identify(args.seeds).__dict__
    elif args.what == "consistency":
        result = {
            f"{p}_{d:g}m": consistency([simulate(s, d, p) for s in _eval_seeds(args.seeds)])
            for p in ("straight", "turn", "arc")
            for d in (1.0, 2.0, 5.0)
        }
    else:
        result = drift_table(args.seeds, plot=args.plot)
    if args.json:
        print(json.dumps(result))
    elif isinstance(result, list):
        cols = list(result[0])
        print(" ".join(f"{c:>18}" for c in cols))
        for row in result:
            print(
                " ".join(
                    f"{row[c]:>18.4g}" if isinstance(row[c], float) else f"{row[c]!s:>18}"
                    for c in cols
                )
            )
    else:
        for k, v in result.items():  # type: ignore[union-attr]
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
