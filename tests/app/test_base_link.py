"""The daemon's base pose (app.robot_io.BaseLink): odometry into the EKF, lost messages
and pose measurements, on a real loopback Zenoh session."""

from __future__ import annotations

import math

import numpy as np
import pytest
import zenoh

from app.harness import free_endpoint
from app.robot_io import BaseLink
from hardware.nodekit.zenoh_config import loopback_config


@pytest.fixture
def link():
    session = zenoh.open(loopback_config(listen=(free_endpoint(),)))
    base = BaseLink(session, "linktest", (1.0, 2.0, 0.0))
    yield base
    base.close()
    session.close()


def _odom(seq: int, x: float, y: float, theta: float, delta=(0.0, 0.0, 0.0)) -> dict:
    return {"seq": seq, "x": x, "y": y, "theta": theta, "delta": list(delta)}


def test_a_lost_odometry_message_loses_no_motion(link):
    link._on_odom(_odom(1, 0.0, 0.0, 0.0))
    link._on_odom(_odom(2, 0.1, 0.0, 0.0, (0.1, 0.0, 0.0)))
    # seq 3 (0.2 m and a quarter turn) never arrives; 4 carries only its own increment
    link._on_odom(_odom(4, 0.2, 0.1, math.pi / 2, (0.0, 0.1, 0.0)))
    link.pump()
    (x, y, th), _ = link.pose()
    assert (x, y, th) == pytest.approx((1.2, 2.1, math.pi / 2))
    assert link.lost == 1


def test_a_pose_measurement_moves_the_estimate_and_a_wild_one_is_refused(link):
    link._on_odom(_odom(1, 0.0, 0.0, 0.0))
    link._on_odom(_odom(2, 1.0, 0.0, 0.0, (1.0, 0.0, 0.0)))
    link.pump()
    (x0, y0, _), cov = link.pose()
    assert link.ekf.update_pose((x0 + 0.01, y0, 0.0), np.eye(3) * 1e-4, gate=16.27)
    (x1, _, _), _ = link.pose()
    assert x0 < x1 < x0 + 0.01
    assert not link.ekf.update_pose((x1 + 1.0, y0, 0.0), np.eye(3) * 1e-6, gate=16.27)
