"""The vendor's library against the emulator: the byte sequences KNI 4.3.0 sends (its
kmlBase / kmlMotBase / kmlExt calls, as docs/katana.md describes them) replayed on a manual
clock, KNI's TCP transport (one read per reply, the 3-byte error frame, the raw error-text
request) against the emulator's CLI, and, when a KNI build is at hand, KNI itself.

The real-KNI test runs only with KNI_WITNESS=/path/to/client (a small C++ program linking
KNI, called as `client PORT|serial CONFIG MODE`, exit 0 when every check passed) and
KNI_DIR=/path/to/KNI_4.3.0 (for its configfiles300/ and configfiles400/), and over the serial
transport also KNI_SHIM (an LD_PRELOAD library opening $KNI_TTY for KNI's /dev/ttyS9). None
of them is part of this repository; the test is skipped without them."""

from __future__ import annotations

import os
import socket
import struct
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from sim_stubs.katana import Faults, KatanaFirmware, request_frame
from sim_stubs.katana.probe import (
    ManualClock,
    ask,
    encoders,
    flags,
    launch,
    motor,
    refused,
    set_motor,
)

POLL = 0.3  # s: KNI's polling period in the stop search
# 6M180 (configfiles300): SID, search direction, encoder offset, position after, speed after
KNI_MOTORS = {
    1: (+1, 31000, 30000, 30),
    2: (-1, -31000, -30000, 25),
    3: (-1, -31000, -30000, 25),
    4: (+1, 31000, 30000, 25),
    5: (+1, 31000, 30000, 25),
    6: (+1, 31000, 30000, 25),
}
KNI_ORDER = (2, 3, 4, 5, 6, 1)  # KNI's order 0…5


class ParameterWriting(Exception):
    """KNI's ParameterWritingException: a `C` reply with ok = 0."""


class Kni:
    """KNI's calls as the payloads they send, on an in-process firmware and manual clock."""

    def __init__(self, firmware: KatanaFirmware, clock: ManualClock) -> None:
        self.fw, self.clock = firmware, clock
        self.log: list[bytes] = []

    def comm(self, payload: bytes) -> bytes:
        self.log.append(payload)
        return ask(self.fw, payload)

    def send_aps(self, sid: int, flag: int, pos: int) -> None:
        if not self.comm(set_motor(sid, flag, pos, actual=True))[1]:
            raise ParameterWriting("APS")

    def send_tps(self, sid: int, flag: int, pos: int) -> None:
        if not self.comm(set_motor(sid, flag, pos))[1]:
            raise ParameterWriting("TPS")

    def s(self, sid: int, sub: int, b1: int, b2: int, b3: int) -> bytes:
        return self.comm(bytes((ord("S"), sid, sub, b1, b2, b3)))

    def wait_for_motor(self, sid: int, target: int, polls: int = 400) -> None:
        for _ in range(polls):
            if abs(motor(self.fw, sid)[1] - target) < 100:
                return
            self.clock.t += 0.2
        raise AssertionError(f"motor {sid} never reached {target}")

    def search_mech_stop(self, sid: int, speed_after: int) -> list[int]:
        """kmlExt searchMechStop; the velocities it saw."""
        direction = KNI_MOTORS[sid][0]
        self.s(sid, 2, 100, 100, 0)  # PWM limits
        self.s(sid, 1, 15, 2, 100)  # controller parameters
        self.s(sid, 5, 800 >> 8, 800 & 255, 0)  # crash limit
        self.s(sid, 6, 800 >> 8, 800 & 255, 0)  # linear crash limit
        self.s(sid, 4, 1, 0, 0)  # acceleration
        self.s(sid, 3, 25, 25, 0)  # speed limits
        self.send_aps(sid, 8, -31000 * direction)
        self.send_tps(sid, 24, 32000 * direction)
        seen, first, second = [], 100, 100
        for _ in range(1000):
            first = motor(self.fw, sid)[2]
            seen.append(first)
            if first + second == 0:
                break
            second = first
            self.clock.t += POLL
        else:
            raise AssertionError(f"motor {sid} never stopped")
        self.send_aps(sid, 8, 0)
        self.s(sid, 3, speed_after, speed_after, 0)
        return seen

    def calibrate_300(self) -> dict[int, list[int]]:
        """kmlExt calibrate() for type 300."""
        self.clock.t += 0.5
        for sid in range(1, 7):
            self.send_aps(sid, 24, 0)
        seen = {}
        for sid in KNI_ORDER:
            _, offset, after, speed = KNI_MOTORS[sid]
            seen[sid] = self.search_mech_stop(sid, speed)
            self.send_aps(sid, 24, offset)
            self.send_tps(sid, 24, after)
            self.wait_for_motor(sid, after)
        return seen


def kni(**kw) -> Kni:
    clock = ManualClock()
    return Kni(KatanaFirmware(clock=clock, **kw), clock)


def test_type_300_calibration_passes() -> None:
    k = kni()
    seen = k.calibrate_300()
    assert encoders(k.fw) == (30000, -30000, -30000, 30000, 30000, 30000)
    assert all(k.fw.snapshot().calibrated)
    for sid, v in seen.items():  # the search ran at the 25 ticks / 10 ms just set, then stalled
        assert v[1] == 25 * KNI_MOTORS[sid][0] and v[-2:] == [0, 0], (sid, v)
    k.send_tps(1, 24, 20000)  # the calibrated arm moves, at the speed limit KNI left (30)
    k.clock.t += 1.0
    assert motor(k.fw, 1) == (16, 27000, -30)


def test_search_target_beyond_the_encoder_range_is_accepted_when_uncalibrated() -> None:
    k = kni()
    k.send_aps(2, 8, 31000)
    assert k.comm(set_motor(2, 24, -32000)) == b"c\x01\x02"  # ok ≠ 0
    k.clock.t += 1.0
    assert motor(k.fw, 2)[0] == 16
    f = KatanaFirmware(calibrated=True, clock=ManualClock())  # calibrated: out of range
    assert refused(ask(f, set_motor(2, 24, -32000)))


def test_the_stall_at_the_stop_crashes_with_crash_limits_on_and_kni_still_calibrates() -> None:
    k = kni()
    k.comm(b"A\x00\x01")  # crash limits on, as KNI's enableCrashLimits does on a 400
    k.send_aps(3, 8, 31000)
    k.s(3, 3, 25, 25, 0)
    k.send_tps(3, 24, -32000)
    for _ in range(200):
        k.clock.t += POLL
        if motor(k.fw, 3)[0] == 40:
            break
    msf, at_stop, vel = motor(k.fw, 3)
    assert (msf, vel) == (40, 0)  # crashed against the stop, standing still
    k.clock.t += 1.0
    assert motor(k.fw, 3)[1] == at_stop  # it holds still
    assert k.calibrate_300()[3][-2:] == [0, 0]
    assert all(k.fw.snapshot().calibrated)


def test_setting_the_actual_position_alone_does_not_calibrate() -> None:
    k = kni()
    for sid in range(1, 7):
        k.send_aps(sid, 24, 0)  # C, SID+128, 24, 0: the first step of KNI's calibration
    assert encoders(k.fw) == (0,) * 6
    for sid in range(1, 7):
        with pytest.raises(ParameterWriting):
            k.send_tps(sid, 24, 5000)
    k.clock.t += 1.0
    assert encoders(k.fw) == (0,) * 6 and not any(k.fw.snapshot().calibrated)
    # nor does setting it to the calibration value away from the stop
    k.send_aps(2, 24, -31000)
    with pytest.raises(ParameterWriting):
        k.send_tps(2, 24, -30000)


def test_type_400_calibration_passes() -> None:
    k = kni(calibration_time=8.0)
    k.send_tps(0, 4, 32000)
    polls = 0
    while motor(k.fw, 1)[0] == 4:  # KNI polls D 1 back to back
        polls += 1
        k.clock.t += 0.01
        assert polls < 10000
    assert 790 < polls < 810 and all(k.fw.snapshot().calibrated)
    assert flags(k.fw) == (8,) * 6
    k.send_tps(1, 24, 20000)


def test_speed_limit_50_makes_a_10000_tick_move_take_2_s() -> None:
    k = kni(calibrated=True)
    assert k.s(1, 3, 50, 50, 0) == bytes.fromhex("73 01 03 32 32 00")
    assert k.s(1, 243, 0, 0, 0)[3:6] == bytes((50, 50, 0))  # getParameterOrLimit: bytes 3–5
    k.send_tps(1, 24, 20000)
    t0, polls = k.clock.t, 0
    while abs(motor(k.fw, 1)[1] - 20000) >= 100:  # waitForMotor, polling every 200 ms
        k.clock.t += 0.01
        polls += 1
        assert polls < 1000
    assert k.clock.t - t0 == pytest.approx(1.98, abs=0.011)  # 9900 ticks at 50 per 10 ms


def test_crash_and_kni_unblock() -> None:
    k = kni(calibrated=True, faults=Faults(crash_motor=1, crash_after_move=0.3))
    k.send_tps(1, 24, 10000)
    k.clock.t += 0.5
    assert motor(k.fw, 1)[0] == 40  # KNI raises MotorCrashException
    for sid in range(1, 7):  # unBlock: D, then freeze where it is
        k.send_tps(sid, 8, motor(k.fw, sid)[1])
    assert flags(k.fw) == (8,) * 6
    k.send_tps(1, 24, 10000)
    k.wait_for_motor(1, 10000)


def test_ros_driver_calibration_check() -> None:
    """katana_driver: unBlock, crash limits on, then moveMotorByEnc(1, ±100) (motor 2): a
    refusal means "calibration required"."""
    for calibrated in (False, True):
        k = kni(calibrated=calibrated)
        k.comm(b"A\x00\x01")
        here = motor(k.fw, 2)[1]
        try:
            k.send_tps(2, 24, here + 100)
            needed = False
        except ParameterWriting:
            needed = True
        assert needed is not calibrated


def test_ros_driver_trajectory_of_three_h_segments() -> None:
    """katana_driver executeTrajectory: H segments with moreflag 2 (within the first 0.4 s),
    0 (start, more follow), 1 (the last), exactflag 0, the gripper holding its position."""
    k = kni(calibrated=True)
    start = list(encoders(k.fw))
    rows, pos = [], start[:]
    for more in (2, 0, 1):
        row = b""
        for i in range(6):
            step = 0 if i == 5 else 1000 * (-1 if pos[i] > 0 else 1)
            row += struct.pack(">6h", 50, pos[i] + step, pos[i], 64 * step // 50, 0, 0)
            pos[i] += step
        rows.append(b"H" + row + bytes((more, 0)))
    assert k.comm(rows[0]) == b"h\x01\x00"
    k.clock.t += 0.2
    assert encoders(k.fw) == tuple(start)  # buffered
    assert k.comm(rows[1])[1] == 1 and k.comm(rows[2])[1] == 1
    k.clock.t += 0.75  # halfway through the second segment
    assert encoders(k.fw)[0] == start[0] - 1500
    k.clock.t += 1.0
    assert encoders(k.fw) == tuple(pos) and flags(k.fw) == (88,) * 6


# ---- KNI's TCP transport against the CLI -----------------------------------------------

KNI_READ = {ord("B"): 3, ord("T"): 2, ord("X"): 181, ord("C"): 3, ord("D"): 8, ord("S"): 6}


@pytest.fixture
def emulator_tcp() -> Iterator[socket.socket]:
    """`python -m sim_stubs.katana --tcp PORT --refuse-style error` and a connected socket."""
    proc, url = launch("--tcp", "0", "--refuse-style", "error")
    try:
        host, port = url.removeprefix("socket://").split(":")
        with socket.create_connection((host, int(port)), timeout=5.0) as sock:
            yield sock
    finally:
        proc.terminate()
        proc.wait(10)


def kni_comm(sock: socket.socket, payload: bytes) -> bytes | tuple[int, int, int, str]:
    """cplSerial comm over cdlSocket: send the frame, one read() for the reply; on a
    3-byte frame starting with 192, send 00 00 00 C1 raw and read the 57-byte error text."""
    sock.sendall(request_frame(payload))
    reply = sock.recv(KNI_READ[payload[0]] + 2)
    if reply[0] == 192:
        assert len(reply) == 3  # KNI asserts this
        sock.sendall(bytes((0, 0, 0, 0xC1)))
        text = b""
        while len(text) < 57:  # one read suffices on loopback; looped for safety
            text += sock.recv(57 - len(text))
        code = struct.unpack(">b", text[2:3])[0]
        return text[1], code, text[3], text[4:55].split(b"\0")[0].decode()
    return reply[:-2]


def test_kni_tcp_error_frames_and_the_link_goes_on(emulator_tcp: socket.socket) -> None:
    sock = emulator_tcp
    assert kni_comm(sock, b"B") == b"b\x03\x08"
    assert kni_comm(sock, b"Tr\x00\x00\x00") == (ord("T"), -13, 0, "unknown command 0x54")
    assert kni_comm(sock, b"X")[1] == -13  # type: ignore[index]
    assert kni_comm(sock, set_motor(2, 24, 5000)) == (ord("C"), -1, 2, "motor 2 not calibrated")
    assert kni_comm(sock, bytes.fromhex("53 01 03 32 32 00")) == bytes.fromhex("73 01 03 32 32 00")
    assert kni_comm(sock, b"D\x02")[:3] == b"d\x01\x08"  # type: ignore[index]


# ---- KNI itself ------------------------------------------------------------------------

KNI_RUNS = [
    ("ops", "300", ["--calibrated"]),
    ("ops", "300", ["--calibrated", "--corrupt-rate", "0.1", "--seed", "1"]),
    ("crash", "300", ["--calibrated", "--crash-motor", "1", "--crash-after-move", "0.3"]),
    ("refuse", "300", ["--refuse-style", "error"]),
    ("refuse", "300", []),
    ("cal300", "300", ["--time-scale", "4"]),
    ("cal300-crashlimits", "300", ["--time-scale", "4"]),
    ("cal400", "400", ["--time-scale", "4"]),
]


@pytest.mark.slow
@pytest.mark.skipif(
    not (os.environ.get("KNI_WITNESS") and os.environ.get("KNI_DIR")),
    reason="no KNI build given (KNI_WITNESS, KNI_DIR)",
)
@pytest.mark.parametrize("transport", ["tcp", "serial"])
@pytest.mark.parametrize(("mode", "config", "flags"), KNI_RUNS)
def test_real_kni_client(transport: str, mode: str, config: str, flags: list[str]) -> None:
    """KNI over TCP (`client PORT CONFIG MODE`) or over its serial transport on a pty
    (`client serial CONFIG MODE`, KNI's /dev/ttyS9 redirected to $KNI_TTY by the
    LD_PRELOAD library in KNI_SHIM; skipped without one)."""
    shim = os.environ.get("KNI_SHIM")
    if transport == "serial" and not shim:
        pytest.skip("no KNI_SHIM to put KNI's serial port on a pty")
    cfg = Path(os.environ["KNI_DIR"]) / f"configfiles{config}" / "katana6M180.cfg"
    proc, where = launch(*(["--tcp", "0"] if transport == "tcp" else ["--pty"]), *flags)
    try:
        env = dict(os.environ)
        if transport == "serial":
            env.update(KNI_TTY=where, LD_PRELOAD=str(shim))
            port = "serial"
        else:
            port = where.rsplit(":", 1)[1]
        out = subprocess.run(
            [os.environ["KNI_WITNESS"], port, str(cfg), mode],
            capture_output=True,
            text=True,
            env=env,
            timeout=240,
        )
        assert out.returncode == 0, out.stdout
    finally:
        proc.terminate()
        proc.wait(10)
