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

import sys
from collections.abc import Sequence

from common.cli import OneLineParser, bounded_float
from hardware.nodekit import zenoh_config
from hardware.nodekit.cli import (
    add_heartbeat_timeout,
    add_verbose,
    node_parser,
    run_node,
    setup_logging,
)

from ..errors import DeviceLost, KatanaError
from ..keys import ArmKeys
from ..model import load_model
from ..options import add_model, add_read_timeout, open_arm
from .server import ArmNode, NodeConfig


def _parser() -> OneLineParser:
    ap = node_parser(
        "python -m hardware.katana.node", "Serve a Katana arm on Zenoh (docs/API.md).", "arm"
    )
    ap.add_argument(
        "--rate", type=bounded_float(0.0, 200.0), default=20.0, help="state samples per second"
    )
    add_heartbeat_timeout(
        ap, "stop the arm after S s without a heartbeat from the commander (0: no watchdog)"
    )
    add_model(ap)
    add_read_timeout(ap)
    add_verbose(ap)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    setup_logging(args.verbose)
    try:
        keys = ArmKeys(args.robot)
        model = load_model(args.model)
        config = zenoh_config.build_config(zenoh_config.options_from_args(args))
    except (OSError, KeyError, ValueError) as e:
        ap.error(" ".join(str(e).split()))
    try:
        arm = open_arm(ap, args, model)
    except DeviceLost as e:
        print(f"katana node: cannot open {args.port}: {e}", file=sys.stderr)
        return 1
    node_config = NodeConfig(keys.robot, args.rate, args.heartbeat_timeout)
    return run_node(
        "katana node",
        config,
        arm,
        lambda session: ArmNode(arm, session, node_config),
        keys.prefix,
        start_errors=(KatanaError,),
        unanswered="the arm does not answer",
    )


if __name__ == "__main__":
    sys.exit(main())
