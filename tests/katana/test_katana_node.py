"""The arm's Zenoh node over real sessions on loopback (multicast scouting off, explicit
tcp/127.0.0.1 endpoints on free ports) with the real driver on the emulator's pty:
commands, the state stream during a long move, busy, stop, crash and recovery,
calibration and trajectories, liveliness lost when the node process is killed, and the
node's command line (--zenoh-config, the loopback-only default, one-line errors)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from hardware.katana.client import KatanaClient
from hardware.nodekit.zenoh_config import loopback_config

pytestmark = pytest.mark.timeout(90)
ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
Q = [0.5, 1.0, 0.3, -0.2, 0.4]
Q_ENCODERS = [2271, -13336, 1674, 16061, 3349]  # by hand (test_katana_driver.py)


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def first_state(client: KatanaClient) -> dict:
    state = client.state(timeout=10.0)
    assert state is not None, "no state message within 10 s"
    return state


def test_move_command_and_state_stream(node_rig, until) -> None:
    rig = node_rig()
    events: list[dict] = []
    sub = rig.session.declare_subscriber(
        rig.keys.event, lambda s: events.append(json.loads(s.payload.to_bytes()))
    )
    client = rig.client()
    state = first_state(client)
    assert len(state["joints"]) == 5 and len(state["encoders"]) == 6
    assert state["error"] is None and state["device"] == "ok"
    assert set(state["gripper"]) == {"encoder", "open_fraction"}
    result = client.move(Q)
    assert result.ok and result.code is None, result
    until(
        lambda: (
            max(abs(e - w) for e, w in zip(client.state()["encoders"], Q_ENCODERS, strict=False))
            <= 100
        ),
        5,
        "the state shows the hand-computed encoders",
    )
    assert client.gripper(close=True).ok
    assert client.info()["model"] and client.info()["firmware"]
    seqs = []
    for _ in range(3):
        before = client.state()["seq"]
        until(lambda b=before: client.state()["seq"] != b, 5, "a new state")
        seqs.append(client.state()["seq"])
    assert seqs == sorted(seqs) and len(set(seqs)) == 3
    until(
        lambda: any(e["id"] == result.id and e["status"] == "succeeded" for e in events),
        5,
        "the move's event",
    )
    sub.undeclare()


def test_calibrate_trajectory_motors_through_the_node(node_rig, until) -> None:
    rig = node_rig(calibrated=False)
    client = rig.client()
    first_state(client)
    refused = client.move([0.0, 1.0, 0.0, 0.0, 0.0])
    assert refused.status == "failed" and refused.code == "not_calibrated", refused
    assert client.calibrate(timeout=60).ok
    assert client.move([0.0, 1.0, 0.0, 0.0, 0.0]).ok
    result = client.trajectory([0.5, 1.0], [[0.1, 1.1, 0.1, 0.0, 0.0], [0.2, 1.0, 0.0, 0.1, 0.0]])
    assert result.ok, result
    assert result.joints is not None and abs(result.joints[3] - 0.1) < 0.0125
    bad = client.trajectory([1.0, 0.5], [[0.1, 1.1, 0.1, 0.0, 0.0], [0.2, 1.0, 0.0, 0.1, 0.0]])
    assert bad.status == "rejected" and bad.code == "bad_request" and "times" in (bad.error or "")
    assert client.motors(on=False).ok and client.motors(on=True).ok


def test_long_move_does_not_block_the_state_stream(node_rig) -> None:
    rig = node_rig(time_scale=3.0)
    client = rig.client()
    first_state(client)
    seen: list[dict] = []
    sub = rig.session.declare_subscriber(
        rig.keys.state, lambda s: seen.append(json.loads(s.payload.to_bytes()))
    )
    pending = client.send_async("move", {"joints": [1.5, 1.0, 0.0, 0.0, 0.0]})
    deadline = time.monotonic() + 10
    while not any(s.get("moving") for s in seen) and time.monotonic() < deadline:
        time.sleep(0.01)
    busy = client.move([0.0, 1.0, 0.0, 0.0, 0.0])
    assert busy.status == "rejected" and busy.code == "busy" and pending.id in (busy.error or "")
    result = pending.result(30)
    assert result.ok, result
    sub.undeclare()
    moving = [s for s in seen if s.get("moving")]
    assert len(moving) >= 3
    assert len({round(s["joints"][0], 3) for s in moving}) >= 3  # the stream shows the motion
    assert all(s["active"] and s["active"]["id"] == pending.id for s in moving)


def test_stop_aborts_a_move(node_rig, until) -> None:
    rig = node_rig(time_scale=2.0)
    client = rig.client()
    first_state(client)
    pending = client.send_async("move", {"joints": [2.0, 1.0, 0.0, 0.0, 0.0]})
    until(lambda: client.state().get("moving"), 10, "the move starts")
    stop = client.stop()
    assert stop.ok, stop
    result = pending.result(10)
    assert result.status == "stopped" and result.code == "stopped"
    assert "stop requested" in (result.error or "")
    until(lambda: not client.state().get("moving"), 5, "the arm stands still")


def test_crash_and_recovery_through_the_node(node_rig, until) -> None:
    rig = node_rig("--crash-motor", "1", "--crash-after-move", "0.2")
    client = rig.client()
    first_state(client)
    result = client.move([0.5, 1.0, 0.0, 0.0, 0.0])
    assert result.status == "failed" and result.code == "crashed", result
    until(lambda: 1 in client.state()["crashed"], 5, "the state names the crashed motor")
    assert client.recover().ok
    assert client.move([0.5, 1.0, 0.0, 0.0, 0.0]).ok


def node_process(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "hardware.katana.node", *args],
        cwd=ROOT,
        env=ENV,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_serving(proc: subprocess.Popen[str], deadline: float = 30.0) -> str:
    """The node's 'serving' line on stderr (fails after `deadline` s)."""
    import select

    end = time.monotonic() + deadline
    while time.monotonic() < end:
        ready, _, _ = select.select([proc.stderr], [], [], 0.5)
        if ready:
            line = proc.stderr.readline()  # type: ignore[union-attr]
            if "serving" in line:
                return line
            if not line and proc.poll() is not None:
                break
    raise AssertionError(f"node did not start (exit {proc.poll()})")


def test_node_process_killed_loses_liveliness(emulator) -> None:
    emu = emulator()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    robot = f"kill{os.getpid()}"
    proc = node_process(
        "--port", emu.url, "--robot", robot, "--listen", endpoint, "--heartbeat-timeout", "0"
    )
    session = zenoh.open(loopback_config(connect=[endpoint]))
    try:
        wait_serving(proc)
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


def test_node_serves_through_a_zenoh_config_file(emulator, tmp_path: Path) -> None:
    emu = emulator()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = tmp_path / "arm.json5"
    cfg.write_text(
        "{ // Zenoh's own format\n"
        f'  mode: "peer", listen: {{ endpoints: ["{endpoint}"] }},\n'
        "  scouting: { multicast: { enabled: false }, gossip: { enabled: false } },\n}\n"
    )
    robot = f"cfg{os.getpid()}"
    proc = node_process("--port", emu.url, "--robot", robot, "--zenoh-config", str(cfg))
    session = zenoh.open(loopback_config(connect=[endpoint]))
    try:
        wait_serving(proc)
        client = KatanaClient(session, robot, heartbeat=False)
        deadline = time.monotonic() + 20
        info = None
        while info is None and time.monotonic() < deadline:
            info = client.info(timeout=1.0)
        assert info is not None and info["model"], "no info through the configured endpoint"
        client.close()
    finally:
        proc.terminate()
        proc.wait(10)
        session.close()


@pytest.mark.parametrize(
    "args, names",
    [
        (["--port", "foo://x", "--robot", "r"], "protocol 'foo' not known"),
        (["--port", "/dev/null", "--robot", "r", "--read-timeout", "-1"], "--read-timeout"),
        (["--port", "/dev/null", "--robot", "r", "--rate", "nan"], "--rate"),
        (["--port", "/dev/null", "--robot", "a/b"], "robot name"),
        (["--port", "/dev/null", "--robot", "r", "--listen", "127.0.0.1:1"], "tcp/HOST:PORT"),
        (
            ["--port", "/dev/null", "--robot", "r", "--zenoh-config", "/nonexistent.json5"],
            "does not exist",
        ),
    ],
)
def test_node_bad_arguments_exit_2_with_one_line(args: list[str], names: str) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "hardware.katana.node", *args],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2, out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and names in lines[0] and "Traceback" not in out.stderr


def test_node_exits_1_when_the_arm_does_not_answer(emulator) -> None:
    emu = emulator("--silence-after", "0")
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "hardware.katana.node",
            "--port",
            emu.url,
            "--robot",
            "r",
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
            "--read-timeout",
            "0.05",
        ],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 1 and "the arm does not answer" in out.stderr.strip()
    assert len(out.stderr.strip().splitlines()) == 1
