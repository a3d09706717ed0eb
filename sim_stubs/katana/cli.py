"""`python -m sim_stubs.katana`: serve the emulated Katana on a pty (`--pty`, path on the
first stdout line) or on 127.0.0.1:PORT (`--tcp PORT`, ``socket://…`` on the first line)
until SIGTERM / SIGINT, with the fault flags of docs/katana.md ("Emulator"). Bad flags:
one line on stderr, exit 2."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable, Sequence

from common.cli import OneLineParser, bounded_float

from .constants import NUM_MOTORS
from .firmware import Faults, KatanaFirmware


def _int_in(low: int, high: int, what: str) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(f"{what} {text} outside {low}…{high}")
        return v

    return parse


def parser() -> argparse.ArgumentParser:
    rate = bounded_float(0.0, 1.0, low_open=False)
    seconds = bounded_float(0.0, 1e6, low_open=False, high_open=True)
    ap = OneLineParser(
        prog="python -m sim_stubs.katana",
        description="Katana 6M180 emulator speaking the KNI serial protocol.",
    )
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument(
        "--pty", action="store_true", help="serve on a pseudo-terminal (path on stdout)"
    )
    where.add_argument(
        "--tcp", type=_int_in(0, 65535, "port"), metavar="PORT", help="serve on 127.0.0.1:PORT"
    )
    ap.add_argument("--host", default="127.0.0.1", help="address for --tcp")
    ap.add_argument(
        "--time-scale", type=bounded_float(0.0, 1e6), default=1.0, help="emulated clock speed-up"
    )
    ap.add_argument("--calibrated", action="store_true", help="start as if calibrated")
    ap.add_argument(
        "--calibration-time",
        type=bounded_float(0.0, 1e6),
        default=8.0,
        help="emulated seconds an all-motor calibration (C, 0, 4, ...) takes",
    )
    ap.add_argument(
        "--crash-motor", type=_int_in(1, NUM_MOTORS, "motor"), help="motor (1-based) that crashes"
    )
    ap.add_argument(
        "--crash-after-move",
        type=seconds,
        default=0.5,
        metavar="S",
        help="emulated seconds after the start of its next move",
    )
    ap.add_argument(
        "--silence-after",
        type=_int_in(0, 2**31, "count"),
        metavar="N",
        help="answer N requests, then nothing",
    )
    ap.add_argument(
        "--corrupt-rate", type=rate, default=0.0, help="fraction of replies with a bad CRC"
    )
    ap.add_argument("--drop-rate", type=rate, default=0.0, help="fraction of replies never sent")
    ap.add_argument(
        "--refuse-style",
        choices=("ok0", "error"),
        default="ok0",
        help="answer refused commands with ok = 0 or the firmware error frame (192, CRC)",
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of the corrupt/drop draws")
    ap.add_argument(
        "--read-latency",
        type=bounded_float(0.0, 10.0, low_open=False, high_open=True),
        default=0.0,
        metavar="S",
        help="real seconds before each N (all encoders / flags) reply; the real arm: 0.04-0.055",
    )
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    faults = Faults(
        args.crash_motor,
        args.crash_after_move,
        args.silence_after,
        args.corrupt_rate,
        args.drop_rate,
        args.refuse_style,
        args.seed,
    )
    firmware = KatanaFirmware(
        None,
        args.time_scale,
        args.calibrated,
        faults,
        args.calibration_time,
        read_latency=args.read_latency,
    )
    done = threading.Event()  # handlers first: a SIGTERM right after the first line ends cleanly
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    if args.pty:
        print(firmware.serve_pty(), flush=True)
    else:
        try:
            port = firmware.serve_tcp(args.tcp, args.host)
        except OSError as e:
            print(f"katana emulator: cannot listen on {args.host}:{args.tcp}: {e}", file=sys.stderr)
            return 1
        print(f"socket://{args.host}:{port}", flush=True)
    while not done.wait(0.5):
        pass
    firmware.close()
    return 0
