"""Command line of the base driver (docs/base.md):

    python -m hardware.base --port URL [--json] info | drive V W SECONDS | odom | stop

URL: anything `serial.serial_for_url` opens (/dev/ttyUSB0, a pty, socket://host:port).
V m/s forward, W rad/s counter-clockwise; `drive` returns after SECONDS with the base
stopped. With --json the last stdout line of `drive` and `odom` is the odometry pose
{"x", "y", "theta", ...} (m, rad, odom frame). Exit 0 on success; 1 on a device error
(no answer, lost, stalled: one line on stderr); 2 on bad arguments, including a speed
outside the base model's limits (checked before the port is opened).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Sequence
from typing import Any

import serial

from common.cli import OneLineParser, bounded_float, finite_float

from .driver import Odometry, PioneerBase
from .errors import BadPortUrl, BaseError, LinkLost, SpeedOutOfRange, Stalled
from .model import known_subclasses, load_model

EXIT_OK, EXIT_DEVICE, EXIT_USAGE = 0, 1, 2
STOP_TIMEOUT = 5.0  # s to come to rest after a drive


_seconds = bounded_float(0.0, 3600.0, low_open=False)


def _parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--json", action="store_true", default=argparse.SUPPRESS, help="machine output"
    )
    ap = OneLineParser(
        prog="python -m hardware.base", parents=[common], description="Drive a Pioneer base."
    )
    ap.add_argument("--port", required=True, help="serial URL (device, pty, socket://)")
    ap.add_argument(
        "--model",
        choices=known_subclasses(),
        default="p3dx",
        help="limits checked before connecting (default p3dx); the robot's own subclass "
        "gives the odometry conversion",
    )
    ap.add_argument(
        "--silence-timeout",
        type=_seconds,
        default=1.0,
        metavar="S",
        help="the base is lost after S s without a SIP (default 1)",
    )
    ap.add_argument("-v", "--verbose", action="store_true", help="log the link on stderr")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub.add_parser("info", parents=[common], help="name, class and subclass (SYNC2)")
    dr = sub.add_parser("drive", parents=[common], help="drive at V m/s, W rad/s for SECONDS")
    dr.add_argument("v", type=finite_float, metavar="V")
    dr.add_argument("w", type=finite_float, metavar="W")
    dr.add_argument("seconds", type=_seconds, metavar="SECONDS")
    sub.add_parser("odom", parents=[common], help="the odometry pose")
    sub.add_parser("stop", parents=[common], help="stop the base")
    return ap


def _odom_dict(o: Odometry | None, base: PioneerBase) -> dict[str, Any]:
    st = base.state()
    out: dict[str, Any] = {"x": 0.0, "y": 0.0, "theta": 0.0, "v": 0.0, "w": 0.0}
    if o is not None:
        out.update(x=o.x, y=o.y, theta=o.theta, v=o.v, w=o.w)
    out.update(
        frame="odom",
        battery=st.battery,
        stalled=st.stalled,
        motors=st.motors_enabled,
    )
    return out


def _wait_stopped(base: PioneerBase) -> Odometry:
    deadline = time.monotonic() + STOP_TIMEOUT
    o = base.wait_odometry(0, 2.0)
    while abs(o.v) > 1e-3 or abs(o.w) > 1e-3:
        if time.monotonic() > deadline:
            raise BaseError(f"base still moving {STOP_TIMEOUT} s after stop")
        o = base.wait_odometry(o.seq, 2.0)
    return base.wait_odometry(o.seq, 2.0)


def _run(base: PioneerBase, args: argparse.Namespace) -> dict[str, Any]:
    if args.command == "info":
        ident = base.identity
        assert ident is not None
        info: dict[str, Any] = {
            "name": ident.name,
            "class": ident.robot_class,
            "subclass": ident.subclass,
        }
        if base.config is not None:
            info["firmware"] = base.config.firmware
            info["serial"] = base.config.serial
        st = base.state()
        info.update(battery=st.battery, motors=st.motors_enabled)
        return info
    if args.command == "odom":
        return _odom_dict(base.wait_odometry(0, 2.0), base)
    if args.command == "stop":
        base.stop()
        return _odom_dict(_wait_stopped(base), base)
    base.motors(True)
    base.set_velocity(args.v, args.w)
    deadline = time.monotonic() + args.seconds
    seq, sessions = 0, base.state().reconnects
    try:
        while time.monotonic() < deadline:
            o = base.wait_odometry(seq, 2.0)
            seq = o.seq
            st = base.state()
            if st.stalled and (args.v or args.w):
                raise Stalled("the base stalled during the drive")
            if st.reconnects != sessions or not st.connected:
                raise LinkLost(f"the link was lost during the drive ({st.error or 'reconnected'})")
    finally:
        try:
            base.stop()
        except BaseError:
            pass
    return _odom_dict(_wait_stopped(base), base)


def _print(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result))
        return
    for key, value in result.items():
        print(f"{key}: {value:.4f}" if isinstance(value, float) else f"{key}: {value}")


def main(argv: Sequence[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    as_json = getattr(args, "json", False)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.CRITICAL,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    model = load_model(args.model)
    if args.command == "drive":
        try:
            model.check_speed(args.v, args.w)
        except SpeedOutOfRange as e:
            print(f"base: {e}", file=sys.stderr)
            return EXIT_USAGE
    base = None
    try:
        base = PioneerBase.open(args.port, silence_timeout=args.silence_timeout)
        result = _run(base, args)
    except BadPortUrl as e:
        ap.error(f"--port: {e}")
    except BaseError as e:
        print(f"base: {type(e).__name__}: {e}", file=sys.stderr)
        if as_json:
            print(json.dumps({"error": type(e).__name__, "message": str(e)}))
        return EXIT_DEVICE
    except (serial.SerialException, OSError) as e:
        print(f"base: cannot use port {args.port}: {' '.join(str(e).split())}", file=sys.stderr)
        return EXIT_DEVICE
    finally:
        if base is not None:
            base.close()
    _print(result, as_json)
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
