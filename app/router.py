"""`python -m app router --config router.json5`: the robot's Zenoh router, with access
control (default deny), user/password authentication and optional mTLS — all from
Zenoh's own JSON5 configuration (docs/app.md "Who may command the robot";
app/router.example.json5). A Python session in router mode is a full router."""

from __future__ import annotations

import json
import logging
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


def serve(path: str | Path) -> int:
    """Run the router until SIGTERM / SIGINT; prints its listen endpoints first."""
    from hardware.nodekit.runtime import open_session, wait_for_signal

    cfg = load_router_config(path)
    session = open_session(cfg, "app router")
    if session is None:
        return 1
    for ep in listen_endpoints(cfg) or ["(default endpoint)"]:
        print(ep, flush=True)
    log.info("router serving with access control")
    wait_for_signal()
    session.close()
    return 0


# Exactly what the tablet page uses (docs/ui.md), all of it the daemon's; nothing of the
# drivers (arm/*, base/*, camera/capture).
TABLET_QUERIES = ("robot/*/task/pick", "robot/*/task/cancel", "robot/*/task/history",
                  "robot/*/task/status/*", "robot/*/estop", "robot/*/map",
                  "robot/*/camera/view")
TABLET_READS = ("robot/*/state", "robot/*/pose", "robot/*/task/status/*", "robot/*/tree",
                "robot/*/task/model/*", "robot/*/camera/image")
TABLET_ALIVE = ("robot/*/app/alive",)  # the daemon's liveliness token
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")


def acl_config(listen: list[str], dictionary_file: str, robot_users: list[str],
               tablet_users: list[str], tls: dict | None = None) -> dict:
    """A router configuration (Zenoh's schema, as a dict to write as JSON/JSON5): default
    deny; the robot's users (daemon, driver nodes) may do anything under robot/**; the
    tablet's users may do what the tablet page needs (TABLET_QUERIES, TABLET_READS, the
    daemon's liveliness token), nothing else, nothing of the drivers; every link
    authenticates with user/password from `dictionary_file` (lines user:password);
    `tls`: the transport/link/tls section for mTLS (root_ca_certificate,
    listen_certificate, listen_private_key, enable_mtls)."""
    cfg: dict = {
        "mode": "router",
        "listen": {"endpoints": listen},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": dictionary_file}}},
        "access_control": {
            "enabled": True,
            "default_permission": "deny",
            "rules": [
                {"id": "robot-all", "permission": "allow", "flows": ["ingress", "egress"],
                 "messages": list(ALL_MESSAGES), "key_exprs": ["robot/**"]},
                {"id": "tablet-ask", "permission": "allow", "flows": ["ingress"],
                 "messages": ["query"], "key_exprs": list(TABLET_QUERIES)},
                {"id": "tablet-answers", "permission": "allow", "flows": ["egress"],
                 "messages": ["reply"], "key_exprs": list(TABLET_QUERIES)},
                {"id": "tablet-subscribe", "permission": "allow", "flows": ["ingress"],
                 "messages": ["declare_subscriber"], "key_exprs": list(TABLET_READS)},
                {"id": "tablet-receive", "permission": "allow", "flows": ["egress"],
                 "messages": ["put"], "key_exprs": list(TABLET_READS)},
                {"id": "tablet-watch", "permission": "allow", "flows": ["ingress"],
                 "messages": ["declare_liveliness_subscriber", "liveliness_query"],
                 "key_exprs": list(TABLET_ALIVE)},
                {"id": "tablet-alive", "permission": "allow", "flows": ["egress"],
                 "messages": ["liveliness_token", "reply"], "key_exprs": list(TABLET_ALIVE)},
            ],
            "subjects": [{"id": "robot", "usernames": robot_users},
                         {"id": "tablet", "usernames": tablet_users}],
            "policies": [
                {"id": "robot", "rules": ["robot-all"], "subjects": ["robot"]},
                {"id": "tablet", "rules": ["tablet-ask", "tablet-answers", "tablet-subscribe",
                                           "tablet-receive", "tablet-watch", "tablet-alive"],
                 "subjects": ["tablet"]},
            ],
        },
    }
    if tls is not None:
        cfg["transport"]["link"] = {"tls": tls}
    return cfg


def client_config(connect: list[str], user: str | None, password: str | None,
                  mode: str = "client") -> zenoh.Config:
    """A session that reaches the robot through the router as `user` (None: no
    credentials, which the router refuses)."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("connect/endpoints", json.dumps(connect))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    if user is not None:
        cfg.insert_json5("transport/auth/usrpwd", json.dumps({"user": user,
                                                               "password": password}))
    return cfg
