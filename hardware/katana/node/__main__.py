"""Command line of the arm's Zenoh node:

    python -m hardware.katana.node --port URL --robot NAME [--listen EP]... [--connect EP]...
        [--zenoh-config FILE.json5] [--mode peer|client|router] [--multicast]
        [--rate HZ] [--heartbeat-timeout S] [--model F.toml] [--read-timeout S] [-v]

The Zenoh session is loopback-only unless told otherwise (hardware.nodekit.zenoh_config;
docs/API.md, "Exposing the robot"). Prints `katana node serving robot/NAME/arm` on stderr
once it serves; runs until SIGTERM/SIGINT. Exit 1 when the arm cannot be opened or does
not answer at start, 2 on bad arguments (one line each).
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence

from common.cli import OneLineParser, bounded_float
from hardware.nodekit import runtime, zenoh_config

from ..arm import Katana
from ..errors import BadPortUrl, DeviceLost, KatanaError
from ..keys import ArmKeys
from ..model import load_model
from .server import ArmNode, NodeConfig


def _parser() -> OneLineParser:
    ap = OneLineParser(
        prog="python -m hardware.katana.node",
        description="Serve a Katana arm on Zenoh (docs/API.md).",
    )
    ap.add_argument("--port", required=True, help="serial URL of the arm")
    ap.add_argument("--robot", required=True, help="robot name: keys robot/NAME/arm/...")
    zenoh_config.add_arguments(ap)
    ap.add_argument(
        "--rate", type=bounded_float(0.0, 200.0), default=20.0, help="state samples per second"
    )
    ap.add_argument(
        "--heartbeat-timeout",
        type=bounded_float(0.0, 60.0, low_open=False),
        default=1.0,
        metavar="S",
        help="stop the arm after S s without a heartbeat from the commander (0: no watchdog)",
    )
    ap.add_argument("--model", help="arm model TOML (default: the packaged 6M180)")
    ap.add_argument(
        "--read-timeout",
        type=bounded_float(0.0, 60.0),
        default=0.3,
        metavar="S",
        help="reply timeout per serial exchange (default 0.3 s, as KNI)",
    )
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    try:
        keys = ArmKeys(args.robot)
        model = load_model(args.model)
        config = zenoh_config.build_config(zenoh_config.options_from_args(args))
    except (OSError, KeyError, ValueError) as e:
        ap.error(" ".join(str(e).split()))
    try:
        arm = Katana.open(args.port, model=model, timeout=args.read_timeout)
    except BadPortUrl as e:
        ap.error(f"--port: {e}")
    except DeviceLost as e:
        print(f"katana node: cannot open {args.port}: {e}", file=sys.stderr)
        return 1
    session = runtime.open_session(config, "katana node")
    if session is None:
        arm.close()
        return 1
    node = ArmNode(arm, session, NodeConfig(keys.robot, args.rate, args.heartbeat_timeout))
    try:
        node.start()
    except KatanaError as e:
        print(f"katana node: the arm does not answer: {type(e).__name__}: {e}", file=sys.stderr)
        session.close()
        arm.close()
        return 1
    print(f"katana node serving {keys.prefix}", file=sys.stderr, flush=True)
    runtime.wait_for_signal()
    node.close()
    session.close()
    arm.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
