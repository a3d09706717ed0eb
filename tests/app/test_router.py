"""The authenticated router (python -m app router) with real sessions on loopback: the
tablet user may use the task interface and read state, not reach the arm's command keys;
a peer without credentials is refused."""

from __future__ import annotations

import json
import threading
import time

import pytest
import zenoh

from app import procs
from app.harness import free_endpoint, wait_until
from app.router import acl_config, client_config

ROBOT = "ra"


@pytest.fixture(scope="module")
def router(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("router")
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
def robot_side(router):
    """A stand-in for the daemon and the arm node, logged in as the robot's user: it
    serves the task keys, the e-stop and an arm command key, and publishes state."""
    session = zenoh.open(client_config([router], "daemon", "robot-secret"))
    asked: list[str] = []

    def serve(query: zenoh.Query) -> None:
        asked.append(str(query.key_expr))
        query.reply(query.key_expr, json.dumps({"served": str(query.key_expr)}))

    ents = [session.declare_queryable(f"robot/{ROBOT}/{k}", serve) for k in
            ("task/pick", "task/cancel", "estop", "arm/cmd/move")]
    stop = threading.Event()

    def publish() -> None:
        while not stop.is_set():
            session.put(f"robot/{ROBOT}/state", json.dumps({"mode": "idle"}))
            session.put(f"robot/{ROBOT}/arm/state", json.dumps({"joints": []}))
            stop.wait(0.05)

    th = threading.Thread(target=publish, daemon=True)
    th.start()
    time.sleep(0.5)  # declarations reach the router
    yield session, asked
    stop.set()
    th.join(2.0)
    for e in ents:
        e.undeclare()
    session.close()


def _ask(session, key, timeout=2.0):
    return [r.ok.payload.to_bytes() for r in session.get(key, payload="{}", timeout=timeout)
            if r.ok is not None]


def test_tablet_may_use_the_task_interface_and_read_state(router, robot_side):
    tablet = zenoh.open(client_config([router], "tablet", "tablet-secret"))
    try:
        for key in ("task/pick", "task/cancel", "estop"):
            replies = wait_until(lambda k=key: _ask(tablet, f"robot/{ROBOT}/{k}"), 10.0, key)
            assert json.loads(replies[0])["served"] == f"robot/{ROBOT}/{key}"
        got: list[bytes] = []
        sub = tablet.declare_subscriber(f"robot/{ROBOT}/state",
                                        lambda s: got.append(s.payload.to_bytes()))
        wait_until(lambda: got, 10.0, "state sample")
        sub.undeclare()
    finally:
        tablet.close()


def test_tablet_cannot_reach_the_arm_or_read_other_keys(router, robot_side):
    session, asked = robot_side
    tablet = zenoh.open(client_config([router], "tablet", "tablet-secret"))
    try:
        wait_until(lambda: _ask(tablet, f"robot/{ROBOT}/estop"), 10.0, "tablet connected")
        asked.clear()
        assert _ask(tablet, f"robot/{ROBOT}/arm/cmd/move") == []
        tablet.put(f"robot/{ROBOT}/arm/cmd/move", b'{"joints": [0, 0, 0, 0, 0]}')
        got: list[bytes] = []
        sub = tablet.declare_subscriber(f"robot/{ROBOT}/arm/state",
                                        lambda s: got.append(s.payload.to_bytes()))
        time.sleep(0.5)  # the publisher puts every 50 ms: nothing must arrive
        sub.undeclare()
        assert got == []
        assert not any("arm" in k for k in asked)
    finally:
        tablet.close()


@pytest.mark.parametrize("user,password", [(None, None), ("tablet", "wrong")])
def test_peer_without_valid_credentials_is_refused(router, robot_side, user, password):
    try:
        session = zenoh.open(client_config([router], user, password))
    except zenoh.ZError:
        return  # refused at the handshake
    try:
        assert _ask(session, f"robot/{ROBOT}/estop", timeout=1.0) == []
    finally:
        session.close()


def test_router_refuses_a_config_without_default_deny(tmp_path):
    cfg = tmp_path / "open.json5"
    cfg.write_text(json.dumps({"mode": "router", "listen": {"endpoints": [free_endpoint()]},
                               "access_control": {"enabled": True,
                                                  "default_permission": "allow"}}))
    proc = procs.spawn("app", ["router", "--config", str(cfg)])
    assert proc.wait(30.0) == 2
    procs.stop(proc)
