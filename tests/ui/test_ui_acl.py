"""The page's bridge as the tablet user through the authenticated router (python -m app
router with app.router.acl_config, real sessions on loopback): everything the page uses
gets through (state, pose, tree, model, orbit images, the daemon's liveliness, the task
queries, map, camera/view); nothing of the drivers does (arm commands and state, the
camera's own capture)."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from app import procs
from app.harness import free_endpoint, wait_until
from app.router import acl_config, client_config
from app.ui.bridge import Bridge, BridgeConfig

ROBOT = "ua"
SERVED = ("task/pick", "task/cancel", "task/history", "estop", "map", "camera/view",
          "camera/capture", "arm/cmd/move")
STREAMS = ("state", "pose", "tree", "task/model/t-1", "camera/image", "arm/state")


@pytest.fixture(scope="module")
def router(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    tmp = tmp_path_factory.mktemp("ui-router")
    endpoint = free_endpoint()
    users = tmp / "users.txt"
    users.write_text("daemon:robot-secret\ntablet:tablet-secret\n")
    cfg = tmp / "router.json5"
    cfg.write_text(json.dumps(acl_config([endpoint], str(users), ["daemon"], ["tablet"])))
    proc = procs.spawn("app", ["router", "--config", str(cfg)])
    assert procs.first_line(proc, "router") == endpoint
    yield endpoint
    procs.stop(proc)


@pytest.fixture(scope="module")
def robot_side(router: str) -> Iterator[list[str]]:
    """A stand-in for the daemon and the drivers as the robot's user: serves SERVED,
    publishes STREAMS every 50 ms, holds the daemon's liveliness token."""
    session = zenoh.open(client_config([router], "daemon", "robot-secret"))
    asked: list[str] = []

    def serve(query: zenoh.Query) -> None:
        asked.append(str(query.key_expr))
        query.reply(query.key_expr, json.dumps({"served": str(query.key_expr)}))

    ents: list[Any] = [session.declare_queryable(f"robot/{ROBOT}/{k}", serve) for k in SERVED]
    token = session.liveliness().declare_token(f"robot/{ROBOT}/app/alive")
    stop = threading.Event()

    def publish() -> None:
        while not stop.is_set():
            for k in STREAMS:
                session.put(f"robot/{ROBOT}/{k}", json.dumps({"key": k, "stamp": time.time()}))
            stop.wait(0.05)

    th = threading.Thread(target=publish, daemon=True)
    th.start()
    time.sleep(0.5)  # declarations reach the router
    yield asked
    stop.set()
    th.join(2.0)
    token.undeclare()
    for e in ents:
        e.undeclare()
    session.close()


def test_the_bridge_gets_what_the_page_needs_and_nothing_of_the_drivers(
        router: str, robot_side: list[str]) -> None:
    bridge = Bridge(BridgeConfig(ROBOT, (router,), "tablet", "tablet-secret", router_auth=True))
    got: list[dict[str, Any]] = []
    try:
        got.extend(bridge.add_listener(got.append))  # the replay, then what comes
        kinds = {"state", "pose", "tree", "model", "image"}
        wait_until(lambda: kinds <= {m["type"] for m in got}, 15.0, f"samples of {kinds}")
        wait_until(lambda: any(m["type"] == "link" and m["data"]["daemon"] for m in got),
                   10.0, "the daemon's liveliness through the router")
        for op, payload in (("pick", {"object": {"position": [1, 0, 0.4]}}),
                            ("cancel", {"task": "t-1"}), ("history", {}), ("estop",
                            {"engage": False}), ("map", {}), ("view", {})):
            r = bridge.request(op, payload)
            assert r["ok"], (op, r)
        robot_side.clear()
        tablet = zenoh.open(client_config([router], "tablet", "tablet-secret"))
        try:
            seen: list[bytes] = []
            sub = tablet.declare_subscriber(f"robot/{ROBOT}/arm/state",
                                            lambda s: seen.append(s.payload.to_bytes()))
            for k in ("camera/capture", "arm/cmd/move"):
                replies = list(tablet.get(f"robot/{ROBOT}/{k}", payload="{}", timeout=1.0))
                assert not [r for r in replies if r.ok is not None], k
            time.sleep(0.5)  # arm/state is put every 50 ms: nothing may arrive
            sub.undeclare()
            assert seen == []
            assert not [k for k in robot_side if "arm" in k or "capture" in k]
        finally:
            tablet.close()
        assert bridge.request("drive", {})["data"]["error"] == "bad_request"  # no such op
    finally:
        bridge.close()
