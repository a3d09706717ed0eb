"""The arm's Zenoh node over real sessions on loopback (multicast scouting off, explicit
tcp/127.0.0.1 endpoints on free ports) with the real driver on the emulator's pty:
commands, the state stream during a long move, bad payloads, busy, stop, the heartbeat
watchdog, crash and recovery, and liveliness lost when the node process is killed."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from hardware.katana.arm import Katana
from hardware.katana.client import KatanaClient
from hardware.katana.keys import ArmKeys, session_config
from hardware.katana.node import ArmNode, NodeConfig
from sim_stubs.katana import Faults, KatanaEmulator, PtyServer

pytestmark = pytest.mark.timeout(60)
ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Rig:
    """Emulator + driver + node session + client session."""

    def __init__(
        self,
        robot: str,
        faults: Faults | None = None,
        time_scale: float = 25.0,
        heartbeat_timeout: float = 1.0,
        calibrated: bool = True,
    ) -> None:
        self.emu = KatanaEmulator(time_scale=time_scale, calibrated=calibrated, faults=faults)
        self.server = PtyServer(self.emu)
        self.arm = Katana.open(self.server.path, poll_interval=0.01, calibration_poll=0.05)
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.node_session = zenoh.open(session_config(listen=[endpoint], multicast=False))
        self.client_session = zenoh.open(session_config(connect=[endpoint], multicast=False))
        self.node = ArmNode(
            self.arm,
            self.node_session,
            NodeConfig(robot, rate=20.0, heartbeat_timeout=heartbeat_timeout),
        )
        self.node.start()
        self.keys = ArmKeys(robot)

    def client(self, **kw) -> KatanaClient:
        c = KatanaClient(self.client_session, self.keys.robot, **kw)
        self._clients.append(c)
        return c

    _clients: list[KatanaClient]

    def close(self) -> None:
        for c in self._clients:
            c.close()
        self.node.close()
        self.client_session.close()
        self.node_session.close()
        self.arm.close()
        self.server.stop()


@pytest.fixture
def rig(request) -> Iterator[Rig]:
    kw = getattr(request, "param", {})
    r = Rig(f"r{os.getpid()}x{free_port()}", **kw)
    r._clients = []
    yield r
    r.close()


def wait_state(client: KatanaClient) -> dict:
    state = client.state(timeout=5.0)
    assert state is not None, "no state message"
    return state


def test_move_command_and_state_stream(rig: Rig) -> None:
    events: list[dict] = []
    sub = rig.client_session.declare_subscriber(
        rig.keys.event, lambda s: events.append(json.loads(s.payload.to_bytes()))
    )
    client = rig.client()
    state = wait_state(client)
    assert len(state["joints"]) == 5 and len(state["encoders"]) == 6 and state["error"] is None
    assert set(state["gripper"]) == {"encoder", "open_fraction"}
    result = client.move([0.3, 1.0, 0.2, 0.0, 0.1])
    assert result.ok, result
    assert result.joints is not None and abs(result.joints[0] - 0.3) < 0.01
    assert abs(rig.emu.snapshot().joints[0] - 0.3) < 0.01
    assert client.gripper(close=True).ok
    assert client.info()["firmware"] == "3.8"
    seqs = []
    for _ in range(3):
        before = client.state()["seq"]
        while client.state()["seq"] == before:
            time.sleep(0.01)
        seqs.append(client.state()["seq"])
    assert seqs == sorted(seqs) and len(set(seqs)) == 3
    time.sleep(0.2)
    assert any(e["id"] == result.id and e["status"] == "succeeded" for e in events)
    sub.undeclare()


@pytest.mark.parametrize("rig", [{"calibrated": False}], indirect=True)
def test_calibrate_trajectory_motors_through_the_node(rig: Rig) -> None:
    client = rig.client()
    wait_state(client)
    refused = client.move([0.0, 1.0, 0.0, 0.0, 0.0])
    assert refused.status == "failed" and "NotCalibrated" in (refused.error or "")
    assert client.calibrate(timeout=30).ok
    assert all(rig.emu.snapshot().calibrated)
    assert client.move([0.0, 1.0, 0.0, 0.0, 0.0]).ok
    result = client.trajectory([0.5, 1.0], [[0.1, 1.1, 0.1, 0.0, 0.0], [0.2, 1.0, 0.0, 0.1, 0.0]])
    assert result.ok, result
    assert abs(rig.emu.snapshot().joints[3] - 0.1) < 0.01
    bad = client.trajectory([1.0, 0.5], [[0.1, 1.1, 0.1, 0.0, 0.0], [0.2, 1.0, 0.0, 0.1, 0.0]])
    assert bad.status == "rejected" and "strictly increasing" in (bad.error or "")
    assert client.motors(on=False).ok and client.motors(on=True).ok


@pytest.mark.parametrize("rig", [{"time_scale": 3.0}], indirect=True)
def test_long_move_does_not_block_the_state_stream(rig: Rig) -> None:
    client = rig.client()
    wait_state(client)
    seen: list[dict] = []
    sub = rig.client_session.declare_subscriber(
        rig.keys.state, lambda s: seen.append(json.loads(s.payload.to_bytes()))
    )
    pending = client.send_async("move", {"joints": [1.5, 1.0, 0.0, 0.0, 0.0]})
    busy = client.move([0.0, 1.0, 0.0, 0.0, 0.0])
    assert busy.status == "rejected" and "busy" in (busy.error or "")
    result = pending.result(30)
    assert result.ok, result
    sub.undeclare()
    moving = [s for s in seen if s.get("moving")]
    assert len(moving) >= 3
    assert len({round(s["joints"][0], 3) for s in moving}) >= 3  # the stream shows the motion
    assert all(s["active"] and s["active"]["id"] == pending.id for s in moving)


def test_bad_payloads_get_an_error_naming_the_problem(rig: Rig) -> None:
    client = rig.client()
    wait_state(client)
    cases = [
        (b"not json", "not JSON"),
        (b"[1, 2]", "JSON object"),
        (json.dumps({"joints": [0, 1, 0]}).encode(), "'joints' must have shape [5]"),
        (json.dumps({"joints": [0, 1, 0, 0, "x"]}).encode(), "'joints' must hold numbers"),
        (json.dumps({}).encode(), "missing field 'joints'"),
        (json.dumps({"joints": [0, 2.5, 0, 0, 0]}).encode(), "joint 2 target 2.5000"),
        (json.dumps({"joints": [0, 1, 0, 0, 0], "timeout": -1}).encode(), "'timeout'"),
    ]
    for payload, problem in cases:
        replies = list(rig.client_session.get(rig.keys.cmd("move"), payload=payload, timeout=5))
        assert len(replies) == 1 and replies[0].err is not None
        body = json.loads(replies[0].err.payload.to_bytes())
        assert body["status"] == "rejected" and problem in body["error"], (problem, body)
    assert client.gripper(close=False).ok  # the node still serves
    r = client.send("gripper", {"action": "half"})
    assert r.status == "rejected" and "'action'" in (r.error or "")


@pytest.mark.parametrize("rig", [{"time_scale": 2.0}], indirect=True)
def test_stop_aborts_a_move(rig: Rig) -> None:
    client = rig.client()
    wait_state(client)
    pending = client.send_async("move", {"joints": [2.0, 1.0, 0.0, 0.0, 0.0]})
    while not (client.state().get("moving")):
        time.sleep(0.01)
    assert client.stop().ok
    result = pending.result(10)
    assert result.status == "stopped" and "stop requested" in (result.error or "")


@pytest.mark.parametrize("rig", [{"time_scale": 2.0, "heartbeat_timeout": 0.5}], indirect=True)
def test_heartbeat_watchdog(rig: Rig) -> None:
    silent = rig.client(heartbeat=False)
    wait_state(silent)
    refused = silent.move([0.5, 1.0, 0.0, 0.0, 0.0])
    assert refused.status == "rejected" and "heartbeat" in (refused.error or "")
    beating = rig.client(heartbeat_period=0.05)
    while not rig.node._heartbeat_fresh():
        time.sleep(0.01)
    pending = beating.send_async("move", {"joints": [2.0, 1.0, 0.0, 0.0, 0.0]})
    while not beating.state().get("moving"):
        time.sleep(0.01)
    beating._hb_stop.set()  # the commander hangs: no more heartbeats
    result = pending.result(10)
    assert result.status == "stopped" and "command link silent" in (result.error or "")
    while beating.state()["moving"]:
        time.sleep(0.01)


@pytest.mark.parametrize(
    "rig", [{"faults": Faults(crash_motor=1, crash_after_move=0.2)}], indirect=True
)
def test_crash_and_recovery_through_the_node(rig: Rig) -> None:
    client = rig.client()
    wait_state(client)
    result = client.move([0.5, 1.0, 0.0, 0.0, 0.0])
    assert result.status == "failed" and "MotorCrashed" in (result.error or "")
    while 1 not in client.state()["crashed"]:
        time.sleep(0.01)
    assert client.recover().ok
    assert client.move([0.5, 1.0, 0.0, 0.0, 0.0]).ok


def test_node_process_killed_loses_liveliness() -> None:
    emu = KatanaEmulator(time_scale=25.0, calibrated=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    robot = f"kill{os.getpid()}"
    with PtyServer(emu) as server:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "hardware.katana.node",
                "--port",
                server.path,
                "--robot",
                robot,
                "--listen",
                endpoint,
                "--no-multicast",
                "--heartbeat-timeout",
                "0",
            ],
            cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        session = zenoh.open(session_config(connect=[endpoint], multicast=False))
        try:
            changes: list[bool] = []
            appeared, vanished = threading.Event(), threading.Event()

            def on_change(alive: bool) -> None:
                changes.append(alive)
                (appeared if alive else vanished).set()

            client = KatanaClient(session, robot, heartbeat=False)
            watch = client.watch_alive(on_change)
            assert appeared.wait(30), "the node never declared its liveliness token"
            assert client.alive()
            assert client.move([0.2, 1.0, 0.0, 0.0, 0.0]).ok  # heartbeat disabled
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
            assert vanished.wait(15), "liveliness not lost after the node was killed"
            assert changes[-1] is False and not client.alive()
            watch.undeclare()
            client.close()
        finally:
            if proc.poll() is None:
                proc.kill()
            session.close()
