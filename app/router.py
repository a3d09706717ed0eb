"""`python -m app router --config router.json5`: the robot's Zenoh router, with access
control (default deny), user/password authentication and optional mTLS — all from
Zenoh's own JSON5 configuration (docs/app.md "Who may command the robot";
app/router.example.json5). A Python session in router mode is a full router."""

from __future__ import annotations

import json
import logging
import signal
import threading
from pathlib import Path

import zenoh

log = logging.getLogger("app.router")


class RouterConfigError(ValueError):
    pass


def load_router_config(path: str | Path) -> zenoh.Config:
    """The router's config; RouterConfigError unless it is a router with access control
    on and a default of deny."""
    p = Path(path)
    if not p.is_file():
        raise RouterConfigError(f"router config {p} does not exist")
    try:
        cfg = zenoh.Config.from_file(str(p))
    except (zenoh.ZError, ValueError) as exc:
        raise RouterConfigError(f"router config {p} is not valid: "
                                f"{' '.join(str(exc).split())[:200]}") from None

    def get(key: str) -> object:
        try:
            return json.loads(cfg.get_json(key))
        except (zenoh.ZError, ValueError, AttributeError):
            return None

    if get("mode") != "router":
        raise RouterConfigError(f"{p}: mode must be \"router\"")
    acl = get("access_control") or {}
    if not isinstance(acl, dict) or not acl.get("enabled"):
        raise RouterConfigError(f"{p}: access_control must be enabled")
    if acl.get("default_permission") != "deny":
        raise RouterConfigError(f"{p}: access_control.default_permission must be \"deny\"")
    return cfg


def listen_endpoints(cfg: zenoh.Config) -> list[str]:
    try:
        eps = json.loads(cfg.get_json("listen/endpoints"))
    except (zenoh.ZError, ValueError):
        return []
    if isinstance(eps, dict):  # per-mode form {router: [...], ...}
        eps = eps.get("router", [])
    return [str(e) for e in eps or []]


def serve(path: str | Path, stop: threading.Event | None = None) -> int:
    cfg = load_router_config(path)
    session = zenoh.open(cfg)
    for ep in listen_endpoints(cfg) or ["(default endpoint)"]:
        print(ep, flush=True)
    log.info("router serving with access control")
    stop = stop or threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stop.wait()
    except KeyboardInterrupt:
        pass
    session.close()
    return 0
