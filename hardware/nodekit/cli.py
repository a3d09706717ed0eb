"""The command line every node process shares (docs/API.md, "Node conventions").

    ap = node_parser("python -m hardware.katana.node", "Serve ... (docs/API.md).", "arm")
    ... the node's own options ..., add_heartbeat_timeout(ap, "stop the arm ..."), add_verbose(ap)
    args = ap.parse_args(argv); setup_logging(args.verbose)
    return run_node("katana node", config, arm, lambda session: ArmNode(...), keys.prefix)

`node_parser`: `--port URL` and `--robot NAME` (both required) and the Zenoh session
options (`zenoh_config.add_arguments`), with one-line errors (exit 2). `run_node`: the
life of the process: open the session (exit 1 with one line when it cannot), start the
node (exit 1 when its device does not answer), print ``<prog> serving <prefix>`` on
stderr, serve until SIGTERM/SIGINT, then close the node, the session and the device.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable
from typing import Any, Protocol

import zenoh

from common.cli import OneLineParser, bounded_float

from . import runtime, zenoh_config

LOG_FORMAT = "%(asctime)s %(name)s %(levelname)s %(message)s"


class Node(Protocol):
    def start(self) -> None: ...

    def close(self) -> None: ...


class Device(Protocol):
    def close(self) -> Any: ...


def node_parser(prog: str, description: str, device: str) -> OneLineParser:
    """A parser with --port (the serial URL of the `device`), --robot and the Zenoh
    session options."""
    ap = OneLineParser(prog=prog, description=description)
    ap.add_argument("--port", required=True, help=f"serial URL of the {device}")
    ap.add_argument("--robot", required=True, help=f"robot name: keys robot/NAME/{device}/...")
    zenoh_config.add_arguments(ap)
    return ap


def add_heartbeat_timeout(ap: OneLineParser, help: str) -> None:
    """--heartbeat-timeout S in [0, 60] (default 1 s; 0 turns the watchdog off)."""
    ap.add_argument(
        "--heartbeat-timeout",
        type=bounded_float(0.0, 60.0, low_open=False),
        default=1.0,
        metavar="S",
        help=help,
    )


def add_verbose(ap: OneLineParser) -> None:
    ap.add_argument("-v", "--verbose", action="store_true")


def setup_logging(verbose: bool) -> None:
    """INFO with -v, else WARNING, on stderr."""
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format=LOG_FORMAT)


def run_node(
    prog: str,
    config: zenoh.Config,
    device: Device,
    make_node: Callable[[zenoh.Session], Node],
    prefix: str,
    start_errors: tuple[type[BaseException], ...] = (),
    unanswered: str = "the device does not answer",
) -> int:
    """Serve `make_node(session)` until SIGTERM/SIGINT (see the module docstring); an
    exception of `start_errors` from its start is `<prog>: <unanswered>: ...`, exit 1."""
    session = runtime.open_session(config, prog)
    if session is None:
        device.close()
        return 1
    node = make_node(session)
    try:
        node.start()
    except start_errors as e:
        print(f"{prog}: {unanswered}: {type(e).__name__}: {e}", file=sys.stderr)
        session.close()
        device.close()
        return 1
    print(f"{prog} serving {prefix}", file=sys.stderr, flush=True)
    runtime.wait_for_signal()
    node.close()
    session.close()
    device.close()
    return 0
