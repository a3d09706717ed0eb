"""Benchmarks of the planner against the seed paper (docs/method.md §4): Table 1, Fig. 6/7,
scaling with the number of voxels, peak memory on a large cloud.

Times are medians (and minima) of repeated warm runs on one core (BLAS/OpenMP threads pinned to one
before numpy loads, and the process pinned to one CPU where the OS allows), cloud in,
ranked grasps out, voxelisation included. The paper's times are for a Pentium IV 2.8 GHz.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402

from grasp.cloud import OrientedCloud  # noqa: E402
from grasp.config import PlannerConfig  # noqa: E402
from grasp.planner import PlanResult, plan  # noqa: E402
from grasp.shapes import make_shape  # noqa: E402

PAPER_TIME_S = {"box": 3.25, "notched-box": None, "ellipsoid": 0.97, "sphere": 0.88,
                "cylinders": 1.53}
PAPER_VOXELS = {"box": 515, "notched-box": None, "ellipsoid": 107, "sphere": 77, "cylinders": 264}
TABLE = 0.0  # the shapes stand on z = 0
PAPER_ARM_BASE = (-0.200, 0.0, 0.2015, 0.0)
"""The paper's setting: the Katana on the table, the object 200 mm in front of its base axis
(base frame at the shoulder, 0.2015 m above the table)."""


def pin_one_core() -> None:
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    except (AttributeError, OSError):
        pass


def progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def timed_plan(cloud: OrientedCloud, repeats: int, **kwargs) -> tuple[PlanResult, float]:
    """The plan and the median wall time (s) of ``repeats`` warm runs."""
    result, times = _timed(cloud, repeats, **kwargs)
    return result, statistics.median(times)


def _timed(cloud: OrientedCloud, repeats: int, **kwargs) -> tuple[PlanResult, list[float]]:
    result = plan(cloud, **kwargs)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = plan(cloud, **kwargs)
        times.append(time.perf_counter() - t0)
    return result, times


def table1(repeats: int = 7, noise: str = "none", seed: int = 0) -> list[dict]:
    rows = []
    for name, paper in PAPER_TIME_S.items():
        progress(f"table1: {name} …")
        cloud = make_shape(name, noise=noise, seed=seed)
        result, times = _timed(cloud, repeats, table=TABLE)
        seconds = statistics.median(times)
        full = plan(cloud, table=TABLE, exhaustive=True)
        best = result.grasps[0].to_json() if result.grasps else None
        with_arm, arm_seconds = timed_plan(cloud, repeats, table=TABLE, reach=_paper_arm())
        rows.append({
            "model": name, "oriented_points": len(cloud), "voxels": result.model.voxels,
            "solid_voxels": result.model.solid_voxels, "candidates": result.candidates,
            "feasible": full.feasible, "time_s": seconds, "time_min_s": min(times),
            "paper_time_s": paper,
            "paper_voxels": PAPER_VOXELS[name], "speedup": paper / seconds if paper else None,
            "best": best, "time_arm_s": arm_seconds, "arm_ratio": arm_seconds / seconds,
            "grasps_with_arm": len(with_arm.grasps),
        })
        if name == "cylinders":  # the paper's 264 voxels mean coarser voxels for this model
            coarse, coarse_s = timed_plan(cloud, repeats, config=PlannerConfig(voxel_size=0.010),
                                          table=TABLE)
            rows[-1]["coarse"] = {"voxel_size": 0.010, "voxels": coarse.model.voxels,
                                  "time_s": coarse_s, "grasps": len(coarse.grasps)}
    return rows


def _paper_arm():
    from grasp.entry import katana_reach

    return katana_reach(PAPER_ARM_BASE)


def top_profile(result: PlanResult, gravity=(0.0, 0.0, -1.0), tilt_deg: float = 10.0
                ) -> list[list[float | None]]:
    """[y, F] along the long axis for grasps from straight above (Fig. 6/7).

    One entry per surface-voxel column (y of the voxel centres); F is the best score of
    the feasible grasps whose approach is within ``tilt_deg`` of gravity and whose origin
    lies in that column, None where there is none.
    """
    g = np.asarray(gravity, dtype=float)
    g /= np.linalg.norm(g)
    size = result.model.voxel_size
    columns = np.unique(np.round(result.model.surface_centres[:, 1] / size * 2) / 2) * size
    best = {round(float(y), 6): None for y in columns}
    cos_tilt = np.cos(np.radians(tilt_deg))
    for grasp in result.grasps:
        if grasp.pose[:3, 2] @ g < cos_tilt:
            continue
        y = columns[np.argmin(np.abs(columns - grasp.pose[1, 3]))]
        key = round(float(y), 6)
        if abs(y - grasp.pose[1, 3]) <= size / 2 and (best[key] is None or grasp.score < best[key]):
            best[key] = grasp.score
    return [[y, f] for y, f in best.items()]


def profile(seed: int = 1) -> dict:
    out: dict = {}
    for name in ("box", "notched-box"):
        out[name] = {}
        for label, noise in (("clean", "none"), ("noisy", "paper")):
            progress(f"profile: {name} {label} …")
            result = plan(make_shape(name, noise=noise, seed=seed), table=TABLE, top=1_000_000,
                          exhaustive=True)
            out[name][label] = top_profile(result)
    return out


SCALING_FACTORS = (1, 2, 4, 8, 16)


def scaling(repeats: int = 3, factors=SCALING_FACTORS) -> list[dict]:
    """The box lengthened along y (points in proportion): time against voxels.

    Per factor: surface and solid voxels, candidates, the median plan time and its main
    stages (the contact term F1, the balance term F2, hand collision), and the time per
    surface voxel, which stays flat when the cost is linear in the voxels.
    """
    rows = []
    for k in factors:
        progress(f"scaling: box ×{k} …")
        cloud = make_shape("box", 8400 * k)
        stretched = OrientedCloud(cloud.points * np.array([1.0, k, 1.0]), cloud.normals)
        result, times = _timed(stretched, repeats, table=TABLE)
        seconds = statistics.median(times)
        stages = {key: result.timing[key] for key in ("model_s", "contact_s", "balance_s",
                                                       "collision_s")}
        rows.append({"factor": k, "length_m": 0.120 * k, "oriented_points": len(stretched),
                     "voxels": result.model.voxels, "solid_voxels": result.model.solid_voxels,
                     "candidates": result.candidates, "time_s": seconds,
                     "time_min_s": min(times), "stages_s": stages,
                     "per_voxel_us": seconds / result.model.voxels * 1e6,
                     "grasps": len(result.grasps)})
    return rows


@dataclass(frozen=True)
class MemoryReport:
    oriented_points: int
    voxels: int
    time_s: float
    peak_mb: float
    max_rss_mb: float


def memory(points: int = 100_000) -> MemoryReport:
    """Peak memory of planning on a ``points``-point noisy box: the plan's own allocations
    (numpy's included, via tracemalloc) and the whole process's peak resident set."""
    import resource
    import tracemalloc

    cloud = make_shape("box", points, noise="paper", seed=3)
    plan(cloud, table=TABLE)  # warm: imports and caches are not the plan's memory
    tracemalloc.start()
    t0 = time.perf_counter()
    result = plan(cloud, table=TABLE)
    seconds = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    return MemoryReport(points, result.model.voxels, seconds, peak / 2**20, rss)


__all__ = ["SCALING_FACTORS", "memory", "pin_one_core", "profile", "scaling", "table1",
           "top_profile"]
