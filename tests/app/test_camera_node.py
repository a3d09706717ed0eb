"""The real wrist-camera node over OpenCV VideoCapture (an image sequence stands in for
the device) and its client, on real Zenoh sessions: PNG payload with the intrinsics in
the attachment, a size that contradicts the calibration refused, a lost device named."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import zenoh

from app.harness import free_endpoint, wait_until
from hardware.camera.client import CameraClient, CaptureError, decode_reply
from hardware.camera.keys import Intrinsics
from hardware.camera.node import CameraError, CameraNode, VideoSource, load_intrinsics
from hardware.nodekit.zenoh_config import loopback_config


@pytest.fixture
def frames(tmp_path):
    for i in range(3):
        img = np.zeros((48, 64, 3), np.uint8)
        img[:, :, 1] = 40 * (i + 1)
        cv2.imwrite(str(tmp_path / f"f_{i:03d}.png"), img)
    return str(tmp_path / "f_%03d.png")


@pytest.fixture
def sessions():
    ep = free_endpoint()
    a = zenoh.open(loopback_config(listen=(ep,)))
    b = zenoh.open(loopback_config(connect=(ep,)))
    yield a, b
    b.close()
    a.close()


def _serve(sessions, source, intr):
    node = CameraNode(source, intr, sessions[0], "cam1")
    node.start()
    client = CameraClient(sessions[1], "cam1")
    wait_until(lambda: client.present(0.5), 10.0, "camera node seen by the client")
    return node, client


def test_capture_round_trip(frames, sessions):
    intr = Intrinsics(64, 48, 60.0, 60.0, 31.5, 23.5)
    node, client = _serve(sessions, VideoSource(frames), intr)
    try:
        shots = [client.capture(5.0) for _ in range(4)]  # the sequence rewinds at its end
        assert [int(s.image[0, 0, 1]) for s in shots] == [40, 80, 120, 40]
        assert shots[0].intrinsics == intr and shots[0].image.shape == (48, 64, 3)
    finally:
        node.close()


def test_wrong_size_is_refused(frames, sessions):
    node, client = _serve(sessions, VideoSource(frames), Intrinsics(640, 480, 1, 1, 1, 1))
    try:
        with pytest.raises(CaptureError, match="calibration"):
            client.capture(5.0)
    finally:
        node.close()


def test_bad_sources_and_files(tmp_path):
    with pytest.raises(CameraError, match="cannot open"):
        VideoSource(str(tmp_path / "missing_%03d.png"))
    (tmp_path / "cam.json").write_text(json.dumps({"width": 64, "height": -1}))
    with pytest.raises(ValueError, match="height"):
        load_intrinsics(str(tmp_path / "cam.json"))
    with pytest.raises(CaptureError, match="attachment"):
        decode_reply(b"x", None)
    with pytest.raises(CaptureError, match="PNG"):
        decode_reply(b"not png", json.dumps({"stamp": 0, "width": 8, "height": 8, "fx": 1,
                                             "fy": 1, "cx": 0, "cy": 0}).encode())
