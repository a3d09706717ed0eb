"""``python -m grasp.shapes NAME --out FILE.ply``: the seed paper's test shapes (docs/method.md)."""

from __future__ import annotations

import sys

from common.cli import OneLineParser, fail
from grasp.ply import write_ply
from grasp.shapes import DEFAULT_POINTS, SHAPES, make_shape

PROG = "python -m grasp.shapes"


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog=PROG,
                           description="Synthetic oriented clouds of the paper's shapes.")
    parser.add_argument("name", choices=SHAPES)
    parser.add_argument("--out", required=True, metavar="FILE.ply")
    parser.add_argument("--noise", choices=("none", "paper"), default="none",
                        help="paper: positions σ = 2 mm (≤ 5 mm), normals |N(0, 4°)| (≤ 10°)")
    parser.add_argument("--points", type=int, default=None,
                        help="number of oriented points (default: the paper's Table 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-bottom", action="store_true",
                        help="leave out the surface standing on the table, as cameras see it")
    args = parser.parse_args(argv)
    if args.points is not None and args.points < 10:
        fail(PROG, "--points must be at least 10")
    cloud = make_shape(args.name, args.points, seed=args.seed, bottom=not args.no_bottom,
                       noise=args.noise)
    try:
        write_ply(args.out, cloud, comment=f"grasp.shapes {args.name} noise={args.noise} "
                                           f"seed={args.seed} bottom={not args.no_bottom}")
    except OSError as exc:
        fail(PROG, f"cannot write {args.out}: {exc.strerror or exc}")
    points = args.points or DEFAULT_POINTS[args.name]
    print(f"wrote {args.out}: {args.name}, {points} oriented points", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
