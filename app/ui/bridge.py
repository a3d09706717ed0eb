"""The tablet page's link to the robot: Zenoh on one side, the page's messages on the other.

The bridge opens its own Zenoh session (connected to the daemon or through the router,
with the tablet user's credentials when one is configured) and uses only the public task
interface of docs/app.md:

- it listens to ``state``, ``pose``, ``task/status/*``, ``tree``, ``task/model/*`` and
  ``camera/image`` and forwards each sample to every page;
- it forwards the page's requests to the queryables ``task/pick``, ``task/cancel``,
  ``estop``, ``task/history``, ``map`` and ``camera/view`` — nothing else; a request for any
  other operation is refused here, and the daemon checks every payload again as it does for
  any client.

Messages to the page are dicts ``{"type": ..., "data": ...}``; the page never sees Zenoh.
"""

from __future__ import annotations

import base64
import json
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import zenoh

from .geometry import NotOnTable, Pinhole, pixel_to_table

JSON = zenoh.Encoding.APPLICATION_JSON
Listener = Callable[[dict[str, Any]], None]

# The page's operations and the queryable each one uses (relative to robot/<NAME>/).
OPERATIONS: dict[str, str] = {
    "pick": "task/pick",
    "cancel": "task/cancel",
    "estop": "estop",
    "history": "task/history",
    "map": "map",
    "view": "camera/view",
}
QUERY_TIMEOUT = 5.0  # s: the daemon answers these within milliseconds when it is up
VIEW_TIMEOUT = 10.0  # s: a fresh wrist-camera image may need a render or a capture
ALIVE_PERIOD = 2.0  # s: how often the daemon's liveliness token is asked for


@dataclass(frozen=True)
class BridgeConfig:
    """Where the robot's task interface is and who the tablet is.

    ``connect``: Zenoh endpoints of the daemon or of the router (e.g. ``tcp/127.0.0.1:7447``);
    ``user``/``password``: the tablet user, what the page's login must match;
    ``router_auth``: the bridge's own Zenoh session presents the same user and password to
    the router (``transport/auth/usrpwd``), so the router's access control applies to
    everything the page does.
    """

    robot: str
    connect: tuple[str, ...] = ()
    user: str | None = None
    password: str | None = None
    router_auth: bool = False
    zenoh_mode: str = "client"

    @property
    def login_required(self) -> bool:
        return self.user is not None


@dataclass
class _Latest:
    """The latest sample of each stream, so a page that (re)connects starts complete."""

    items: dict[str, dict[str, Any]] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)


def session_config(cfg: BridgeConfig) -> zenoh.Config:
    """A Zenoh client config with explicit endpoints, no scouting, and the tablet's
    credentials (``transport/auth/usrpwd``) when it goes through the router."""
    z = zenoh.Config()
    z.insert_json5("mode", json.dumps(cfg.zenoh_mode))
    if cfg.connect:
        z.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    z.insert_json5("scouting/multicast/enabled", "false")
    z.insert_json5("scouting/gossip/enabled", "false")
    if cfg.router_auth and cfg.user is not None:
        z.insert_json5(
            "transport/auth/usrpwd",
            json.dumps({"user": cfg.user, "password": cfg.password or ""}),
        )
    return z


class Bridge:
    """Zenoh ↔ page messages for one robot. Thread-safe; ``close()`` is idempotent."""

    def __init__(self, cfg: BridgeConfig, session: zenoh.Session | None = None) -> None:
        self.cfg = cfg
        self._own_session = session is None
        self.session = session if session is not None else zenoh.open(session_config(cfg))
        self._prefix = f"robot/{cfg.robot}"
        self._listeners: set[Listener] = set()
        self._lock = threading.Lock()
        self._latest = _Latest()
        self._daemon_alive = False
        self._closed = False
        self._images: dict[str, dict[str, Any]] = {}  # recent images' meta by id, for taps
        self._subs = [
            self.session.declare_subscriber(f"{self._prefix}/state", self._on("state")),
            self.session.declare_subscriber(f"{self._prefix}/pose", self._on("pose")),
            self.session.declare_subscriber(f"{self._prefix}/task/status/*", self._on("status")),
            self.session.declare_subscriber(f"{self._prefix}/tree", self._on("tree")),
            self.session.declare_subscriber(f"{self._prefix}/task/model/*", self._on("model")),
            self.session.declare_subscriber(f"{self._prefix}/camera/image", self._on_image),
            self.session.liveliness().declare_subscriber(
                f"{self._prefix}/app/alive", self._on_alive, history=True
            ),
        ]
        self._stop = threading.Event()
        self._watcher = threading.Thread(target=self._watch_alive, daemon=True,
                                         name="ui-alive")
        self._watcher.start()

    # -- streams --------------------------------------------------------------------------
    def add_listener(self, fn: Listener) -> list[dict[str, Any]]:
        """Register ``fn`` for every message; returns the latest of each stream to replay."""
        with self._lock:
            self._listeners.add(fn)
        with self._latest.lock:
            replay = list(self._latest.items.values())
        replay.append({"type": "link", "data": {"daemon": self._daemon_alive}})
        return replay

    def remove_listener(self, fn: Listener) -> None:
        with self._lock:
            self._listeners.discard(fn)

    def _emit(self, msg: dict[str, Any], remember: str | None = None) -> None:
        if remember is not None:
            with self._latest.lock:
                self._latest.items[remember] = msg
        with self._lock:
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(msg)
            except Exception:  # a page that went away must not stop the others
                self.remove_listener(fn)

    def _on(self, kind: str) -> Callable[[zenoh.Sample], None]:
        def handler(sample: zenoh.Sample) -> None:
            try:
                data = json.loads(sample.payload.to_bytes())
            except (UnicodeDecodeError, json.JSONDecodeError):
                return  # not ours to interpret; the daemon publishes JSON only
            if not isinstance(data, dict):
                return
            # One latest per stream: the page follows the newest task.
            self._emit({"type": kind, "data": data, "received": time.time()}, remember=kind)

        return handler

    def _on_image(self, sample: zenoh.Sample) -> None:
        meta: dict[str, Any] = {}
        if sample.attachment is not None:
            try:
                meta = json.loads(sample.attachment.to_bytes())
            except (UnicodeDecodeError, json.JSONDecodeError):
                meta = {}
        png = base64.b64encode(sample.payload.to_bytes()).decode("ascii")
        self._emit({"type": "image", "data": {"png": png, "meta": meta,
                                              "image": self._remember(meta)},
                    "received": time.time()})

    def _remember(self, meta: dict[str, Any]) -> str:
        """An id for an image whose meta a later tap (op ``pixel``) refers to."""
        key = uuid.uuid4().hex[:10]
        with self._lock:
            self._images[key] = meta
            while len(self._images) > 64:
                self._images.pop(next(iter(self._images)))
        return key

    def _on_alive(self, sample: zenoh.Sample) -> None:
        self._set_alive(sample.kind == zenoh.SampleKind.PUT)

    def _set_alive(self, alive: bool) -> None:
        changed = alive != self._daemon_alive
        self._daemon_alive = alive
        if changed:
            self._emit({"type": "link", "data": {"daemon": alive}})

    def _watch_alive(self, period: float = ALIVE_PERIOD) -> None:
        """Ask for the daemon's token every `period` s as well, so a token whose
        declaration this session missed is still seen (its loss arrives as a DELETE)."""
        key = f"{self._prefix}/app/alive"
        while not self._stop.wait(period):
            try:
                replies = list(self.session.liveliness().get(key, timeout=period / 2))
            except zenoh.ZError:
                continue
            if any(r.ok is not None for r in replies):  # its loss comes as a DELETE
                self._set_alive(True)

    # -- requests -------------------------------------------------------------------------
    def check_login(self, user: Any, password: Any) -> bool:
        """True when no login is configured or the credentials are the tablet user's."""
        if not self.cfg.login_required:
            return True
        import hmac

        ok_user = isinstance(user, str) and hmac.compare_digest(user, self.cfg.user or "")
        ok_pw = isinstance(password, str) and hmac.compare_digest(
            password, self.cfg.password or ""
        )
        return ok_user and ok_pw

    def request(self, op: str, payload: dict[str, Any]) -> dict[str, Any]:
        """Forward one page operation to its queryable; blocks up to the query timeout.

        Returns ``{"ok": bool, "data": reply JSON or {"error", "message"}}``.
        """
        if op == "pixel":
            return self._pixel(payload)
        key = OPERATIONS.get(op)
        if key is None:
            return {"ok": False, "data": {"error": "bad_request",
                                          "message": f"unknown operation {op!r}"}}
        body = dict(payload)
        if op == "pick":
            body.setdefault("id", f"tablet-{uuid.uuid4().hex[:12]}")
        timeout = VIEW_TIMEOUT if op == "view" else QUERY_TIMEOUT
        try:
            replies = self.session.get(
                f"{self._prefix}/{key}", payload=json.dumps(body), encoding=JSON,
                timeout=timeout,
            )
            for reply in replies:
                if reply.ok is not None:
                    return self._ok_reply(op, reply.ok)
                err = reply.err
                try:
                    data = json.loads(err.payload.to_bytes())
                except (UnicodeDecodeError, json.JSONDecodeError):
                    data = {"error": "failed", "message": err.payload.to_bytes()[:200].decode(
                        "utf-8", "replace")}
                return {"ok": False, "data": data}
        except zenoh.ZError as exc:
            return {"ok": False, "data": {"error": "unreachable", "message": str(exc)}}
        return {"ok": False, "data": {"error": "unreachable",
                                      "message": "the robot did not answer"}}

    def _ok_reply(self, op: str, sample: zenoh.Sample) -> dict[str, Any]:
        raw = sample.payload.to_bytes()
        if op == "view":
            meta = {}
            if sample.attachment is not None:
                try:
                    meta = json.loads(sample.attachment.to_bytes())
                except (UnicodeDecodeError, json.JSONDecodeError):
                    meta = {}
            return {"ok": True, "data": {
                "png": base64.b64encode(raw).decode("ascii"),
                "meta": meta, "image": self._remember(meta),
            }}
        try:
            return {"ok": True, "data": json.loads(raw)}
        except (UnicodeDecodeError, json.JSONDecodeError):
            return {"ok": False, "data": {"error": "failed", "message": "unreadable reply"}}

    def _pixel(self, payload: dict[str, Any]) -> dict[str, Any]:
        """A tap at (u, v) px on image ``image`` (a camera view or an orbit image) → the
        table point under it (map frame)."""
        with self._lock:
            meta = self._images.get(str(payload.get("image")))
        if not meta:
            return {"ok": False, "data": {"error": "bad_request",
                                          "message": "that camera image is gone; take a new one"}}
        if meta.get("map_from_camera") is None or meta.get("table_z") is None:
            return {"ok": False, "data": {"error": "bad_request", "message":
                                          "this image has no camera pose or table height"}}
        try:
            cam = Pinhole(int(meta["width"]), int(meta["height"]), float(meta["fx"]),
                          float(meta["fy"]), float(meta["cx"]), float(meta["cy"]))
            p = pixel_to_table(cam, meta["map_from_camera"], float(payload["u"]),
                               float(payload["v"]), float(meta["table_z"]))
        except (KeyError, TypeError, ValueError) as exc:
            msg = str(exc) if isinstance(exc, NotOnTable) else f"cannot use that tap: {exc}"
            return {"ok": False, "data": {"error": "bad_request", "message": msg}}
        return {"ok": True, "data": {"position": [float(v) for v in p]}}

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._watcher.join(ALIVE_PERIOD)
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        if self._own_session:
            self.session.close()


def parse_endpoints(values: Sequence[str]) -> tuple[str, ...]:
    """Zenoh endpoints from the command line, as a tuple."""
    return tuple(v for v in values if v)
