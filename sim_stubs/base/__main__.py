"""Command line of the base emulator (see docs/base.md):

    python -m sim_stubs.base --pty | --tcp PORT [--time-scale K] [--seed S]
        [--stall-at T --stall-for D] [--silence-at T [--silence-for D]]
        [--corrupt-rate P] [--model p3dx|p3at] [--no-drift]

`--pty` prints the pseudo-terminal's path on the first stdout line; `--tcp PORT` listens
on 127.0.0.1:PORT and prints `socket://127.0.0.1:PORT`. Runs until killed. Fault times
are emulated seconds after the first OPEN.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
from collections.abc import Sequence

from common.cli import OneLineParser, bounded_float

from .emulator import Faults, PioneerEmulator
from .models import MODELS, NO_DRIFT, DriftModel

_seconds = bounded_float(0.0, math.inf, low_open=False)
_scale = bounded_float(0.0, 1e4)


def main(argv: Sequence[str] | None = None) -> int:
    ap = OneLineParser(
        prog="python -m sim_stubs.base", description="Emulated Pioneer base (ARCOS)."
    )
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument("--pty", action="store_true", help="serve on a pseudo-terminal")
    where.add_argument("--tcp", type=int, metavar="PORT", help="serve on 127.0.0.1:PORT")
    ap.add_argument("--time-scale", type=_scale, default=1.0, metavar="K")
    ap.add_argument("--seed", type=int, default=0, help="seed of the odometry drift")
    ap.add_argument("--model", choices=sorted(MODELS), default="p3dx")
    ap.add_argument("--no-drift", action="store_true", help="odometry equals the true motion")
    ap.add_argument("--stall-at", type=_seconds, metavar="T")
    ap.add_argument("--stall-for", type=_seconds, metavar="D")
    ap.add_argument("--silence-at", type=_seconds, metavar="T")
    ap.add_argument("--silence-for", type=_seconds, metavar="D", help="default: for good")
    ap.add_argument(
        "--corrupt-rate",
        type=bounded_float(0.0, 1.0, low_open=False),
        default=0.0,
        metavar="P",
        help="SIPs with a bad checksum",
    )
    args = ap.parse_args(argv)
    if (args.stall_at is None) != (args.stall_for is None):
        ap.error("--stall-at and --stall-for go together")
    if args.silence_for is not None and args.silence_at is None:
        ap.error("--silence-for needs --silence-at")
    if args.tcp is not None and not 0 < args.tcp < 65536:
        ap.error(f"--tcp port {args.tcp} is outside 1..65535")
    faults = Faults(
        args.stall_at, args.stall_for or 0.0, args.silence_at, args.silence_for, args.corrupt_rate
    )
    emu = PioneerEmulator(
        MODELS[args.model],
        NO_DRIFT if args.no_drift else DriftModel(),
        seed=args.seed,
        time_scale=args.time_scale,
        faults=faults,
    )
    try:
        if args.pty:
            print(emu.serve_pty(), flush=True)
        else:
            print(f"socket://127.0.0.1:{emu.serve_tcp(args.tcp)}", flush=True)
    except OSError as e:
        print(f"sim_stubs.base: cannot serve: {e}", file=sys.stderr)
        emu.close()
        return 1
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    while not done.wait(0.5):
        pass
    emu.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
