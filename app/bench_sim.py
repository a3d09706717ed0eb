"""`python -m app bench --sim`: simulated picks over objects and seeds (docs/sim.md
"Benchmark"). Each pick is `app.demo.run_pick`: a fresh simulated robot, the pick with a
place target over Zenoh, the world's true object pose at the end. Prints one line per pick
on stderr and the table (or `--json`) on stdout: success rate (placed within the
tolerance), median pick time of the placed picks (simulated and wall seconds, command to
end) and the share of the simulated time each stage took over all picks."""

from __future__ import annotations

import json
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .demo import STAGES, DemoError, PickReport, run_pick

DEFAULT_OBJECTS = ("box", "container", "cylinder", "mug", "cube-40", "block-47", "soap",
                   "can-46", "pill-bottle", "remote")


def summary(reports: list[PickReport]) -> dict[str, Any]:
    """Success rate, median times and per-stage time shares of the picks."""
    placed = [r for r in reports if r.placed]
    sim_total = sum(st.sim for r in reports for st in r.stages.values()) or 1.0
    wall_total = sum(st.wall for r in reports for st in r.stages.values()) or 1.0
    shares = {k: {"sim": round(sum(r.stages[k].sim for r in reports if k in r.stages)
                               / sim_total, 4),
                  "wall": round(sum(r.stages[k].wall for r in reports if k in r.stages)
                                / wall_total, 4)}
              for k in STAGES if any(k in r.stages for r in reports)}
    per_object: dict[str, dict[str, int]] = {}
    for r in reports:
        row = per_object.setdefault(r.object, {"picks": 0, "placed": 0})
        row["picks"] += 1
        row["placed"] += int(r.placed)
    return {
        "picks": len(reports), "placed": len(placed),
        "success_rate": round(len(placed) / len(reports), 4) if reports else 0.0,
        "median_sim_s": round(statistics.median(r.sim_time for r in placed), 2)
        if placed else None,
        "median_wall_s": round(statistics.median(r.wall_time for r in placed), 2)
        if placed else None,
        "stage_shares": shares, "per_object": per_object,
        "runs": [{"object": r.object, "seed": r.seed, "state": r.state, "error": r.error,
                  "placed": r.placed, "placement_error_m": r.placement_error,
                  "sim_s": round(r.sim_time, 2), "wall_s": round(r.wall_time, 2),
                  "message": r.message[:160]} for r in reports],
    }


def table(s: dict[str, Any]) -> str:
    lines = [f"picks {s['picks']}, placed within tolerance {s['placed']} "
             f"({100 * s['success_rate']:.0f} %); median placed pick {s['median_sim_s']} s "
             f"simulated, {s['median_wall_s']} s wall", "", "| object | picks | placed |",
             "|---|---|---|"]
    lines += [f"| {k} | {v['picks']} | {v['placed']} |" for k, v in s["per_object"].items()]
    lines += ["", "| stage | share of simulated time | share of wall time |", "|---|---|---|"]
    lines += [f"| {k} | {100 * v['sim']:.1f} % | {100 * v['wall']:.1f} % |"
              for k, v in s["stage_shares"].items()]
    lines += ["", "| object | seed | end | placed | error mm | sim s | wall s |",
              "|---|---|---|---|---|---|---|"]
    for r in s["runs"]:
        err = "" if r["placement_error_m"] is None else f"{1000 * r['placement_error_m']:.1f}"
        lines.append(f"| {r['object']} | {r['seed']} | {r['state']}"
                     f"{' ' + r['error'] if r['error'] else ''} | {r['placed']} | {err} | "
                     f"{r['sim_s']} | {r['wall_s']} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    from common.cli import OneLineParser

    ap = OneLineParser(prog="python -m app bench --sim",
                       description="simulated picks over objects and seeds")
    ap.add_argument("--sim", action="store_true", required=True)
    ap.add_argument("--objects", nargs="+", default=list(DEFAULT_OBJECTS))
    ap.add_argument("--seeds", type=int, default=2, help="seeds per object")
    ap.add_argument("--first-seed", type=int, default=0, help="the seeds are FIRST…FIRST+N-1")
    ap.add_argument("--time-scale", type=float, default=5.0)
    ap.add_argument("--timeout", type=float, default=900.0, help="s of wall time per pick")
    ap.add_argument("--out", help="directory for each pick's pictures and report")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from sim_stubs.world import OBJECT_NAMES

    bad = [o for o in args.objects if o not in OBJECT_NAMES]
    if bad:
        ap.error(f"--objects: {', '.join(bad)} not in {', '.join(OBJECT_NAMES)}")
    if args.seeds < 1:
        ap.error("--seeds: at least 1")
    if not 0 < args.time_scale <= 100:
        ap.error("--time-scale: must be in (0, 100]")
    reports: list[PickReport] = []
    for obj in args.objects:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            out = Path(args.out) / f"{obj}-{seed}" if args.out else None
            try:
                rep = run_pick(obj, seed, args.time_scale, out, timeout=args.timeout,
                               robot=f"bench{seed}")
            except DemoError as exc:
                rep = PickReport(obj, seed, args.time_scale, [], [], "not_started",
                                 "demo_error", str(exc))
            reports.append(rep)
            err = "-" if rep.placement_error is None else f"{1000 * rep.placement_error:.1f} mm"
            print(f"{obj} seed {seed}: {rep.state} {rep.error or ''} placed={rep.placed} "
                  f"({err}) {rep.sim_time:.0f} s sim / {rep.wall_time:.0f} s wall",
                  file=sys.stderr, flush=True)
    s = summary(reports)
    print(json.dumps(s, indent=2) if args.json else table(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
