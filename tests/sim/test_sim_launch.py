"""The simulated robot as the executive starts it (`launch(SimConfig) -> SimRobot`) and as
a person runs it (`python -m sim_stubs.world`): the drivers open its ports, the camera and
the true-state keys answer on real Zenoh (loopback, explicit endpoints, no multicast)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import serial
import zenoh

from hardware.katana.arm import Katana
from hardware.nodekit.zenoh_config import loopback_config
from sim_stubs.world import SimConfig, launch
from sim_stubs.world.config import WorldConfig

from .conftest import SMALL_TEXTURES

ROOT = Path(__file__).resolve().parents[2]


def _get(session: zenoh.Session, key: str, payload: bytes | str = b"", timeout: float = 15.0):
    replies = list(session.get(key, payload=payload, timeout=timeout))
    assert len(replies) == 1, f"{len(replies)} replies from {key}"
    return replies[0]


def _check_world_payload(state: dict) -> None:
    """The docs/interfaces.md payload of robot/<NAME>/sim/world."""
    assert isinstance(state["stamp"], float) and abs(state["stamp"] - time.time()) < 60
    assert set(state["base"]) == {"x", "y", "theta"}
    assert all(isinstance(v, float) for v in state["base"].values())
    (obj,) = state["objects"]
    assert set(obj) == {"name", "position", "orientation", "held"}
    assert isinstance(obj["name"], str) and isinstance(obj["held"], bool)
    assert len(obj["position"]) == 3 and len(obj["orientation"]) == 4
    assert abs(np.linalg.norm(obj["orientation"]) - 1.0) < 1e-6
    assert len(state["table"]["center"]) == 3 and len(state["table"]["size"]) == 2


@pytest.fixture
def sim_robot():
    config = SimConfig(object="cylinder", seed=2, robot="simtest", ports="tcp", time_scale=5.0,
                       katana_calibrated=True, world=WorldConfig(texture_size=SMALL_TEXTURES))
    robot = launch(config)
    session = zenoh.open(loopback_config(connect=(robot.endpoint,)))
    yield robot, session
    session.close()
    robot.close()


def test_launch_serves_the_drivers_the_camera_and_the_true_state(sim_robot, tmp_path):
    robot, session = sim_robot
    assert robot.katana_port.startswith("socket://127.0.0.1:")
    assert robot.base_port.startswith("socket://127.0.0.1:")
    with Katana.open(robot.katana_port) as arm:
        assert arm.info().identification
        q = np.array([0.5, 1.2, -1.0, 0.3, 0.2])
        arm.move_joints(q, timeout=30.0)
        end = time.monotonic() + 20.0
        while True:  # the physics thread follows the arm
            state = json.loads(_get(session, "robot/simtest/sim/world").ok.payload.to_bytes())
            if np.allclose(state["arm"]["joints"], arm.read_joints(), atol=2e-3):
                break
            assert time.monotonic() < end, "the world did not follow the arm"
            time.sleep(0.05)
    _check_world_payload(state)
    assert state["objects"][0]["name"] == "cylinder" and state["physics"]["error"] is None
    assert state["table"] == {"center": [1.0, 0.0, 0.4], "size": [0.6, 0.8]}

    with serial.serial_for_url(robot.base_port, timeout=2.0) as base:
        base.write(bytes.fromhex("FAFB03000000"))  # ARCOS SYNC0: the base echoes it
        assert base.read(6) == bytes.fromhex("FAFB03000000")

    alive = list(session.liveliness().get("robot/simtest/camera/alive", timeout=5.0))
    assert [r.ok is not None for r in alive] == [True]
    reply = _get(session, "robot/simtest/camera/capture", json.dumps({"id": "c1"})).ok
    assert str(reply.encoding) == "image/png"
    meta = json.loads(reply.attachment.to_bytes())
    image = cv2.imdecode(np.frombuffer(reply.payload.to_bytes(), np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (meta["height"], meta["width"], 3) == (480, 640, 3)
    assert {"stamp", "fx", "fy", "cx", "cy"} <= set(meta) and meta["id"] == "c1"

    bad = _get(session, "robot/simtest/camera/capture", json.dumps({"id": 7}))
    assert bad.err is not None and "id" in json.loads(bad.err.payload.to_bytes())["error"]

    request = {"width": 160, "height": 120, "focus": "object"}
    reply = _get(session, "robot/simtest/sim/picture", json.dumps(request)).ok
    small = cv2.imdecode(np.frombuffer(reply.payload.to_bytes(), np.uint8), cv2.IMREAD_COLOR)
    assert small.shape == (120, 160, 3) and len(json.loads(reply.attachment.to_bytes())["eye"]) == 3
    bad = _get(session, "robot/simtest/sim/picture", json.dumps({"eye": [1, 2]}))
    assert bad.err is not None and "eye" in json.loads(bad.err.payload.to_bytes())["error"]

    png = robot.picture(tmp_path / "world.png", size=(320, 240))
    assert (tmp_path / "world.png").read_bytes() == png
    assert cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).shape == (240, 320, 3)
    x, y, _ = state["objects"][0]["position"]
    assert robot.placement_error((x + 0.03, y + 0.04)) == pytest.approx(0.05, abs=2e-3)


def test_bad_configurations_are_named():
    for config, word in ((SimConfig(object="anvil"), "anvil"), (SimConfig(robot="a/b"), "robot"),
                         (SimConfig(time_scale=0.0), "time scale"),
                         (SimConfig(ports="usb"), "ports")):
        with pytest.raises(ValueError, match=word):
            launch(config)


def test_the_standalone_world_prints_its_endpoint_and_answers():
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen([sys.executable, "-m", "sim_stubs.world", "--robot", "solo",
                             "--seed", "1", "--time-scale", "4"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        endpoint = proc.stdout.readline().strip()  # type: ignore[union-attr]
        assert endpoint.startswith("tcp/127.0.0.1:"), proc.stderr.read()  # type: ignore[union-attr]
        assert proc.stdout.readline().startswith("katana /dev/")  # type: ignore[union-attr]
        with zenoh.open(loopback_config(connect=(endpoint,))) as session:
            state = json.loads(_get(session, "robot/solo/sim/world").ok.payload.to_bytes())
        _check_world_payload(state)
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0


def test_the_standalone_world_rejects_a_bad_name_in_one_line():
    proc = subprocess.run([sys.executable, "-m", "sim_stubs.world", "--robot", "no/slash"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "robot" in proc.stderr
