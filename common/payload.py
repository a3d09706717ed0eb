"""Strict decoding of JSON request payloads.

Every problem raises `BadRequest(field, message)`: `field` names the offending field
("payload" for the whole message), `message` says what is wrong in one line. The bounds
are checked before the JSON parser runs, so a huge or deeply nested payload costs one
linear scan, never a RecursionError. Numbers are JSON numbers only: booleans, strings,
null, NaN and infinities are rejected where a number is expected.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

MAX_PAYLOAD_BYTES = 64 * 1024
MAX_DEPTH = 8
ID_MAX_CHARS = 64
_ID_RE = re.compile(rf"[\x20-\x7e]{{1,{ID_MAX_CHARS}}}")  # printable ASCII
_STRING_RE = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)
_OPEN = frozenset(b"[{")
_CLOSE = frozenset(b"]}")


class BadRequest(ValueError):
    """A request that cannot be served: `field` (the offending field, or "payload") and a
    one-line `message`."""

    def __init__(self, field: str, message: str) -> None:
        self.field, self.message = field, message
        super().__init__(f"{field}: {message}")


def nesting_depth(raw: bytes) -> int:
    """The deepest bracket nesting of JSON text `raw` (brackets inside strings ignored)."""
    opens = raw.count(b"[") + raw.count(b"{")
    if opens <= 1:
        return opens
    depth = deepest = 0
    for byte in _STRING_RE.sub(b'""', raw):
        if byte in _OPEN:
            depth += 1
            deepest = max(deepest, depth)
        elif byte in _CLOSE:
            depth -= 1
    return deepest


def _reject_constant(name: str) -> Any:
    raise BadRequest("payload", f"{name} is not a JSON number")


def decode_object(
    raw: bytes | bytearray | memoryview | None,
    max_bytes: int = MAX_PAYLOAD_BYTES,
    max_depth: int = MAX_DEPTH,
) -> dict[str, Any]:
    """The JSON object in `raw` (an empty payload is the empty object). Raises
    BadRequest when it is larger than `max_bytes`, nested deeper than `max_depth`, not
    UTF-8 JSON, contains NaN/Infinity, or is not an object."""
    data = bytes(raw or b"")
    if len(data) > max_bytes:
        raise BadRequest("payload", f"{len(data)} bytes, more than the limit of {max_bytes}")
    if not data.strip():
        return {}
    depth = nesting_depth(data)
    if depth > max_depth:
        raise BadRequest("payload", f"nested {depth} deep, more than the limit of {max_depth}")
    try:
        obj = json.loads(data.decode("utf-8"), parse_constant=_reject_constant)
    except UnicodeDecodeError as e:
        raise BadRequest("payload", f"not UTF-8: {e.reason} at byte {e.start}") from None
    except json.JSONDecodeError as e:
        raise BadRequest("payload", f"not JSON: {e.msg} at character {e.pos}") from None
    except RecursionError:  # pragma: no cover - the depth bound comes first
        raise BadRequest("payload", "nested too deep") from None
    if not isinstance(obj, dict):
        raise BadRequest("payload", f"must be a JSON object, got {type(obj).__name__}")
    return obj


def is_number(value: object) -> bool:
    """A finite JSON number (int or float, not bool)."""
    return (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(float(value))
    )


def validate_id(value: object, field: str = "id") -> str:
    """A request id: 1–64 printable ASCII characters."""
    if not isinstance(value, str) or not _ID_RE.fullmatch(value):
        shown = value if not isinstance(value, str) else f"{len(value)} characters"
        raise BadRequest(
            field, f"must be 1–{ID_MAX_CHARS} printable ASCII characters, got {shown!r}"
        )
    return value


def optional_id(req: dict[str, Any], field: str = "id") -> str | None:
    """`req[field]` validated as an id, or None when absent."""
    return None if req.get(field) is None else validate_id(req[field], field)


def number(
    req: dict[str, Any],
    field: str,
    low: float | None = None,
    high: float | None = None,
    default: float | None = None,
    required: bool = True,
) -> float | None:
    """`req[field]` as a finite number in the open-closed interval (low, high]; `default`
    (or None when not `required`) if absent."""
    if field not in req or req[field] is None:
        if required and default is None:
            raise BadRequest(field, "missing")
        return default
    value = req[field]
    if not is_number(value):
        raise BadRequest(field, f"must be a finite number, got {json.dumps(value)[:40]}")
    v = float(value)
    if (low is not None and not v > low) or (high is not None and not v <= high):
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        raise BadRequest(field, f"{v:g} is outside ({lo}, {hi}]")
    return v


def _leaves_are_numbers(value: object, depth: int = 0) -> bool:
    if isinstance(value, list):
        return depth < MAX_DEPTH and all(_leaves_are_numbers(v, depth + 1) for v in value)
    return is_number(value)


def numbers(
    req: dict[str, Any],
    field: str,
    shape: Sequence[int | None] | None = None,
    required: bool = True,
) -> np.ndarray | None:
    """`req[field]` as a float array of finite JSON numbers (nested lists); `shape` with
    None for a free axis. None when absent and not `required`."""
    if field not in req or req[field] is None:
        if required:
            raise BadRequest(field, "missing")
        return None
    value = req[field]
    if not isinstance(value, list) or not _leaves_are_numbers(value):
        raise BadRequest(field, "must be a list of finite JSON numbers (no strings, booleans)")
    try:
        a = np.asarray(value, dtype=float)
    except ValueError:
        raise BadRequest(field, "rows of different lengths") from None
    if shape is not None and (
        a.ndim != len(shape)
        or any(s is not None and s != n for s, n in zip(shape, a.shape, strict=True))
    ):
        want = " × ".join("K" if s is None else str(s) for s in shape)
        raise BadRequest(field, f"must have shape {want}, got {' × '.join(map(str, a.shape))}")
    return a


def boolean(req: dict[str, Any], field: str) -> bool:
    """`req[field]` as a JSON boolean (required)."""
    value = req.get(field)
    if not isinstance(value, bool):
        raise BadRequest(field, f"must be true or false, got {json.dumps(value)[:40]}")
    return value


def choice(req: dict[str, Any], field: str, options: Sequence[str]) -> str:
    """`req[field]` as one of `options` (required)."""
    value = req.get(field)
    if not isinstance(value, str) or value not in options:
        raise BadRequest(field, f"must be one of {', '.join(options)}")
    return value
