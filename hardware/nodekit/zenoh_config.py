"""The Zenoh session of a node: safe by default, explicit when asked.

Default (no option given): peer mode, multicast scouting off, no listener, and a
connection to the robot's local router at `DEFAULT_ROUTER` (tcp/127.0.0.1:7447): nothing
outside the machine can reach the node. `--listen EP` / `--connect EP` give explicit
endpoints instead (e.g. tcp/127.0.0.1:7448). `--zenoh-config FILE` loads Zenoh's own
JSON5 configuration (TLS, user/password, access control, any endpoint); the endpoint
options given beside it replace the file's endpoints. Exposing a node beyond the machine
is done by a router with authentication (docs/API.md, "Exposing the robot").
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import zenoh

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
MODES = ("peer", "client", "router")
_SCHEMES = ("tcp/", "tls/", "udp/", "quic/", "unixsock-stream/", "ws/")


class ZenohConfigError(ValueError):
    """A Zenoh option or configuration file that cannot be used (one line)."""


@dataclass(frozen=True)
class SessionOptions:
    """Where a node's session listens and connects. Empty `listen` and `connect` and no
    `config_file`: the safe default (see the module docstring)."""

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: Path | None = None
    mode: str = "peer"
    multicast: bool = False


def check_endpoint(endpoint: str) -> str:
    """An endpoint like tcp/127.0.0.1:7447; ZenohConfigError otherwise."""
    if not isinstance(endpoint, str) or not endpoint.startswith(_SCHEMES) or ":" not in endpoint:
        raise ZenohConfigError(
            f"endpoint {endpoint!r} must look like tcp/HOST:PORT (or tls/, udp/, quic/)"
        )
    return endpoint


def build_config(options: SessionOptions) -> zenoh.Config:
    """The zenoh.Config for `options` (ZenohConfigError names a bad file or endpoint)."""
    if options.mode not in MODES:
        raise ZenohConfigError(f"mode {options.mode!r} is not one of {', '.join(MODES)}")
    for ep in (*options.listen, *options.connect):
        check_endpoint(ep)
    if options.config_file is not None:
        path = Path(options.config_file)
        if not path.is_file():
            raise ZenohConfigError(f"zenoh config {path} does not exist or is not a file")
        try:
            cfg = zenoh.Config.from_file(str(path))
        except (zenoh.ZError, OSError, ValueError) as e:
            why = " ".join(str(e).split())[:200] or type(e).__name__
            raise ZenohConfigError(f"zenoh config {path} is not valid: {why}") from None
    else:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", json.dumps(options.mode))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(bool(options.multicast)))
        if not options.listen and not options.connect:
            cfg.insert_json5("listen/endpoints", "[]")
            if options.mode != "router":
                cfg.insert_json5("connect/endpoints", json.dumps([DEFAULT_ROUTER]))
            else:
                cfg.insert_json5("listen/endpoints", json.dumps([DEFAULT_ROUTER]))
        else:
            cfg.insert_json5("listen/endpoints", json.dumps(list(options.listen)))
    if options.config_file is not None and options.listen:
        cfg.insert_json5("listen/endpoints", json.dumps(list(options.listen)))
    if options.connect:
        cfg.insert_json5("connect/endpoints", json.dumps(list(options.connect)))
    return cfg


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add --listen, --connect, --zenoh-config, --mode and --multicast to `parser`."""
    g = parser.add_argument_group("Zenoh session (default: loopback only, docs/API.md)")
    g.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="EP",
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7448 (repeatable)",
    )
    g.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="EP",
        help=f"endpoint to connect to (repeatable; default {DEFAULT_ROUTER} when no "
        "endpoint and no --zenoh-config is given)",
    )
    g.add_argument(
        "--zenoh-config",
        type=Path,
        metavar="FILE",
        help="Zenoh JSON5 configuration (TLS, user/password, access control)",
    )
    g.add_argument("--mode", choices=MODES, default="peer", help="Zenoh mode (default peer)")
    g.add_argument(
        "--multicast",
        action="store_true",
        help="turn multicast scouting on (off by default)",
    )
    g.add_argument(
        "--no-multicast",
        action="store_true",
        help=argparse.SUPPRESS,  # the default; kept so that older command lines work
    )


def options_from_args(args: argparse.Namespace) -> SessionOptions:
    """SessionOptions from the parsed arguments of `add_arguments` (ZenohConfigError)."""
    for ep in (*args.listen, *args.connect):
        check_endpoint(ep)
    return SessionOptions(
        tuple(args.listen),
        tuple(args.connect),
        args.zenoh_config,
        args.mode,
        bool(args.multicast) and not args.no_multicast,
    )


def loopback_config(
    listen: Sequence[str] = (), connect: Sequence[str] = (), mode: str = "peer"
) -> zenoh.Config:
    """A config with explicit endpoints and multicast scouting off (tests, tools)."""
    return build_config(SessionOptions(tuple(listen), tuple(connect), None, mode, False))
