"""``python -m grasp plan CLOUD.ply``: plan grasps on an oriented cloud (docs/method.md).

Exit 0 with at least one grasp, 1 when the cloud is valid but no grasp is feasible (the
JSON still printed, with the reason), 2 for invalid input or arguments (one line on stderr).
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace

import numpy as np

from common.cli import OneLineParser, fail, finite_float, float_list
from grasp.cloud import CloudError
from grasp.config import ConfigError, load_config
from grasp.planner import PlanResult, plan
from grasp.ply import read_ply

PROG = "python -m grasp"
MIN_GRAVITY = 1e-6
"""Shortest --gravity accepted: a vector shorter than this is a typing slip, not a direction."""


def _parser() -> OneLineParser:
    parser = OneLineParser(prog=PROG, description="Two-finger grasp planning on oriented clouds.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    p = sub.add_parser("plan", help="plan grasps on an oriented cloud (PLY with normals)")
    p.add_argument("cloud", help="PLY file with per-vertex x y z nx ny nz (m, outward normals)")
    p.add_argument("--json", action="store_true", help="machine output on stdout")
    p.add_argument("--top", type=int, default=10, help="number of grasps (default 10)")
    p.add_argument("--voxel-size", type=finite_float, default=None, metavar="M",
                   help="voxel edge in metres (default 0.007)")
    p.add_argument("--gravity", type=float_list(3, "--gravity"), default=(0.0, 0.0, -1.0),
                   metavar="GX,GY,GZ", help="gravity direction in the cloud frame (default 0,0,-1)")
    p.add_argument("--table", type=finite_float, default=None, metavar="Z",
                   help="support plane z = Z (m) that no part of the hand may cross")
    p.add_argument("--config", default=None, metavar="FILE.toml",
                   help="hand and planner parameters")
    p.add_argument("--render", default=None, metavar="OUT.png",
                   help="draw the voxel model and the best grasps to a PNG")
    p.add_argument("--arm-base", type=float_list(4, "--arm-base"), default=None,
                   metavar="X,Y,Z,YAW",
                   help="the Katana's base frame in the cloud frame (m, rad): adds F3, its reach")
    p.add_argument("--exhaustive", action="store_true",
                   help="check every candidate (counts all feasible ones; slower)")
    return parser


def _print_table(result: PlanResult) -> None:
    m = result.model
    print(f"model: {m.oriented_points} oriented points → {m.voxels} surface voxels, "
          f"{m.solid_voxels} solid ({m.voxel_size * 1000:.1f} mm)")
    print(f"candidates: {result.candidates}, feasible: {result.feasible}"
          f"{'' if result.exhaustive else ' (among those checked)'}; "
          f"planning {result.timing['total_s'] * 1000:.1f} ms")
    if not result.grasps:
        print(f"no grasp: {result.reason}")
        return
    print(f"{'#':>2} {'F':>9} {'F1':>7} {'F2':>9} {'S':>3} {'width mm':>8}  "
          f"{'origin mm':>22}  {'approach z':>18}")
    for i, g in enumerate(result.grasps, 1):
        o = g.pose[:3, 3] * 1000
        z = g.pose[:3, 2]
        print(f"{i:>2} {g.score:9.3f} {g.f1:7.3f} {g.f2:9.3f} {g.contacts:>3} {g.width * 1000:8.1f}"
              f"  {o[0]:6.1f} {o[1]:7.1f} {o[2]:7.1f}  {z[0]:5.2f} {z[1]:5.2f} {z[2]:5.2f}")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.top < 1:
        fail(PROG, "--top must be at least 1")
    if np.linalg.norm(args.gravity) < MIN_GRAVITY:
        fail(PROG, f"--gravity must be a direction of length at least {MIN_GRAVITY:g}, got "
                   f"{','.join(f'{v:g}' for v in args.gravity)}")
    try:
        config = load_config(args.config)
        if args.voxel_size is not None:
            config = replace(config, voxel_size=args.voxel_size)
        cloud = read_ply(args.cloud)
    except (CloudError, ConfigError) as exc:
        fail(PROG, str(exc))
    reach = None
    if args.arm_base is not None:
        from grasp.entry import katana_reach

        reach = katana_reach(args.arm_base)
    try:
        result = plan(cloud, config, gravity=args.gravity, table=args.table, top=args.top,
                      reach=reach, exhaustive=args.exhaustive)
    except CloudError as exc:
        fail(PROG, str(exc))
    for note in result.notes:
        print(f"{PROG}: note: {note}", file=sys.stderr)
    if args.render:
        from grasp.render import render_plan

        try:
            render_plan(result, args.render, table=args.table)
        except OSError as exc:
            fail(PROG, f"cannot write {args.render}: {exc.strerror or exc}")
        print(f"wrote {args.render}", file=sys.stderr)
    if args.json:
        json.dump(result.to_json(), sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        _print_table(result)
    if not result.grasps and not args.json:
        print(f"{PROG}: {result.reason}", file=sys.stderr)
    return 0 if result.grasps else 1


if __name__ == "__main__":
    sys.exit(main())
