"""Decoding the task interface's requests (docs/app.md "Task interface") with the node
conventions of common.payload: every problem is one `BadRequest(field,
message)`, answered `bad_request`; nothing moves."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from common.payload import BadRequest, decode_object, numbers, validate_id

MAX_PICK_BYTES = 4 * 1024 * 1024  # a pick may carry an oriented cloud (the model extension)
MAX_MODEL_POINTS = 60_000
MAX_SMALL_BYTES = 4096


@dataclass(frozen=True, eq=False)
class PickRequest:
    id: str
    target: np.ndarray
    place: np.ndarray | None
    model: tuple[np.ndarray, np.ndarray] | None


def _position(obj: Any, field: str) -> np.ndarray:
    """`obj["position"]` as 3 finite numbers; BadRequest names `field.position`."""
    if not isinstance(obj, dict):
        raise BadRequest(field, "must be an object {\"position\": [x, y, z]}")
    try:
        return numbers(obj, "position", (3,))
    except BadRequest as exc:
        raise BadRequest(f"{field}.{exc.field}", exc.message) from None


def parse_pick(raw: bytes | None) -> PickRequest:
    req = decode_object(raw, max_bytes=MAX_PICK_BYTES)
    if "id" not in req:
        raise BadRequest("id", "missing")
    rid = validate_id(req["id"])
    if "object" not in req:
        raise BadRequest("object", "missing")
    target = _position(req["object"], "object")
    place = None if req.get("place") is None else _position(req["place"], "place")
    model = None
    obj = req["object"]
    if obj.get("model") is not None:
        m = obj["model"]
        if not isinstance(m, dict):
            raise BadRequest("object.model", "must be {\"points\": [[x,y,z]...], "
                             "\"normals\": [[nx,ny,nz]...]}")
        try:
            pts = numbers(m, "points", (None, 3))
            nrm = numbers(m, "normals", (None, 3))
        except BadRequest as exc:
            raise BadRequest(f"object.model.{exc.field}", exc.message) from None
        if len(pts) != len(nrm) or not 0 < len(pts) <= MAX_MODEL_POINTS:
            raise BadRequest("object.model", f"points and normals must have the same count "
                             f"in 1…{MAX_MODEL_POINTS}")
        if np.any(np.linalg.norm(nrm, axis=1) < 1e-6):
            raise BadRequest("object.model.normals", "every normal must be non-zero")
        model = (pts, nrm)
    extra = set(req) - {"id", "object", "place"}
    if extra:
        raise BadRequest(sorted(extra)[0], "unknown field")
    return PickRequest(rid, target, place, model)


def parse_cancel(raw: bytes | None) -> str:
    req = decode_object(raw, max_bytes=MAX_SMALL_BYTES)
    if "task" not in req:
        raise BadRequest("task", "missing")
    return validate_id(req["task"], "task")


def parse_estop(raw: bytes | None) -> bool:
    req = decode_object(raw, max_bytes=MAX_SMALL_BYTES)
    if "engage" not in req:
        raise BadRequest("engage", "missing")
    if not isinstance(req["engage"], bool):
        raise BadRequest("engage", "must be true or false")
    return req["engage"]


def request_id_of(raw: bytes | None) -> str | None:
    """The request's id if it can be read at all (for the reply to a bad request)."""
    try:
        req = decode_object(raw, max_bytes=MAX_PICK_BYTES)
        return validate_id(req.get("id"))
    except BadRequest:
        return None
