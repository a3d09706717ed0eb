"""``python -m grasp.bench table1|profile|scaling|memory [--json]`` (docs/method.md)."""

from __future__ import annotations

import json
import sys
from dataclasses import asdict

from common.cli import OneLineParser, bounded_float, fail, float_list
from grasp.bench import (
    SCALING_FACTORS,
    memory,
    pin_one_core,
    profile,
    progress,
    scaling,
    table1,
)

PROG = "python -m grasp.bench"


def _plot_profile(data: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, label in zip(axes, ("clean", "noisy"), strict=True):
        for name, style in (("box", "o-"), ("notched-box", "s-")):
            pts = data[name][label]
            ys = [y * 1000 for y, _ in pts]
            fs = [np.nan if f is None else f for _, f in pts]  # NaN: the line breaks there
            line, = ax.semilogy(ys, fs, style, label=name, ms=4)
            missing = [y for y, f in zip(ys, fs, strict=True) if np.isnan(f)]
            ax.plot(missing, [1.2] * len(missing), "x", color=line.get_color(), ms=6)
        ax.axvspan(-10, 10, color="0.9", zorder=0, label="notch (notched box)")
        ax.set_title(f"grasps from straight above, {label} model"
                     + (" (paper's noise)" if label == "noisy" else ""))
        ax.set_xlabel("position along the long axis y (mm)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("best F (lower is better; ×: no feasible grasp)")
    axes[0].legend(fontsize=8)
    fig.suptitle("F against position (the seed paper's Fig. 6 and 7)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _demo(out: str) -> None:
    """The planner's demonstration: Table 1 against the paper, a picture of each shape's
    best grasps (on the table, with the Katana 200 mm away as in the paper), Fig. 6/7."""
    from pathlib import Path

    from grasp.bench import PAPER_ARM_BASE, TABLE
    from grasp.entry import katana_reach
    from grasp.planner import plan
    from grasp.ply import write_ply
    from grasp.render import render_plan
    from grasp.shapes import SHAPES, make_shape

    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    rows = table1(3)
    _print_table1(rows)
    reach = katana_reach(PAPER_ARM_BASE)
    for name in SHAPES:
        cloud = make_shape(name, noise="paper", seed=1)
        write_ply(folder / f"{name}.ply", cloud, comment=f"{name}, the paper's noise")
        for label, kwargs in (("", {}), ("-katana", {"reach": reach})):
            result = plan(cloud, table=TABLE, **kwargs)
            path = folder / f"{name}{label}.png"
            render_plan(result, path, table=TABLE)
            best = (f"best F = {result.grasps[0].score:.3g}" if result.grasps
                    else f"none: {result.reason}")
            progress(f"wrote {path} ({best})")
    _plot_profile(profile(), str(folder / "profile.png"))
    progress(f"wrote {folder / 'profile.png'}")


def _print_table1(rows: list[dict]) -> None:
    print(f"{'model':<12} {'points':>7} {'voxels':>7} {'(paper)':>7} {'solid':>6} {'cands':>6} "
          f"{'feasible':>8} {'time ms':>8} {'min ms':>7} {'paper ms':>8} {'speed-up':>8} "
          f"{'arm ×':>6}  "
          f"best F (S, width)")
    for r in rows:
        paper = f"{r['paper_time_s'] * 1000:.0f}" if r["paper_time_s"] else "—"
        speed = f"{r['speedup']:.0f}×" if r["speedup"] else "—"
        pv = r["paper_voxels"] or "—"
        b = r["best"]
        best = f"{b['F']:.3g} ({b['contacts']}, {b['width'] * 1000:.1f} mm)" if b else "none"
        print(f"{r['model']:<12} {r['oriented_points']:>7} {r['voxels']:>7} {pv:>7} "
              f"{r['solid_voxels']:>6} {r['candidates']:>6} {r['feasible']:>8} "
              f"{r['time_s'] * 1000:>8.2f} {r['time_min_s'] * 1000:>7.2f} {paper:>8} {speed:>8} "
              f"{r['arm_ratio']:>6.2f}  {best}")
        if "coarse" in r:
            c = r["coarse"]
            print(f"{'  @ 10 mm':<12} {'':>7} {c['voxels']:>7} {pv:>7} {'':>6} {'':>6} {'':>8} "
                  f"{c['time_s'] * 1000:>8.2f} {'':>7} {paper:>8} "
                  f"{r['paper_time_s'] / c['time_s']:>7.0f}×")


def _physics(args) -> int:
    from grasp.bench.physics import PLANNERS, print_report, run, settings_text, summary
    from grasp.config import ConfigError, load_config

    if args.seeds < 1:
        fail(PROG, "--seeds must be at least 1")
    try:
        config = load_config(args.config)
    except ConfigError as exc:
        fail(PROG, str(exc))
    planners = tuple(p for p in PLANNERS if p in (args.planner or PLANNERS))
    try:
        trials = run(args.objects, args.seeds, args.squeeze, args.friction, planners,
                     args.arm_base, config, args.pictures, progress)
    except ValueError as exc:
        fail(PROG, str(exc))
    text = settings_text(args.seeds, args.squeeze, args.friction, args.arm_base, config)
    if args.json:
        print(json.dumps({"settings": text, **summary(trials),
                          "trials": [asdict(t) for t in trials]}, indent=1))
    else:
        print_report(trials, text)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog=PROG, description="Planner benchmarks against the seed paper.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    t = sub.add_parser("table1", help="the paper's Table 1: voxels, candidates, time")
    t.add_argument("--json", action="store_true")
    t.add_argument("--repeats", type=int, default=7)
    t.add_argument("--noise", choices=("none", "paper"), default="none")
    p = sub.add_parser("profile", help="F along the long axis, grasps from above (Fig. 6/7)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", metavar="OUT.png", default=None)
    p.add_argument("--seed", type=int, default=1)
    s = sub.add_parser("scaling", help="time against voxels: the box lengthened ×1 … ×16")
    s.add_argument("--json", action="store_true")
    s.add_argument("--repeats", type=int, default=3)
    s.add_argument("--factors", type=int, nargs="+", default=list(SCALING_FACTORS),
                   metavar="K", help="lengthen the box K times (default 1 2 4 8 16)")
    d = sub.add_parser("demo", help="plan on the paper's shapes: Table 1, pictures, Fig. 6/7")
    d.add_argument("--out", default="out/demo", metavar="DIR")
    m = sub.add_parser("memory", help="peak memory planning on a 100,000-point cloud")
    m.add_argument("--json", action="store_true")
    m.add_argument("--points", type=int, default=100_000)
    ph = sub.add_parser("physics", help="lift-and-shake test in MuJoCo: planner vs baselines")
    ph.add_argument("--json", action="store_true")
    ph.add_argument("--objects", nargs="+", default=None, metavar="NAME",
                    help="objects of the set (default: all)")
    ph.add_argument("--seeds", type=int, default=2, help="random poses per object (default 2)")
    ph.add_argument("--squeeze", type=bounded_float(0.0, 1000.0), default=25.0, metavar="N",
                    help="force limit per pad (N, default 25)")
    ph.add_argument("--friction", type=bounded_float(0.0, 5.0), default=0.8, metavar="MU",
                    help="friction coefficient of object, pads and table (default 0.8)")
    ph.add_argument("--planner", nargs="+", default=None, metavar="NAME",
                    choices=("planner", "random-antipodal", "top-down-centroid"),
                    help="planners to run (default: the planner and both baselines)")
    ph.add_argument("--arm-base", type=float_list(4, "--arm-base"), default=None,
                    metavar="X,Y,Z,YAW",
                    help="the Katana's base relative to the object (m, rad), e.g. "
                         "-0.2,0,0.2015,0: adds its reach to every planner")
    ph.add_argument("--config", default=None, metavar="FILE.toml")
    ph.add_argument("--pictures", default=None, metavar="DIR",
                    help="write a picture of each trial that is not firm")
    args = parser.parse_args(argv)
    pin_one_core()
    if args.command == "physics":
        return _physics(args)

    if args.command == "table1":
        rows = table1(max(1, args.repeats), noise=args.noise)
        print(json.dumps({"rows": rows}, indent=1)) if args.json else _print_table1(rows)
    elif args.command == "profile":
        data = profile(seed=args.seed)
        if args.plot:
            _plot_profile(data, args.plot)
            progress(f"wrote {args.plot}")
        if args.json:
            print(json.dumps(data))
        else:
            for name, series in data.items():
                for label, pts in series.items():
                    text = " ".join(f"{y * 1000:+.1f}:{'—' if f is None else f'{f:.3g}'}"
                                    for y, f in pts)
                    print(f"{name:<12} {label:<6} {text}")
    elif args.command == "demo":
        _demo(args.out)
    elif args.command == "scaling":
        if min(args.factors) < 1 or max(args.factors) > 64 or args.repeats < 1:
            fail(PROG, "--factors must be 1 … 64 and --repeats at least 1")
        rows = scaling(args.repeats, tuple(args.factors))
        if args.json:
            print(json.dumps({"rows": rows}, indent=1))
        else:
            print(f"{'box':<6} {'length':>7} {'voxels':>7} {'solid':>6} {'cands':>7} "
                  f"{'time ms':>9} {'F1 ms':>8} {'F2 ms':>7} {'coll ms':>7} {'µs/voxel':>9}")
            for r in rows:
                st = r["stages_s"]
                print(f"×{r['factor']:<5} {r['length_m'] * 1000:>5.0f}mm {r['voxels']:>7} "
                      f"{r['solid_voxels']:>6} {r['candidates']:>7} {r['time_s'] * 1000:>9.1f} "
                      f"{st['contact_s'] * 1000:>8.1f} {st['balance_s'] * 1000:>7.1f} "
                      f"{st['collision_s'] * 1000:>7.1f} {r['per_voxel_us']:>9.1f}")
    else:
        report = memory(args.points)
        if args.json:
            print(json.dumps(asdict(report)))
        else:
            print(f"{report.oriented_points} points → {report.voxels} voxels in "
                  f"{report.time_s * 1000:.0f} ms; plan's peak allocations "
                  f"{report.peak_mb:.1f} MB, "
                  f"process peak RSS {report.max_rss_mb:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
