"""``python -m sim_stubs.world``: run the simulated robot standalone (debugging).

Prints the Zenoh endpoint on the first stdout line, then ``katana PORT`` and ``base
PORT``, and runs until killed (SIGINT / SIGTERM). ``--picture OUT.png`` instead writes
the world from the fixed viewpoint and exits.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from common.cli import OneLineParser


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m sim_stubs.world",
                           description="The simulated robot: world, emulators, camera.")
    parser.add_argument("--object", default="box", help="object on the table")
    parser.add_argument("--seed", type=int, default=0, help="placement, textures, drift")
    parser.add_argument("--robot", default="sim", help="NAME in robot/NAME/... keys")
    parser.add_argument("--listen", metavar="EP", help="Zenoh endpoint (default a free "
                        "tcp/127.0.0.1 port)")
    parser.add_argument("--time-scale", type=float, default=1.0,
                        help="emulated seconds per wall second")
    parser.add_argument("--ports", choices=("pty", "tcp"), default="pty",
                        help="serve the emulators on ptys or TCP sockets")
    parser.add_argument("--calibrated", action="store_true", help="arm starts calibrated")
    parser.add_argument("--picture", type=Path, metavar="OUT.png",
                        help="write the world from the fixed viewpoint and exit")
    args = parser.parse_args(argv)
    from .launch import SimConfig, launch

    config = SimConfig(object=args.object, seed=args.seed, robot=args.robot,
                       listen=args.listen, time_scale=args.time_scale, ports=args.ports,
                       katana_calibrated=args.calibrated)
    try:
        config.check()
    except ValueError as e:
        parser.error(str(e))
    try:
        robot = launch(config)
    except Exception as e:  # noqa: BLE001 - one line, no traceback
        print(f"error: cannot start the simulated robot: {e}", file=sys.stderr)
        return 1
    try:
        if args.picture is not None:
            robot.picture(args.picture)
            print(f"picture written to {args.picture}", file=sys.stderr)
            return 0
        print(robot.endpoint, flush=True)
        print(f"katana {robot.katana_port}", flush=True)
        print(f"base {robot.base_port}", flush=True)
        done = threading.Event()
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: done.set())
        while not done.wait(0.5):
            pass
        return 0
    finally:
        robot.close()


if __name__ == "__main__":
    sys.exit(main())
