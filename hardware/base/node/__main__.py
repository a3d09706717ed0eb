"""Command line of the base's Zenoh node:

    python -m hardware.base.node --port URL --robot NAME [--listen EP]... [--connect EP]...
        [--zenoh-config FILE.json5] [--mode peer|client|router] [--multicast]
        [--odom-rate HZ] [--cmd-vel-timeout S] [--heartbeat-timeout S]
        [--silence-timeout S] [-v]

The Zenoh session is loopback-only unless told otherwise (hardware.nodekit.zenoh_config).
Prints `base node serving robot/NAME/base` on stderr once it serves; runs until
SIGTERM/SIGINT (the base is stopped, its motors disabled and the session closed). Exit 1
when the base cannot be opened or does not answer at start, 2 on bad arguments.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence

import serial

from common.cli import OneLineParser, bounded_float
from hardware.nodekit import runtime, zenoh_config

from ..driver import PioneerBase
from ..errors import BaseError
from ..keys import BaseKeys
from .server import BaseNode, NodeConfig


def _parser() -> OneLineParser:
    ap = OneLineParser(
        prog="python -m hardware.base.node",
        description="Serve a Pioneer base on Zenoh (docs/base.md).",
    )
    ap.add_argument("--port", required=True, help="serial URL of the base")
    ap.add_argument("--robot", required=True, help="robot name: keys robot/NAME/base/...")
    zenoh_config.add_arguments(ap)
    ap.add_argument(
        "--odom-rate",
        type=bounded_float(0.0, 100.0),
        default=10.0,
        metavar="HZ",
        help="odometry messages per second (default 10)",
    )
    ap.add_argument(
        "--cmd-vel-timeout",
        type=bounded_float(0.0, 10.0),
        default=0.6,
        metavar="S",
        help="stop the base S s after the last cmd_vel (default 0.6, as RosAria)",
    )
    ap.add_argument(
        "--heartbeat-timeout",
        type=bounded_float(0.0, 60.0, low_open=False),
        default=1.0,
        metavar="S",
        help="stop a goto after S s without its client's heartbeat (0: off)",
    )
    ap.add_argument(
        "--silence-timeout",
        type=bounded_float(0.0, 60.0),
        default=1.0,
        metavar="S",
        help="the base is lost (and reconnected) after S s without a SIP",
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
        keys = BaseKeys(args.robot)
        config = zenoh_config.build_config(zenoh_config.options_from_args(args))
    except ValueError as e:
        ap.error(" ".join(str(e).split()))
    try:
        base = PioneerBase.open(args.port, silence_timeout=args.silence_timeout)
    except (BaseError, serial.SerialException, OSError) as e:
        print(f"base node: cannot use {args.port}: {' '.join(str(e).split())}", file=sys.stderr)
        return 1
    session = runtime.open_session(config, "base node")
    if session is None:
        base.close()
        return 1
    node = BaseNode(
        base,
        session,
        NodeConfig(
            keys.robot,
            odom_rate=args.odom_rate,
            cmd_vel_timeout=args.cmd_vel_timeout,
            heartbeat_timeout=args.heartbeat_timeout,
        ),
    )
    node.start()
    print(f"base node serving {keys.prefix}", file=sys.stderr, flush=True)
    runtime.wait_for_signal()
    node.close()
    session.close()
    base.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
