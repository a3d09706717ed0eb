"""The arm options both command lines take (`python -m hardware.katana` and
`python -m hardware.katana.node`, docs/API.md): the model file, the reply timeout per
serial exchange, and opening the port with a bad URL as a usage error."""

from __future__ import annotations

import argparse

from common.cli import OneLineParser, bounded_float

from .arm import Katana
from .errors import BadPortUrl
from .model import ArmModel


def add_model(ap: argparse.ArgumentParser) -> None:
    """--model F.toml (default: the packaged 6M180)."""
    ap.add_argument("--model", help="arm model TOML (default: the packaged 6M180)")


def add_read_timeout(ap: argparse.ArgumentParser) -> None:
    """--read-timeout S in (0, 60] (default 0.3 s, KNI's)."""
    ap.add_argument(
        "--read-timeout",
        type=bounded_float(0.0, 60.0),
        default=0.3,
        metavar="S",
        help="reply timeout per serial exchange (default 0.3 s, as KNI)",
    )


def open_arm(ap: OneLineParser, args: argparse.Namespace, model: ArmModel) -> Katana:
    """`Katana.open(args.port)` with `model` and `args.read_timeout`; a URL no serial
    handler knows is a usage error (`--port: ...`, exit 2). DeviceLost (a port that
    cannot be opened) is the caller's to report."""
    try:
        return Katana.open(args.port, model=model, timeout=args.read_timeout)
    except BadPortUrl as e:
        ap.error(f"--port: {e}")
