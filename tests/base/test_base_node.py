"""The base's Zenoh node over real sessions on loopback (multicast off, explicit
tcp/127.0.0.1 endpoints on free ports) with the real driver on the emulator's pty:
odometry stream with covariance, state, cmd_vel and its 0.6 s timeout, goto with
progress and stall, stop / estop / motors, bad payloads, busy, idempotent ids, the
heartbeat watchdog, liveliness lost when the node process is killed."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from hardware.base.client import BaseClient
from hardware.base.driver import PioneerBase
from hardware.base.keys import BaseKeys
from hardware.base.node import BaseNode, NodeConfig
from hardware.nodekit.zenoh_config import loopback_config
from sim_stubs.base import NO_DRIFT, PioneerEmulator

from .conftest import wait_until

pytestmark = pytest.mark.timeout(90)
ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Rig:
    def __init__(self, robot: str, time_scale: float = 4.0, heartbeat_timeout: float = 1.0):
        self.emu = PioneerEmulator(time_scale=time_scale, drift=NO_DRIFT)
        self.base = PioneerBase.open(self.emu.serve_pty())
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.node_session = zenoh.open(loopback_config(listen=[endpoint]))
        self.client_session = zenoh.open(loopback_config(connect=[endpoint]))
        self.node = BaseNode(
            self.base, self.node_session, NodeConfig(robot, heartbeat_timeout=heartbeat_timeout)
        )
        self.node.start()
        self.keys = BaseKeys(robot)
        self.clients: list[BaseClient] = []
        self.events: list[dict] = []
        self._ev = self.client_session.declare_subscriber(
            self.keys.event, lambda s: self.events.append(json.loads(s.payload.to_bytes()))
        )
        wait_until(self._node_reachable, 10, "the node's queryables to be routed")

    def _node_reachable(self) -> bool:
        replies = self.client_session.get(self.keys.info, timeout=1.0)
        return any(r.ok is not None for r in replies)

    def client(self, **kw) -> BaseClient:
        c = BaseClient(self.client_session, self.keys.robot, **kw)
        self.clients.append(c)
        return c

    def query(self, key: str, payload: bytes | str) -> tuple[bool, dict]:
        for reply in self.client_session.get(key, payload=payload, timeout=10.0):
            if reply.ok is not None:
                return True, json.loads(reply.ok.payload.to_bytes())
            return False, json.loads(reply.err.payload.to_bytes())
        raise AssertionError(f"no reply on {key}")

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self._ev.undeclare()
        self.node.close()
        self.client_session.close()
        self.node_session.close()
        self.base.close()
        self.emu.close()


@pytest.fixture
def rig():
    made: list[Rig] = []

    def make(**kw) -> Rig:
        r = Rig(f"t{len(made)}x{os.getpid()}", **kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def test_odom_stream_with_covariance_and_state(rig) -> None:
    r = rig()
    c = r.client()
    assert c.motors(True).ok
    seen: list[dict] = []
    c.on_odom(seen.append)
    c.cmd_vel(0.3, 0.0)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.5:
        c.cmd_vel(0.3, 0.0)
        time.sleep(0.1)
    wait_until(lambda: len(seen) > 12, 5, "odometry messages")
    o = seen[-1]
    assert o["frame"] == "odom" and o["child_frame"] == "base_link"
    assert o["x"] > 0.1 and len(o["covariance"]) == 9 and o["covariance"][0] > 0
    stamps = [m["stamp"] for m in seen[-10:]]
    assert min(b - a for a, b in zip(stamps, stamps[1:], strict=False)) > 0.05  # ≈ 10 Hz
    pose = seen[0]["x"], seen[0]["y"], seen[0]["theta"]
    from hardware.base.geometry import compose

    for m in seen[1:]:
        pose = compose(pose, m["delta"])
    assert pose == pytest.approx((o["x"], o["y"], o["theta"]), abs=1e-6)
    st = c.state()
    assert st is not None and st["device"] == "ok" and st["motors"] is True
    assert st["battery"] > 10
    assert c.alive()
    info = c.info()
    assert info["subclass"] == "p3dx" and info["max_speed"] == pytest.approx(1.5)


def test_cmd_vel_timeout_stops_the_base(rig) -> None:
    r = rig()
    c = r.client()
    c.motors(True)
    c.cmd_vel(0.25, 0.1)
    wait_until(lambda: r.emu.velocity()[0] > 0.05, 5, "motion")
    wait_until(lambda: r.emu.velocity() == (0.0, 0.0), 5, "the 0.6 s timeout stop")
    wait_until(
        lambda: any(e.get("code") == "cmd_vel_timeout" for e in r.events), 5, "timeout event"
    )
    assert r.emu.stats.watchdog_trips == 0  # the node stopped it, not the robot


def test_cmd_vel_clamped_and_bad_payloads_ignored(rig) -> None:
    r = rig()
    c = r.client()
    c.motors(True)
    for bad in (b"not json", b'{"v": true, "w": 0}', b'{"v": NaN, "w": 0}', b'{"v": 1}'):
        r.client_session.put(r.keys.cmd_vel, bad)
    wait_until(lambda: sum(e.get("code") == "bad_request" for e in r.events) >= 4, 5, "rejects")
    assert r.emu.velocity() == (0.0, 0.0)
    c.cmd_vel(9.0, 0.0)
    wait_until(lambda: r.emu.velocity()[0] > 0.2, 5, "motion")
    assert r.base.limits()[0] == pytest.approx(1.5)


def test_goto_reaches_a_relative_goal_with_progress(rig) -> None:
    r = rig(time_scale=5.0)
    c = r.client()
    c.motors(True)
    res = c.goto(0.6, 0.3, 0.5, timeout=60)
    assert res.ok, res
    left = res.body["remaining"]
    assert math.hypot(left[0], left[1]) < 0.02 and abs(left[2]) < 0.02
    x, y, th = r.emu.true_pose()  # no drift: the truth equals the odometry
    assert math.hypot(x - 0.6, y - 0.3) < 0.03 and abs(th - 0.5) < 0.03
    progress = [e["progress"] for e in r.events if e.get("status") == "running"]
    assert progress and progress[-1] > 0.5


def test_goto_stopped_on_stall_and_by_stop_and_busy(rig) -> None:
    r = rig()
    c = r.client()
    c.motors(True)
    pending = c.goto_async(2.0, 0.0, 0.0, timeout=60)
    wait_until(lambda: r.emu.velocity()[0] > 0.05, 10, "goto motion")
    busy = c.goto(1.0, 0.0)
    assert busy.status == "rejected" and busy.code == "busy"
    r.emu.stall(True)
    res = pending.result(20)
    assert res.status == "failed" and res.code == "stalled", res
    r.emu.stall(False)
    pending = c.goto_async(2.0, 0.0, 0.0, timeout=60)
    wait_until(lambda: r.emu.velocity()[0] > 0.05, 10, "goto motion")
    assert c.stop().ok
    res = pending.result(20)
    assert res.status == "stopped" and "stop requested" in res.error
    wait_until(lambda: r.emu.velocity() == (0.0, 0.0), 10, "stop")


def test_estop_and_motors(rig) -> None:
    r = rig()
    c = r.client()
    assert c.motors(True).ok
    wait_until(lambda: r.emu.motors_enabled, 5, "motors on")
    c.cmd_vel(0.5, 0.0)
    wait_until(lambda: r.emu.velocity()[0] > 0.1, 5, "motion")
    assert c.estop().ok
    wait_until(lambda: r.emu.velocity() == (0.0, 0.0), 2, "e-stop")
    assert c.motors(False).ok
    wait_until(lambda: not r.emu.motors_enabled, 5, "motors off")
    res = c.goto(0.5, 0.0)
    assert res.status == "rejected" and res.code == "motors_off"


@pytest.mark.parametrize(
    ("key", "payload", "field"),
    [
        ("goto", b"[1, 2]", "payload"),
        ("goto", b'{"x": "1", "y": 0, "client": "c"}', "x"),
        ("goto", b'{"x": 100, "y": 0, "client": "c"}', "x"),
        ("goto", b'{"x": 1, "y": 0}', "client"),
        ("motors", b'{"on": 1}', "on"),
        ("stop", b'{"id": ""}', "id"),
        ("stop", b"{" * 50, "payload"),
    ],
)
def test_bad_requests_rejected_naming_the_field(rig, key, payload, field) -> None:
    r = rig()
    ok, body = r.query(r.keys.cmd(key), payload)
    assert not ok and body["status"] == "rejected"
    assert body["error"].startswith(field), body
    assert r.emu.velocity() == (0.0, 0.0)


def test_same_id_not_executed_twice(rig) -> None:
    r = rig()
    c = r.client()
    first = c.send("motors", {"id": "m-1", "on": True})
    again = c.send("motors", {"id": "m-1", "on": True})
    assert first.ok and again.body == first.body
    conflict = c.send("stop", {"id": "m-1"})
    assert conflict.code == "id_conflict"


def test_heartbeat_watchdog_stops_goto_of_a_silent_client(rig) -> None:
    r = rig(heartbeat_timeout=0.5)
    c = r.client()
    c.motors(True)
    pending = c.goto_async(3.0, 0.0, 0.0, timeout=60)
    wait_until(lambda: r.emu.velocity()[0] > 0.05, 10, "goto motion")
    c._hb_stop.set()  # the commander hangs: its heartbeats stop
    res = pending.result(20)
    assert res.status == "stopped" and "heartbeat" in res.error, res
    wait_until(lambda: r.emu.velocity() == (0.0, 0.0), 10, "the stop")


def test_node_process_liveliness_lost_when_killed() -> None:
    emu = PioneerEmulator(time_scale=2.0)
    port = emu.serve_pty()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hardware.base.node",
            "--port",
            port,
            "--robot",
            "live",
            "--listen",
            endpoint,
        ],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
    )
    session = zenoh.open(loopback_config(connect=[endpoint]))
    seen: list[bool] = []
    try:
        line = proc.stderr.readline()
        assert "base node serving robot/live/base" in line, line
        c = BaseClient(session, "live", heartbeat=False)
        sub = c.watch_alive(seen.append)
        wait_until(lambda: True in seen, 10, "the liveliness token")
        assert c.odom(5.0) is not None
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        wait_until(lambda: seen[-1] is False, 10, "the token to vanish")
        sub.undeclare()
        c.close()
    finally:
        if proc.poll() is None:
            proc.kill()
        session.close()
        emu.close()


def test_node_cli_bad_arguments_exit_2() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "hardware.base.node", "--port", "/dev/null", "--robot", "a/b"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
