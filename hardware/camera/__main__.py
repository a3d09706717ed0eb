"""`python -m hardware.camera --source 0 --robot NAME --intrinsics CAMERA.json`: serve the
wrist camera on Zenoh until killed (docs/app.md "Wrist camera")."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence

from hardware.nodekit.runtime import open_session, wait_for_signal
from hardware.nodekit.zenoh_config import (
    ZenohConfigError,
    add_arguments,
    build_config,
    options_from_args,
)

from .node import CameraError, CameraNode, VideoSource, load_intrinsics


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hardware.camera", description=__doc__)
    ap.add_argument("--source", required=True,
                    help="device index (0) or path/URL VideoCapture opens")
    ap.add_argument("--robot", required=True)
    ap.add_argument("--intrinsics", required=True, help="CAMERA.json (OpenCV pinhole)")
    add_arguments(ap)
    ap.add_argument("--flush", type=int, default=0, help="frames dropped before each capture")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(message)s")
    try:
        cfg = build_config(options_from_args(args))
        intr = load_intrinsics(args.intrinsics)
        source = VideoSource(args.source, max(args.flush, 0))
    except (ZenohConfigError, ValueError, CameraError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    session = open_session(cfg, "hardware.camera")
    if session is None:
        return 1
    node = CameraNode(source, intr, session, args.robot)
    node.start()
    print(json.dumps({"serving": node.keys.capture}), flush=True)
    wait_for_signal()
    node.close()
    source.close()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
