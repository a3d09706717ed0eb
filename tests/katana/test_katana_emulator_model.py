"""The emulator's encoder model and spline evaluation against numbers worked out by hand
from the protocol description (docs/katana.md): KNI angles of known encoder values, the
mechanical stops derived from the angle ranges, the ROS shift, and polynomial segment
positions (the 1/64, 1/1024, 1/32768 scaling) as the firmware executes them."""

from __future__ import annotations

import math
import struct

import pytest

from sim_stubs.katana import KATANA_6M180, KatanaFirmware
from sim_stubs.katana.probe import ManualClock, ask, encoders
from sim_stubs.katana.spline import Segment

DEG = math.pi / 180


def test_mechanical_stops_follow_from_the_angle_ranges() -> None:
    # encoder offset − direction · trunc(ticks · range / 360°), e.g. motor 1:
    # 31000 − trunc(51200 · 346.7 / 360) = 31000 − 49308 = −18308
    stops = [(j.encoder_min, j.encoder_max) for j in KATANA_6M180.joints]
    assert stops[:5] == [
        (-18308, 31000),
        (-31000, 6726),  # −31000 − trunc(94976 · −143 / 360) = −31000 + 37726
        (-31000, 25533),  # direction −1: −31000 + trunc(81408 · 250 / 360)
        (-2137, 31000),
        (-17924, 31000),
    ]


@pytest.mark.parametrize(
    ("motor", "enc", "degrees"),
    [
        (0, 31000, 6.65),  # at the calibration stop: the angle offset
        (0, 30000, 6.65 + 1000 * 360 / 51200),  # 13.68125°
        (1, -30000, 124.25 - 1000 * 360 / 94976),  # 120.459568…°
        (2, -30000, 52.7 + 1000 * 360 / 81408),  # direction −1: 57.122174…°
        (3, -2137, 63.5 + 33137 * 360 / 51200),  # the other stop: 296.496…°
        (5, 31000, -123.2),
    ],
)
def test_kni_angle_of_encoder_values(motor: int, enc: int, degrees: float) -> None:
    j = KATANA_6M180.joints[motor]
    assert j.kni_angle(enc) == pytest.approx(degrees * DEG, abs=1e-12)
    assert j.encoder(degrees * DEG) == pytest.approx(enc, abs=1e-7)


def test_ros_angles_at_the_calibration_stops_are_the_urdf_limits() -> None:
    # KNI − π for motors 1, 3, 4, 5: 6.65° − π = −3.0255, 52.7° − π = −2.2218, …
    at_stop = [j.ros_angle(j.encoder_offset) for j in KATANA_6M180.joints[:5]]
    assert at_stop == pytest.approx([-3.0255, 2.1686, -2.2218, -2.0333, -2.9932], abs=1e-4)


def test_joint_angles_of_the_parked_arm() -> None:
    f = KatanaFirmware(calibrated=True, clock=ManualClock())
    assert f.motor_encoders() == (30000, -30000, -30000, 30000, 30000, 30000)
    expected = [13.68125, 124.25 - 360000 / 94976, 52.7 + 360000 / 81408, 70.53125, 15.53125]
    expected.append(-123.2 + 7.03125)
    assert f.joint_angles() == pytest.approx([d * DEG for d in expected], abs=1e-12)
    ros = f.snapshot().joints
    assert ros[0] == pytest.approx(13.68125 * DEG - math.pi, abs=1e-12)
    assert ros[1] == pytest.approx(expected[1] * DEG, abs=1e-12)  # no shift on motor 2


def test_segment_scaling() -> None:
    seg = Segment(2050, 10, 1000, 640, -512, 32768)
    # 1000 + 640·10/64 − 512·10²/1024 + 32768·10³/32768 = 1000 + 100 − 50 + 1000
    assert seg.position(10) == 2050
    # 640/64 − 2·512·10/1024 + 3·32768·10²/32768 = 10 − 10 + 300 ticks per 10 ms
    assert seg.velocity(10) == 300


def test_firmware_runs_a_g_segment_with_that_scaling() -> None:
    clock = ManualClock()
    f = KatanaFirmware(calibrated=True, clock=clock)
    # motor 4 from 20000 (a C move first), then p1 = 640, p2 = −64, p3 = 16 over 100 ticks
    ask(f, b"C\x04\x18" + struct.pack(">h", 20000))
    clock.t = 1.0
    assert encoders(f)[3] == 20000
    g = b"G\x04" + struct.pack(">6h", 20863, 100, 20000, 640, -64, 16)
    assert ask(f, g) == b"g\x01"
    assert ask(f, b"\xc7\x01\x01") == b"\xe7\x01"
    clock.t += 0.5  # u = 50: 20000 + 500 − 64·2500/1024 + 16·125000/32768 = 20404.785
    assert encoders(f)[3] == 20405
    clock.t += 0.5  # u = 100: 20000 + 1000 − 625 + 488.28 = 20863.28, then the target
    assert encoders(f)[3] == 20863
    assert ask(f, b"D\x04")[2] == 88  # polynomial move finished
