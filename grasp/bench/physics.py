"""``python -m grasp.bench physics``: does the planned grasp lift the object? (docs/method.md)

Each object of :data:`sim_stubs.physics.objects.OBJECTS` is placed at ``seeds`` random poses
(yaw, a centimetre of shift) and settles on the table; the robot's cloud is made of what
cameras orbiting it see (:func:`sim_stubs.physics.view.robot_cloud`: no bottom, the paper's
noise, the table cut); every planner — this planner and the two baselines of
:mod:`grasp.bench.baselines` — plans on that same cloud, and its top-1 grasp runs the
lift-and-shake protocol of :mod:`sim_stubs.physics.lift` from the same settled state.
MuJoCo and the object set are imported here lazily: this is an entry point.
"""

from __future__ import annotations

import math
import statistics
import time
import zlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasp.config import PlannerConfig
from grasp.planner import plan

PLANNERS = ("planner", "random-antipodal", "top-down-centroid")
TABLE = 0.0


@dataclass(frozen=True)
class Trial:
    object: str
    category: str
    seed: int
    planner: str
    label: str
    plan_s: float
    width: float | None
    shift: float | None
    turn: float | None

    @property
    def held(self) -> bool:
        return self.label in ("firm", "slipped")


def _plan_with(name: str, cloud, config: PlannerConfig, reach, rng):
    """(pose, width, PlanResult or None) of the top-1 grasp, or None."""
    from grasp.bench.baselines import random_antipodal, top_down_centroid

    if name == "planner":
        result = plan(cloud, config, table=TABLE, reach=reach, top=1)
        if not result.grasps:
            return None, result
        g = result.grasps[0]
        return (g.pose, g.width), result
    if name == "random-antipodal":
        return random_antipodal(cloud, config, table=TABLE, rng=rng, reach=reach), None
    return top_down_centroid(cloud, config, table=TABLE, reach=reach), None


def run(objects: list[str] | None = None, seeds: int = 2, squeeze: float = 10.0,
        friction: float = 0.5, planners: tuple[str, ...] = PLANNERS,
        arm_base: tuple[float, float, float, float] | None = None,
        config: PlannerConfig | None = None, pictures: str | None = None,
        progress=None) -> list[Trial]:
    """Every (object, seed, planner) trial. ``arm_base``: the Katana's base relative to the
    object's settled position (x, y, z m, yaw rad), adding its reach to every planner."""
    from sim_stubs.physics.lift import LiftScene
    from sim_stubs.physics.objects import OBJECTS
    from sim_stubs.physics.view import robot_cloud

    config = config or PlannerConfig()
    names = objects or list(OBJECTS)
    unknown = [n for n in names if n not in OBJECTS]
    if unknown:
        raise ValueError(f"unknown object(s): {', '.join(unknown)} "
                         f"(known: {', '.join(OBJECTS)})")
    trials: list[Trial] = []
    for name in names:
        obj = OBJECTS[name]
        for seed in range(seeds):
            rng = np.random.default_rng([zlib.crc32(name.encode()), seed])
            scene = LiftScene(obj, xy=tuple(rng.uniform(-0.01, 0.01, 2)),
                              yaw=float(rng.uniform(0, 2 * math.pi)), hand=config.hand,
                              squeeze=squeeze, friction=friction)
            pose = scene.settle()
            cloud = robot_cloud(obj, pose, seed=int(rng.integers(1 << 31)))
            reach = None
            if arm_base is not None:
                from grasp.entry import katana_reach

                x, y, z, yaw = arm_base
                reach = katana_reach((pose[0, 3] + x, pose[1, 3] + y, z, yaw))
            for planner in planners:
                t0 = time.perf_counter()
                found, result = _plan_with(planner, cloud, config, reach,
                                           np.random.default_rng([seed, 7]))
                seconds = time.perf_counter() - t0
                if found is None:
                    trial = Trial(name, obj.category, seed, planner, "no grasp", seconds,
                                  None, None, None)
                else:
                    out = scene.lift(*found)
                    trial = Trial(name, obj.category, seed, planner, out.label, seconds,
                                  found[1], _finite(out.shift), _finite(out.turn))
                trials.append(trial)
                if pictures and trial.label != "firm":
                    _picture(pictures, trial, cloud, found, result, config)
                if progress:
                    progress(f"physics: {name} #{seed} {planner}: {trial.label}")
    return trials


def _finite(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)


def _picture(folder: str, trial: Trial, cloud, found, result, config: PlannerConfig) -> None:
    from grasp.render import render_grasp

    Path(folder).mkdir(parents=True, exist_ok=True)
    path = Path(folder) / f"{trial.object}-{trial.seed}-{trial.planner}.png"
    model = result.model if result is not None else None
    pose, width = found if found is not None else (None, None)
    reason = result.reason if (result is not None and found is None) else None
    render_grasp(cloud, model, pose, width, path, hand=config.hand, table=TABLE,
                 title=f"{trial.object} #{trial.seed}, {trial.planner}: {trial.label}"
                       + (f" ({reason})" if reason else ""))


def summary(trials: list[Trial]) -> dict:
    """Per planner overall and per object: success, firm, labels, planning time."""
    out: dict = {"planners": {}, "objects": {}}
    by_planner: dict[str, list[Trial]] = {}
    for t in trials:
        by_planner.setdefault(t.planner, []).append(t)
        row = out["objects"].setdefault(t.object, {"category": t.category})
        row.setdefault(t.planner, []).append(t.label)
        row.setdefault("plan_ms", {}).setdefault(t.planner, []).append(1000 * t.plan_s)
    for row in out["objects"].values():
        row["plan_ms"] = {p: statistics.median(v) for p, v in row["plan_ms"].items()}
    for name, ts in by_planner.items():
        n = len(ts)
        times = [t.plan_s for t in ts]
        out["planners"][name] = {
            "trials": n, "success": sum(t.held for t in ts) / n,
            "firm": sum(t.label == "firm" for t in ts) / n,
            "labels": dict(Counter(t.label for t in ts)),
            "plan_ms_median": 1000 * statistics.median(times),
            "plan_ms_max": 1000 * max(times),
        }
    return out


def print_report(trials: list[Trial], settings: str) -> None:
    s = summary(trials)
    planners = [p for p in PLANNERS if p in s["planners"]]
    print(f"physics lift test: {settings}")
    head = "".join(f" {p[:24]:>24}" for p in planners)
    print(f"{'object':<18} {'category':<14}{head}")
    for name, row in s["objects"].items():
        cells = ""
        for p in planners:
            labels = row.get(p, [])
            held = sum(lbl in ("firm", "slipped") for lbl in labels)
            firm = sum(lbl == "firm" for lbl in labels)
            bad = ",".join(sorted({_short(lbl) for lbl in labels if lbl != "firm"}))
            ms = row["plan_ms"].get(p, 0.0)
            cells += f" {f'{held}/{len(labels)} {firm}/{len(labels)} {ms:.0f}ms {bad}':>24}"
        print(f"{name:<18} {row['category']:<14}{cells}")
    print("(held n/N, firm n/N, median planning time, failure labels)")
    for p in planners:
        r = s["planners"][p]
        labels = ", ".join(f"{k}: {v}" for k, v in sorted(r["labels"].items()))
        print(f"{p:<18} success {100 * r['success']:5.1f} %  firm {100 * r['firm']:5.1f} %  "
              f"plan median {r['plan_ms_median']:.0f} ms, max {r['plan_ms_max']:.0f} ms  "
              f"({r['trials']} trials; {labels})")


def _short(label: str) -> str:
    return {"slipped": "slip", "dropped": "drop", "collision at pregrasp": "pre",
            "hits table": "table", "no grasp": "none"}.get(label, label)


def settings_text(seeds: int, squeeze: float, friction: float, arm_base, config) -> str:
    arm = (f", arm base {','.join(f'{v:g}' for v in arm_base)} from the object"
           if arm_base else "")
    return (f"{seeds} pose(s) per object, squeeze {squeeze:g} N per pad, µ {friction:g}, "
            f"opening {config.hand.max_opening * 1000:.0f} mm{arm}")


__all__ = ["PLANNERS", "Trial", "print_report", "run", "settings_text", "summary"]
