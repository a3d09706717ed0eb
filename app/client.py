"""The tablet's reference client of the task interface (also the tests' and the
benchmark's client).

    python -m app.client --robot NAME [--connect EP] [--zenoh-config FILE]
        pick X Y Z [--place X Y Z] [--model CLOUD.ply] [--id ID] [--follow]
        cancel TASK | estop on|off | status [TASK]

`pick --follow` shows a live bar of stage and progress on stderr and prints the final
status as JSON on stdout; exit 0 only when the task succeeded. Exit 1: rejected, or the
task ended otherwise; 2: bad arguments or nobody answered.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from hardware.nodekit.zenoh_config import (
    ZenohConfigError,
    add_arguments,
    build_config,
    options_from_args,
)

from .keys import TaskKeys

JSON = zenoh.Encoding.APPLICATION_JSON
FINAL = ("succeeded", "aborted", "canceled")


class NoAnswer(RuntimeError):
    """Nobody served the key within the timeout."""


class TaskClient:
    """Requests over an open session. Replies come back as (ok, body)."""

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self.session, self.keys = session, TaskKeys(robot)

    def query(self, key: str, body: Any, timeout: float = 5.0) -> tuple[bool, dict[str, Any]]:
        payload = body if isinstance(body, bytes | str) else json.dumps(body)
        for reply in self.session.get(key, payload=payload, encoding=JSON, timeout=timeout):
            sample = reply.ok if reply.ok is not None else reply.err
            raw = sample.payload.to_bytes()
            try:
                return reply.ok is not None, json.loads(raw)
            except (UnicodeDecodeError, json.JSONDecodeError):
                return False, {"error": "unreadable", "message": raw[:200].decode("utf-8",
                                                                                 "replace")}
        raise NoAnswer(f"no answer on {key} within {timeout:g} s")

    def pick(self, target: Sequence[float], place: Sequence[float] | None = None,
             model: dict[str, Any] | None = None, rid: str | None = None,
             timeout: float = 5.0) -> tuple[bool, dict[str, Any]]:
        obj: dict[str, Any] = {"position": [float(v) for v in target]}
        if model is not None:
            obj["model"] = model
        body = {"id": rid or uuid.uuid4().hex, "object": obj,
                "place": None if place is None else {"position": [float(v) for v in place]}}
        return self.query(self.keys.pick, body, timeout)

    def cancel(self, task: str, timeout: float = 5.0) -> tuple[bool, dict[str, Any]]:
        return self.query(self.keys.cancel, {"task": task}, timeout)

    def estop(self, engage: bool, timeout: float = 5.0) -> tuple[bool, dict[str, Any]]:
        return self.query(self.keys.estop, {"engage": engage}, timeout)

    def status(self, task: str, timeout: float = 5.0) -> tuple[bool, dict[str, Any]]:
        return self.query(self.keys.status(task), {}, timeout)

    def next_sample(self, key: str, timeout: float = 3.0) -> dict[str, Any]:
        """The next message put on `key` (NoAnswer after `timeout` s)."""
        got: list[dict[str, Any]] = []
        event = threading.Event()

        def on(sample: zenoh.Sample) -> None:
            if not got:
                got.append(json.loads(sample.payload.to_bytes()))
                event.set()

        sub = self.session.declare_subscriber(key, on)
        try:
            if not event.wait(timeout):
                raise NoAnswer(f"nothing on {key} within {timeout:g} s")
        finally:
            sub.undeclare()
        return got[0]

    def state(self, timeout: float = 3.0) -> dict[str, Any]:
        return self.next_sample(self.keys.state, timeout)

    def follow(self, task: str, on_status: Callable[[dict[str, Any]], None] | None = None,
               timeout: float = 3600.0) -> dict[str, Any]:
        """Wait for the task's final status (pushed, and polled every 2 s in case a put
        was missed); calls `on_status` with each status seen."""
        latest: list[dict[str, Any]] = []
        done = threading.Event()

        def seen(msg: dict[str, Any]) -> None:
            if msg.get("task") != task:
                return
            latest[:] = [msg]
            if on_status is not None:
                on_status(msg)
            if msg.get("state") in FINAL:
                done.set()

        sub = self.session.declare_subscriber(
            self.keys.status(task), lambda s: seen(json.loads(s.payload.to_bytes())))
        deadline = time.monotonic() + timeout
        try:
            while not done.is_set() and time.monotonic() < deadline:
                try:
                    ok, msg = self.status(task, timeout=2.0)
                    if ok:
                        seen(msg)
                except NoAnswer:
                    pass
                done.wait(2.0)
        finally:
            sub.undeclare()
        if not latest:
            raise NoAnswer(f"no status of task {task}")
        return latest[0]


def _bar(msg: dict[str, Any]) -> str:
    p = float(msg.get("progress") or 0.0)
    filled = int(round(24 * p))
    return (f"\r{msg.get('state', '?'):>9} {msg.get('stage', '?'):<9} "
            f"[{'#' * filled}{'.' * (24 - filled)}] {100 * p:3.0f}%  "
            f"{str(msg.get('message', ''))[:60]:<60}")


def _load_model(path: str) -> dict[str, Any]:
    from grasp.ply import read_ply

    cloud = read_ply(path)
    return {"points": cloud.points.tolist(), "normals": cloud.normals.tolist()}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m app.client", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", required=True)
    ap.add_argument("--timeout", type=float, default=5.0, help="per request (s)")
    add_arguments(ap)
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("pick")
    p.add_argument("xyz", nargs=3, type=float, metavar="X")
    p.add_argument("--place", nargs=3, type=float, metavar="X")
    p.add_argument("--model", help="an oriented cloud (PLY, map frame) sent with the request")
    p.add_argument("--id", help="request id (default: random)")
    p.add_argument("--follow", action="store_true")
    c = sub.add_parser("cancel")
    c.add_argument("task")
    e = sub.add_parser("estop")
    e.add_argument("on_off", choices=("on", "off"))
    s = sub.add_parser("status")
    s.add_argument("task", nargs="?")
    args = ap.parse_args(argv)
    try:
        opts = options_from_args(args)
        cfg = build_config(opts)
        model = _load_model(args.model) if getattr(args, "model", None) else None
    except (ZenohConfigError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        session = zenoh.open(cfg)
    except zenoh.ZError as exc:
        print(f"error: cannot open a Zenoh session: {exc}", file=sys.stderr)
        return 2
    client = TaskClient(session, args.robot)
    try:
        return _run(client, args, model)
    except NoAnswer as exc:
        print(f"error: {exc} (is the daemon running and reachable?)", file=sys.stderr)
        return 2
    finally:
        session.close()


def _run(client: TaskClient, args: argparse.Namespace, model: dict[str, Any] | None) -> int:
    if args.command == "pick":
        ok, reply = client.pick(args.xyz, args.place, model, args.id, args.timeout)
        print(json.dumps(reply), flush=True)
        if not ok:
            print(f"rejected: {reply.get('error')}: {reply.get('message')}", file=sys.stderr)
            return 1
        if not args.follow:
            return 0
        tty = sys.stderr.isatty()

        def show(msg: dict[str, Any]) -> None:
            if tty:
                sys.stderr.write(_bar(msg))
                sys.stderr.flush()
            else:
                print(_bar(msg).strip(), file=sys.stderr, flush=True)

        final = client.follow(reply["task"], show)
        if tty:
            sys.stderr.write("\n")
        print(json.dumps(final), flush=True)
        return 0 if final.get("state") == "succeeded" else 1
    if args.command == "cancel":
        ok, reply = client.cancel(args.task, args.timeout)
    elif args.command == "estop":
        ok, reply = client.estop(args.on_off == "on", args.timeout)
    elif args.task:
        ok, reply = client.status(args.task, args.timeout)
    else:
        ok, reply = True, client.state(args.timeout)
    print(json.dumps(reply), flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
