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

import sys
from collections.abc import Sequence

import serial

from common.cli import OneLineParser, bounded_float
from hardware.nodekit import zenoh_config
from hardware.nodekit.cli import (
    add_heartbeat_timeout,
    add_verbose,
    node_parser,
    run_node,
    setup_logging,
)

from ..driver import PioneerBase
from ..errors import BadPortUrl, BaseError
from ..keys import BaseKeys
from .server import BaseNode, NodeConfig


def _parser() -> OneLineParser:
    ap = node_parser(
        "python -m hardware.base.node", "Serve a Pioneer base on Zenoh (docs/base.md).", "base"
    )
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
    add_heartbeat_timeout(ap, "stop a goto after S s without its client's heartbeat (0: off)")
    ap.add_argument(
        "--silence-timeout",
        type=bounded_float(0.0, 60.0),
        default=1.0,
        metavar="S",
        help="the base is lost (and reconnected) after S s without a SIP",
    )
    add_verbose(ap)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    setup_logging(args.verbose)
    try:
        keys = BaseKeys(args.robot)
        config = zenoh_config.build_config(zenoh_config.options_from_args(args))
    except ValueError as e:
        ap.error(" ".join(str(e).split()))
    try:
        base = PioneerBase.open(args.port, silence_timeout=args.silence_timeout)
    except BadPortUrl as e:
        ap.error(f"--port: {e}")
    except (BaseError, serial.SerialException, OSError) as e:
        print(f"base node: cannot use {args.port}: {' '.join(str(e).split())}", file=sys.stderr)
        return 1
    node_config = NodeConfig(
        keys.robot,
        odom_rate=args.odom_rate,
        cmd_vel_timeout=args.cmd_vel_timeout,
        heartbeat_timeout=args.heartbeat_timeout,
    )
    return run_node(
        "base node", config, base, lambda session: BaseNode(base, session, node_config), keys.prefix
    )


if __name__ == "__main__":
    sys.exit(main())
