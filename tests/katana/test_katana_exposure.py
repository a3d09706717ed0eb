"""Exposing the arm only through an authenticated router (issue 7 §3, docs/API.md
"Exposing the robot"): a router with user/password authentication and an access-control
list; the node joins it with `--zenoh-config` (Zenoh's JSON5) as an authenticated
client; a tablet with its own password commands the arm through the router; a wrong
password or no password does not get in."""

from __future__ import annotations

import json
import os
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from hardware.katana.client import KatanaClient

pytestmark = pytest.mark.timeout(120)
ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def router_config(endpoint: str, users: Path) -> dict:
    """The router of docs/API.md, with `users` as its dictionary file."""
    rule = {
        "id": "arm",
        "permission": "allow",
        "flows": ["ingress", "egress"],
        "messages": [
            "put",
            "delete",
            "declare_subscriber",
            "declare_queryable",
            "query",
            "reply",
            "liveliness_token",
            "declare_liveliness_subscriber",
            "liveliness_query",
        ],
        "key_exprs": ["robot/*/arm/**"],
    }
    return {
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "auth": {
                "usrpwd": {"user": "router", "password": "r-secret", "dictionary_file": str(users)}
            }
        },
        "access_control": {
            "enabled": True,
            "default_permission": "deny",
            "rules": [rule],
            "subjects": [
                {"id": "arm", "usernames": ["arm"]},
                {"id": "tablet", "usernames": ["tablet"]},
            ],
            "policies": [{"rules": ["arm"], "subjects": ["arm", "tablet"]}],
        },
    }


def client_config(endpoint: str, user: str | None, password: str | None) -> zenoh.Config:
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    if user is not None:
        cfg.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password}))
    return cfg


def test_the_arm_is_reachable_only_through_the_authenticated_router(emulator, tmp_path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    users = tmp_path / "users.txt"
    users.write_text("arm:a-secret\ntablet:t-secret\n")
    router_file = tmp_path / "router.json5"
    router_file.write_text(json.dumps(router_config(endpoint, users)))
    node_file = tmp_path / "arm.json5"
    node_file.write_text(  # JSON5: comments, unquoted keys, single quotes
        "{ // the arm node joins the router as an authenticated client\n"
        f"  mode: 'client', connect: {{ endpoints: ['{endpoint}'] }},\n"
        "  scouting: { multicast: { enabled: false } },\n"
        "  transport: { auth: { usrpwd: { user: 'arm', password: 'a-secret' } } } }\n"
    )
    router = zenoh.open(zenoh.Config.from_file(str(router_file)))
    emu = emulator()
    robot = f"exp{os.getpid()}"
    node = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hardware.katana.node",
            "--port",
            emu.url,
            "--robot",
            robot,
            "--zenoh-config",
            str(node_file),
        ],
        cwd=ROOT,
        env=ENV,
        stderr=subprocess.PIPE,
        text=True,
    )
    tablet = None
    try:
        ready, _, _ = select.select([node.stderr], [], [], 30)
        assert ready and "serving" in node.stderr.readline()  # type: ignore[union-attr]
        tablet = zenoh.open(client_config(endpoint, "tablet", "t-secret"))
        arm = KatanaClient(tablet, robot)
        deadline = time.monotonic() + 20
        info = None
        while info is None and time.monotonic() < deadline:
            info = arm.info(timeout=1.0)
        assert info is not None and info["model"], "the arm is not reachable through the router"
        assert arm.move([0.5, 1.0, 0.3, -0.2, 0.4]).ok
        arm.close()
        for user, password in (("tablet", "wrong"), (None, None)):
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                zenoh.open(client_config(endpoint, user, password))
    finally:
        node.terminate()
        node.wait(10)
        if tablet is not None:
            tablet.close()
        router.close()
