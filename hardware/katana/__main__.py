"""Command line of the Katana driver (docs/interfaces.md):

    python -m hardware.katana --port URL [--json] info | calibrate | read |
        move J1 J2 J3 J4 J5 | gripper open|close | off

URL: anything `serial.serial_for_url` opens (/dev/ttyUSB0, a pty, socket://host:port,
loop://). Joint angles in ROS-convention radians. Exit 0 on success; 1 on a device error
(timeout, CRC, crash, refusal, a port that cannot be opened or is lost mid-command: one
line on stderr); 2 on bad arguments (one line), including a URL no serial handler knows
(``foo://x``), a timeout that is not a positive finite number, and a joint target outside
the arm model's limits (checked before the port is opened). docs/API.md, "Command line".
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

from common.cli import OneLineParser, bounded_float

from .arm import ArmState, Katana
from .errors import DeviceLost, KatanaError, TargetOutOfRange
from .model import ArmModel, load_model
from .options import add_model, add_read_timeout, open_arm

EXIT_OK, EXIT_DEVICE, EXIT_USAGE = 0, 1, 2


def _parser() -> argparse.ArgumentParser:
    common = OneLineParser(add_help=False)
    common.add_argument(
        "--json", action="store_true", default=argparse.SUPPRESS, help="machine output on stdout"
    )
    ap = OneLineParser(
        prog="python -m hardware.katana",
        parents=[common],
        description="Drive a Katana arm over its serial link.",
    )
    ap.add_argument("--port", required=True, help="serial URL (device, pty, socket://, loop://)")
    add_model(ap)
    ap.add_argument(
        "--timeout",
        type=bounded_float(0.0, 3600.0),
        default=None,
        metavar="S",
        help="how long a move, calibration or gripper action may take",
    )
    add_read_timeout(ap)
    sub = ap.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser
    )
    sub.add_parser("info", parents=[common], help="firmware version and identification")
    sub.add_parser("calibrate", parents=[common], help="calibrate (the model's style)")
    sub.add_parser("read", parents=[common], help="encoders, joint angles and flags")
    mv = sub.add_parser("move", parents=[common], help="move to joint angles (rad) and wait")
    mv.add_argument("joints", nargs=5, type=float, metavar="J")
    gr = sub.add_parser("gripper", parents=[common], help="open or close the gripper")
    gr.add_argument("action", choices=("open", "close"))
    sub.add_parser("off", parents=[common], help="switch the motors off")
    return ap


def _state_dict(state: ArmState) -> dict[str, Any]:
    return {
        "encoders": list(state.encoders),
        "joints": [float(v) for v in state.joints],
        "flags": list(state.flags or ()),
        "gripper": state.gripper,
    }


def _run(arm: Katana, args: argparse.Namespace) -> dict[str, Any]:
    cmd = args.command
    if cmd == "info":
        info = arm.info()
        return {"firmware": info.firmware, "identification": info.identification}
    if cmd == "calibrate":
        arm.calibrate(**({"timeout": args.timeout} if args.timeout else {}))
        return _state_dict(arm.read_state())
    if cmd == "read":
        return _state_dict(arm.read_state())
    if cmd == "move":
        targets = arm.move_joints(args.joints, timeout=args.timeout)
        return {"targets": list(targets.values()), **_state_dict(arm.read_state())}
    if cmd == "gripper":
        arm.gripper(close=args.action == "close", timeout=args.timeout)
        return _state_dict(arm.read_state())
    arm.motors_off()
    return _state_dict(arm.read_state())


def _print(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result))
        return
    for key, value in result.items():
        if key == "joints":
            value = " ".join(f"{v:+.4f}" for v in value) + " rad"
        elif isinstance(value, list):
            value = " ".join(str(v) for v in value)
        print(f"{key}: {value}")


def main(argv: Sequence[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    as_json = getattr(args, "json", False)
    try:
        model: ArmModel = load_model(args.model)
    except (OSError, KeyError, ValueError) as e:
        ap.error(f"cannot load the arm model {args.model}: {e}")
    if args.command == "move":
        try:
            model.encoders_from_joints(args.joints)  # range check before anything is sent
        except TargetOutOfRange as e:
            print(f"katana: target out of range: {e}", file=sys.stderr)
            return EXIT_USAGE
    try:
        arm = open_arm(ap, args, model)
    except DeviceLost as e:
        return _fail(f"cannot use port {args.port}: {e}", e, as_json)
    try:
        with arm:
            result = _run(arm, args)
    except TargetOutOfRange as e:
        print(f"katana: target out of range: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KatanaError as e:
        return _fail(f"{type(e).__name__}: {e}", e, as_json)
    _print(result, as_json)
    return EXIT_OK


def _fail(message: str, error: KatanaError, as_json: bool) -> int:
    """One line on stderr (and the error as JSON on stdout with --json): exit 1."""
    print(f"katana: {' '.join(message.split())}", file=sys.stderr)
    if as_json:
        print(json.dumps({"error": type(error).__name__, "message": str(error)}))
    return EXIT_DEVICE


if __name__ == "__main__":
    sys.exit(main())
