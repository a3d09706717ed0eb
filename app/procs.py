"""Child processes of the simulated robot: started with the parent's interpreter, killed
with the parent (PR_SET_PDEATHSIG on Linux), their first stdout line read with a deadline."""

from __future__ import annotations

import ctypes
import os
import selectors
import signal
import subprocess
import sys
import time
from collections.abc import Sequence

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child before exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


class ChildError(RuntimeError):
    """A child process did not start as expected (names it and its stderr tail)."""


def spawn(module: str, args: Sequence[str], stderr_path: str | None = None
          ) -> subprocess.Popen[str]:
    err = open(stderr_path, "ab") if stderr_path else subprocess.DEVNULL  # noqa: SIM115
    return subprocess.Popen([sys.executable, "-m", module, *args], stdout=subprocess.PIPE,
                            stderr=err, text=True, preexec_fn=_die_with_parent,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})


def first_line(proc: subprocess.Popen[str], what: str, timeout: float = 20.0) -> str:
    """The child's first stdout line (ChildError if it exits or stays silent)."""
    assert proc.stdout is not None
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            if sel.select(timeout=0.2):
                line = proc.stdout.readline()
                if line:
                    return line.strip()
                break
            if proc.poll() is not None:
                break
    finally:
        sel.close()
    code = proc.poll()
    stop(proc)
    raise ChildError(f"{what} did not start (exit code {code})")


def stop(proc: subprocess.Popen[str], timeout: float = 3.0) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout)
    if proc.stdout is not None:
        proc.stdout.close()
