"""The life of a node process: open its Zenoh session with a one-line error, and serve
until SIGTERM or SIGINT."""

from __future__ import annotations

import signal
import sys
import threading

import zenoh


def open_session(config: zenoh.Config, prog: str) -> zenoh.Session | None:
    """`zenoh.open(config)`, or None after one line on stderr naming why it failed."""
    try:
        return zenoh.open(config)
    except zenoh.ZError as e:
        print(f"{prog}: cannot open the Zenoh session: {' '.join(str(e).split())}", file=sys.stderr)
        return None


def wait_for_signal(poll: float = 0.5) -> None:
    """Block until SIGTERM or SIGINT (installs handlers for both; main thread only)."""
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    while not done.wait(poll):
        pass
