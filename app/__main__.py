"""The onboard daemon's command line (docs/app.md).

    python -m app run --config robot.toml
    python -m app run --sim [--object NAME] [--seed S] [--robot NAME] [--listen EP]
        [--config robot.toml (its pick settings)] [--base-start X,Y,THETA] [--time-scale K]
    python -m app run ... --ui [--ui-port N]   (the tablet page, docs/ui.md)
    python -m app router --config router.json5
    python -m app bench [--json]

`run` prints the Zenoh endpoint it listens on as its first stdout line (when it listens),
the page's URL as the second with --ui, and runs until SIGTERM / Ctrl-C. Exit 2 on a
bad configuration (one line on stderr).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import socket
import sys
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path

log = logging.getLogger("app")


def _pose3(text: str) -> tuple[float, float, float]:
    try:
        x, y, th = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,THETA (m, m, rad), got {text!r}") from None
    return x, y, th


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _serve(daemon, stop: threading.Event) -> None:
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        daemon.run(stop)
    except KeyboardInterrupt:
        pass


def run(args: argparse.Namespace) -> int:
    import zenoh

    from behaviors.geometry import xyz_yaw
    from hardware.nodekit.zenoh_config import SessionOptions, ZenohConfigError, build_config

    from . import logs
    from .config import ConfigError, DaemonConfig, load
    from .daemon import Daemon

    try:
        if args.sim:
            base_cfg = load(args.config) if args.config else DaemonConfig()
            config = dataclasses.replace(
                base_cfg, robot=args.robot or "sim",
                journal=Path(args.journal or Path(tempfile.mkdtemp(
                    prefix="unseen-grasp-")) / "journal.sqlite"),
                zenoh=SessionOptions())
        elif args.config:
            config = load(args.config)
            if args.robot:
                config = dataclasses.replace(config, robot=args.robot)
            if args.journal:
                config = dataclasses.replace(config, journal=Path(args.journal))
        else:
            print("error: give --config robot.toml or --sim", file=sys.stderr)
            return 2
        if args.listen:
            config = dataclasses.replace(config, zenoh=dataclasses.replace(
                config.zenoh, listen=tuple(args.listen)))
        elif args.sim:
            config = dataclasses.replace(config, zenoh=SessionOptions(listen=(free_endpoint(),)))
        session_cfg = build_config(config.zenoh)
    except (ConfigError, ZenohConfigError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    logs.setup(config.log_file, logging.DEBUG if args.verbose else logging.INFO)
    try:
        session = zenoh.open(session_cfg)
    except zenoh.ZError as exc:
        print(f"error: cannot open the Zenoh session: {exc}", file=sys.stderr)
        return 1
    sim = None
    notes: tuple[str, ...] = ()
    if args.sim:
        from . import procs
        from . import sim as simmod

        try:
            sim = simmod.launch(config.robot, config.zenoh.listen[0], args.object, args.seed,
                                args.time_scale, session, args.base_start)
        except (procs.ChildError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            session.close()
            return 1
        from behaviors.work import TableSpec

        extra: dict = {} if sim.tool_from_camera is None else {
            "tool_from_camera": sim.tool_from_camera}
        if sim.table is not None:
            extra["table_footprint"] = TableSpec(tuple(sim.table["center"]),
                                                 tuple(sim.table["size"]))
        settings = dataclasses.replace(config.settings, base_from_plate=xyz_yaw(sim.arm_mount),
                                       **extra)
        config = dataclasses.replace(config, base=sim.base_port is not None, camera=sim.camera,
                                     settings=settings, base_pose=sim.base_start,
                                     table=sim.table or config.table)
        notes = tuple(f"--sim: {n}" for n in sim.notes)
        for n in notes:
            print(n, file=sys.stderr, flush=True)
    daemon = Daemon(config, session, notes)
    stop = threading.Event()
    ui = None
    try:
        daemon.start()
        if config.zenoh.listen:
            print(config.zenoh.listen[0], flush=True)
        if args.ui:
            ui = _start_ui(config, args.ui_port)
            print(ui.url, flush=True)
        _serve(daemon, stop)
    except (OSError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    finally:
        if ui is not None:
            ui.close()
        daemon.close()
        session.close()
        if sim is not None:
            sim.close()
    return 0


class _Ui:
    """The tablet page (app/ui, docs/ui.md): its bridge's own session and its server."""

    def __init__(self, bridge, server) -> None:
        self.bridge, self.server, self.url = bridge, server, server.url

    def close(self) -> None:
        self.server.close()
        self.bridge.close()


def _start_ui(config, port: int | None) -> _Ui:
    """Start the page's bridge (connected to the daemon's endpoint, or the configured
    ones) and its HTTP/WebSocket server on `[ui] host` (default loopback)."""
    from .ui.bridge import Bridge, BridgeConfig
    from .ui.server import UiServer

    u = config.ui
    connect = config.zenoh.listen[:1] or config.zenoh.connect
    bridge = Bridge(BridgeConfig(config.robot, tuple(connect), u.get("user"), u.get("password"),
                                 bool(u.get("router_auth", False)),
                                 "peer" if config.zenoh.listen else "client"))
    try:
        server = UiServer(bridge, str(u.get("host", "127.0.0.1")),
                          int(port if port is not None else u.get("port", 0)))
    except RuntimeError:
        bridge.close()
        raise
    return _Ui(bridge, server)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["demo"] or (argv[:1] == ["bench"] and "--sim" in argv):  # docs/sim.md
        from . import bench_sim, demo

        return (demo.main if argv[0] == "demo" else bench_sim.main)(argv[1:])
    ap = argparse.ArgumentParser(prog="python -m app", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="the onboard daemon")
    r.add_argument("--config", help="robot.toml")
    r.add_argument("--sim", action="store_true", help="the whole simulated robot")
    r.add_argument("--object", help="--sim: the object on the table")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--robot", help="robot name (keys robot/NAME/...)")
    r.add_argument("--listen", action="append", default=[], metavar="EP")
    r.add_argument("--journal", help="journal file (overrides the config)")
    r.add_argument("--time-scale", type=float, default=1.0,
                   help="--sim: the emulators' clock speed-up")
    r.add_argument("--ui", action="store_true",
                   help="also serve the tablet page (its URL is the second stdout line)")
    r.add_argument("--ui-port", type=int, help="the page's port (default [ui] port or free)")
    r.add_argument("--base-start", type=_pose3, metavar="X,Y,THETA",
                   help="--sim: where the world puts the base (map; default the world's)")
    r.add_argument("-v", "--verbose", action="store_true")
    ro = sub.add_parser("router", help="the authenticated Zenoh router")
    ro.add_argument("--config", required=True, help="router.json5 (Zenoh's format)")
    sub.add_parser("demo", add_help=False,
                   help="--sim: pick and place in the simulated world (demo --sim -h)")
    b = sub.add_parser("bench", help="e-stop latency, tick rate while planning, round trip "
                       "(bench --sim -h: picks in the simulated world)")
    b.add_argument("--json", action="store_true")
    b.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    if args.command == "run":
        return run(args)
    if args.command == "router":
        from .router import RouterConfigError, serve

        logging.basicConfig(level=logging.INFO, stream=sys.stderr)
        try:
            return serve(args.config)
        except RouterConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    from .bench import main as bench_main

    return bench_main(args)


if __name__ == "__main__":
    sys.exit(main())
