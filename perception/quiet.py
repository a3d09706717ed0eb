"""Keep native libraries (COLMAP's glog, Ceres) off the terminal unless asked.

COLMAP logs through glog from C++ and some of its controllers write progress straight to
the process's standard error, bypassing any Python-side setting; the only reliable way to
silence it is to point file descriptor 2 elsewhere for the duration of the native call.
See docs/perception.md ("Quiet logs").
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterator

import pycolmap


def _writes_to_fd2(stream: object) -> bool:
    try:
        return stream.fileno() == 2  # type: ignore[attr-defined]
    except (AttributeError, OSError, ValueError):
        return False


@contextlib.contextmanager
def native_quiet(verbose: bool = False) -> Iterator[None]:
    """While active, COLMAP's messages do not reach stderr (unless ``verbose``).

    File descriptor 2 points to a temporary file whose content is dropped; Python's
    ``sys.stderr``, when it is that descriptor, writes to a duplicate of the real one
    meanwhile, so the pipeline's own progress and errors still reach the terminal.
    Process-wide while active: other threads' native stderr output is dropped too.
    """
    if verbose:
        pycolmap.logging.minloglevel = 0
        yield
        return
    pycolmap.logging.minloglevel = 2  # errors only
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all: nothing to protect
        yield
        return
    python_stderr = sys.stderr
    ours = None
    if _writes_to_fd2(python_stderr):
        ours = open(os.dup(saved), "w", buffering=1, encoding=python_stderr.encoding,  # noqa: SIM115
                    errors="backslashreplace")
        sys.stderr = ours
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield
        finally:
            if ours is not None:
                ours.flush()
                sys.stderr = python_stderr
                ours.close()
            os.dup2(saved, 2)
            os.close(saved)
