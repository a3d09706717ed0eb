"""The node survives what kills a naive one (issue 7 §1): the device goes away under it
(the emulator process is killed) — the loss is published (state `device: lost`, an
event), commands are rejected with `device_lost`, and when a new emulator comes up on
the same TCP port the node reopens it by itself and serves again; and the watchdog
follows the client that issued the active command, not whoever else sends heartbeats."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hardware.katana.model import default_model

pytestmark = pytest.mark.timeout(120)
ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
FAR = [2.5, 1.0, 0.0, 0.0, 0.0]


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def collect(rig, key: str) -> list[dict]:
    seen: list[dict] = []
    rig.session.declare_subscriber(key, lambda s: seen.append(json.loads(s.payload.to_bytes())))
    return seen


def test_lost_device_is_published_rejected_and_reopened(node_rig, emulator, until) -> None:
    port = free_port()
    rig = node_rig(tcp=port)
    events, states = collect(rig, rig.keys.event), collect(rig, rig.keys.state)
    client = rig.client()
    assert client.move([0.5, 1.0, 0.3, -0.2, 0.4]).ok
    rig.emulator.kill()
    until(lambda: any(s["device"] == "lost" for s in states[-5:]), 15, "state says lost")
    lost = [s for s in states if s["device"] == "lost"][-1]
    assert lost["error"].startswith("device_lost: ") and "joints" not in lost
    until(
        lambda: any(e["command"] == "device" and e["status"] == "lost" for e in events),
        5,
        "a device-lost event",
    )
    refused = client.move([0.0, 1.0, 0.0, 0.0, 0.0])
    assert refused.status == "rejected" and refused.code == "device_lost", refused
    assert client.stop().code == "device_lost"
    time.sleep(0.5)  # the node keeps trying with backoff; nothing listens yet
    assert rig.node.device.lost
    emulator(tcp=port)  # the arm comes back on the same port
    until(
        lambda: any(e["command"] == "device" and e["status"] == "restored" for e in events),
        30,
        "a device-restored event",
    )
    until(
        lambda: states[-1]["device"] == "ok" and states[-1]["error"] is None, 10, "state ok again"
    )
    assert client.move([0.0, 1.0, 0.0, 0.0, 0.0]).ok
    assert abs(states[-1]["joints"][1] - 1.0) < 0.0125


def test_device_lost_mid_move_fails_the_move_with_device_lost(node_rig, until) -> None:
    port = free_port()
    rig = node_rig(tcp=port, time_scale=1.0)
    client = rig.client()
    pending = client.send_async("move", {"joints": FAR})
    until(lambda: (client.state() or {}).get("moving"), 10, "the move starts")
    rig.emulator.kill()
    result = pending.result(30)
    assert result.status == "failed" and result.code == "device_lost", result
    until(lambda: client.state()["device"] == "lost", 10, "state says lost")


COMMANDER = """
import os, sys, time, zenoh
from hardware.katana.client import KatanaClient
from hardware.nodekit.zenoh_config import loopback_config
session = zenoh.open(loopback_config(connect=[sys.argv[1]]))
arm = KatanaClient(session, sys.argv[2], heartbeat_period=0.05)
arm.send_async("move", {"id": "doomed", "joints": [2.5, 1.0, 0.0, 0.0, 0.0]})
deadline = time.monotonic() + 20
while not (arm.state(1.0) or {}).get("moving") and time.monotonic() < deadline:
    time.sleep(0.01)
print("moving", flush=True)
time.sleep(0.2)
os._exit(0)  # the commander dies mid-move: no goodbye, no more heartbeats
"""


def test_watchdog_follows_the_commander_not_other_clients(node_rig, until) -> None:
    rig = node_rig(time_scale=0.5, heartbeat_timeout=0.5)
    events = collect(rig, rig.keys.event)
    observer = rig.client(heartbeat_period=0.05)  # beats all along, commands nothing
    observer.state(timeout=5)
    proc = subprocess.run(
        [sys.executable, "-c", COMMANDER, rig.endpoint, rig.keys.robot],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert "moving" in proc.stdout, proc.stderr
    until(lambda: any(e["command"] == "watchdog" for e in events), 10, "a watchdog stop")
    stop = next(e for e in events if e["command"] == "watchdog")
    assert stop["id"] == "doomed" and stop["status"] == "stopped"
    assert stop["code"] == "no_heartbeat" and stop["client"] != observer.client_id
    until(
        lambda: any(e["id"] == "doomed" and e["command"] == "move" for e in events),
        10,
        "the move's own result",
    )
    moved = next(e for e in events if e["id"] == "doomed" and e["command"] == "move")
    assert moved["status"] == "stopped" and "command link silent" in moved["error"]
    until(lambda: not observer.state()["moving"], 5, "the arm stands still")
    target = default_model().encoders_from_joints(FAR)[0]
    assert abs(observer.state()["encoders"][0] - target) > 1000  # stopped well short


def test_a_motion_from_a_client_that_never_beats_is_rejected(node_rig) -> None:
    rig = node_rig(heartbeat_timeout=0.3)
    observer = rig.client(heartbeat_period=0.05)  # someone else beats
    observer.state(timeout=5)
    ok, body = rig.get("move", json.dumps({"client": "ghost", "joints": FAR}))
    assert not ok and body["code"] == "no_heartbeat" and "client ghost" in body["error"]
    assert observer.move([0.5, 1.0, 0.3, -0.2, 0.4]).ok  # its own heartbeat counts


def test_the_node_moves_and_stops_on_a_bad_line(node_rig, until) -> None:
    rig = node_rig(
        "--corrupt-rate",
        "0.3",
        "--drop-rate",
        "0.05",
        "--seed",
        "5",
        time_scale=1.0,
        read_timeout=0.1,
    )
    client = rig.client()
    assert client.move([0.5, 1.0, 0.3, -0.2, 0.4], timeout=30).ok
    pending = client.send_async("move", {"joints": FAR})
    until(lambda: (client.state() or {}).get("moving"), 10, "the move starts")
    assert client.stop().ok
    assert pending.result(30).status == "stopped"
    still: list[dict] = []

    def standing() -> bool:  # on this line some samples carry only the read's error
        s = client.state()
        if s.get("encoders") is not None and s.get("moving") is False:
            still.append(s)
        return bool(still)

    until(standing, 10, "a sample with the arm standing still")
    target = default_model().encoders_from_joints(FAR)[0]
    assert abs(still[-1]["encoders"][0] - target) > 1000
