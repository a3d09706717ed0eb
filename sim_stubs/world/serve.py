"""The world's Zenoh queryables (docs/sim.md, "Keys"): the wrist camera and the true state.

- ``robot/<NAME>/camera/capture``: request ``{"id"?}`` (or empty); reply payload PNG bytes
  (encoding ``image/png``), attachment JSON ``{"stamp" (unix s), "width", "height", "fx",
  "fy", "cx", "cy", "sim_time" (s), "id"?}`` (OpenCV pinhole). A bad request gets an
  error reply ``{"error": "<field>: <problem>"}``.
- ``robot/<NAME>/camera/alive``: liveliness token while the camera is served (as the real
  camera node declares it).
- ``robot/<NAME>/sim/world``: reply JSON, the true state in ``map``
  (:meth:`sim_stubs.world.physics.World.true_state`).
- ``robot/<NAME>/sim/picture``: request ``{"eye"?: [x, y, z], "target"?: [x, y, z] (map,
  m; default the fixed overview viewpoint, or with ``"focus": "object"`` a close view of
  the object), "width"?, "height"? (px, default 800 × 600)}``;
  reply a PNG of the world now (``image/png``), attachment ``{"stamp", "sim_time", "eye",
  "target"}``.
- ``robot/<NAME>/sim/fault`` (only when the launch passes a fault handler): request one of
  ``{"stall": bool}``, ``{"crash_motor": 1…6}``, ``{"squeeze": N}``, ``{"slip": [dx, dy,
  dθ], "over"?: s}``; reply ``{"ok": true, ...}`` (:meth:`sim_stubs.world.launch.SimRobot.
  inject`): the world's faults for the fault tests, never part of a real robot.

Queries are answered from a small worker pool, never on Zenoh's own threads.
"""

from __future__ import annotations

import json
import logging
import re
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import zenoh

from common.payload import BadRequest, decode_object, number, numbers, optional_id
from common.queries import query_payload, reply_json

from .render import (
    RenderThread,
    WorldRenderer,
    encode_png,
    object_viewpoint,
    overview_viewpoint,
)

log = logging.getLogger(__name__)
_NAME_RE = re.compile(r"[A-Za-z0-9_\-]{1,64}")


def check_robot_name(name: object) -> str:
    """A robot name usable as one key-expression chunk (1–64 of A–Z a–z 0–9 _ -)."""
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        raise ValueError(f"robot name {name!r} must be 1–64 characters of A-Z a-z 0-9 _ -")
    return name


def capture_key(robot: str) -> str:
    """The camera's capture key of ``robot``."""
    return f"robot/{robot}/camera/capture"


def world_key(robot: str) -> str:
    """The true-state key of ``robot``."""
    return f"robot/{robot}/sim/world"


def picture_key(robot: str) -> str:
    """The world-picture key of ``robot``."""
    return f"robot/{robot}/sim/picture"


class WorldServer:
    """Serves the wrist camera and the true state of one world on ``session``.
    ``state`` returns the true-state payload; ``renders`` runs rendering jobs."""

    def __init__(self, session: zenoh.Session, robot: str, renders: RenderThread,
                 state: Callable[[], dict[str, Any]],
                 faults: Callable[[dict[str, Any]], dict[str, Any]] | None = None) -> None:
        robot = check_robot_name(robot)
        self._faults = faults
        self._renders, self._state = renders, state
        self._pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="sim-world-query")
        self._closed = False
        self._queryables = [
            session.declare_queryable(capture_key(robot), self._submit(self._capture)),
            session.declare_queryable(world_key(robot), self._submit(self._world)),
            session.declare_queryable(picture_key(robot), self._submit(self._picture)),
        ]
        if faults is not None:
            self._queryables.append(
                session.declare_queryable(f"robot/{robot}/sim/fault", self._submit(self._fault)))
        self._token = session.liveliness().declare_token(f"robot/{robot}/camera/alive")

    def _submit(self, handler: Callable[[zenoh.Query], None]) -> Callable[[zenoh.Query], None]:
        def callback(query: zenoh.Query) -> None:
            if self._closed:
                return
            try:
                self._pool.submit(self._guarded, handler, query)
            except RuntimeError:  # the pool shut down meanwhile
                pass
        return callback

    @staticmethod
    def _guarded(handler: Callable[[zenoh.Query], None], query: zenoh.Query) -> None:
        try:
            handler(query)
        except BadRequest as e:
            reply_json(query, {"error": str(e)}, ok=False)
        except Exception as e:  # noqa: BLE001 - one line to the querier, never a dead worker
            log.warning("sim world query failed: %s", e)
            reply_json(query, {"error": f"{type(e).__name__}: {e}"}, ok=False)

    def _capture(self, query: zenoh.Query) -> None:
        request_id = optional_id(decode_object(query_payload(query)))

        def shoot(r: WorldRenderer) -> tuple[bytes, float, float]:
            stamp = time.time()
            sim_time = r.sync()
            return encode_png(r.wrist_image()), stamp, sim_time

        png, stamp, sim_time = self._renders.call(shoot)
        k = self._renders.intrinsics
        meta: dict[str, Any] = {"stamp": stamp, "width": k.width, "height": k.height,
                                "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
                                "sim_time": sim_time}
        if request_id is not None:
            meta["id"] = request_id
        query.reply(query.key_expr, png, encoding=zenoh.Encoding.IMAGE_PNG,
                    attachment=json.dumps(meta))
        query.drop()

    def _picture(self, query: zenoh.Query) -> None:
        req = decode_object(query_payload(query))
        eye = numbers(req, "eye", (3,), required=False)
        target = numbers(req, "target", (3,), required=False)
        width = int(number(req, "width", 16, 2048, default=800))  # type: ignore[arg-type]
        height = int(number(req, "height", 16, 2048, default=600))  # type: ignore[arg-type]
        focus = req.get("focus", "overview")
        if focus not in ("overview", "object"):
            raise BadRequest("focus", f"must be 'overview' or 'object', got {focus!r:.40}")
        if eye is not None and target is not None and np.linalg.norm(eye - target) < 1e-3:
            raise BadRequest("target", "must differ from eye")

        def shoot(r: WorldRenderer) -> tuple[bytes, float, float, list, list]:
            stamp = time.time()
            sim_time = r.sync()
            with r.world.lock:
                e, t = (overview_viewpoint if focus == "overview" else object_viewpoint)(r.world)
            e = e if eye is None else eye
            t = t if target is None else target
            return encode_png(r.picture(e, t, (width, height))), stamp, sim_time, list(e), list(t)

        png, stamp, sim_time, e, t = self._renders.call(shoot)
        meta = {"stamp": stamp, "sim_time": sim_time, "eye": [float(v) for v in e],
                "target": [float(v) for v in t]}
        query.reply(query.key_expr, png, encoding=zenoh.Encoding.IMAGE_PNG,
                    attachment=json.dumps(meta))
        query.drop()

    def _fault(self, query: zenoh.Query) -> None:
        assert self._faults is not None
        reply_json(query, {"ok": True, **self._faults(decode_object(query_payload(query)))},
                   ok=True)

    def _world(self, query: zenoh.Query) -> None:
        decode_object(query_payload(query))
        reply_json(query, self._state(), ok=True)

    def close(self) -> None:
        """Undeclare the queryables and stop the workers (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for q in (*self._queryables, self._token):
            try:
                q.undeclare()
            except zenoh.ZError:
                pass
        self._pool.shutdown(wait=True, cancel_futures=True)
