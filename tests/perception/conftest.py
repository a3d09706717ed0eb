"""Shared renders for the perception tests: small images and few views keep them fast."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from perception.geometry import CameraIntrinsics  # noqa: E402
from sim_stubs.camera import OrbitCapture, capture_orbit  # noqa: E402

FAST_CAMERA = CameraIntrinsics.default(640, 480, np.radians(50.0))
"""The robot's camera; the tests keep to 24 views (the benchmark flies 36)."""


@pytest.fixture(scope="session")
def box_orbit() -> OrbitCapture:
    """24 views on one ring (15° apart) of the paper's box, arm-pose errors of 1 mm / 0.2°."""
    return capture_orbit("box", 24, 1, 0.25, FAST_CAMERA, 0.001, np.radians(0.2), seed=1,
                         texture_size=1024)


@pytest.fixture(scope="session")
def container_orbit() -> OrbitCapture:
    """24 views on one ring of the 90 mm container, arm-pose errors of 1 mm / 0.2°."""
    return capture_orbit("container", 24, 1, 0.22, FAST_CAMERA, 0.001, np.radians(0.2),
                         seed=2, texture_size=1024)


@pytest.fixture(scope="session")
def big_box_orbit() -> OrbitCapture:
    """24 views on one ring of the 80 × 60 × 45 mm box (large faces meeting the table)."""
    return capture_orbit("big_box", 24, 1, 0.25, FAST_CAMERA, 0.001, np.radians(0.2),
                         seed=4, texture_size=1024)
