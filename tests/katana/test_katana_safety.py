"""The safety path on a bad line: the emulator (its own process, on a real pty) corrupts
30 % of its replies and loses 5 %, over many seeds. Moves still reach their targets,
`stop()` still freezes every motor (confirmed by reading back), trajectories still run,
and a stop that cannot be confirmed names the motors."""

from __future__ import annotations

import time

import pytest

from hardware.katana.arm import Katana
from hardware.katana.errors import LinkError, StopUnconfirmed
from hardware.katana.model import default_model

pytestmark = pytest.mark.timeout(120)
MODEL = default_model()
NOISE = ("--corrupt-rate", "0.3", "--drop-rate", "0.05")
SEEDS = range(1, 9)
READ_TIMEOUT = 0.1  # s: the emulator answers at once; a lost reply costs this much
# hand-computed encoder targets (docs/katana.md table; see test_katana_driver.py)
TARGETS = [
    ([0.5, 1.0, 0.3, -0.2, 0.4], (2271, -13336, 1674, 16061, 3349)),
    ([0.0, 0.5, 0.0, 0.0, 0.0], (6346, -5778, -2213, 14431, 6609)),
]
FAR = [2.5, 1.0, 0.0, 0.0, 0.0]


def read_retrying(arm: Katana, deadline: float = 10.0) -> tuple[int, ...]:
    end = time.monotonic() + deadline
    while True:
        try:
            return arm.read_encoders()
        except LinkError:
            if time.monotonic() > end:
                raise


@pytest.mark.parametrize("seed", SEEDS)
def test_moves_succeed_with_30_percent_corrupt_and_5_percent_lost_replies(
    emulator, katana, seed: int
) -> None:
    arm = katana(emulator(*NOISE, "--seed", str(seed)).url, timeout=READ_TIMEOUT)
    for q, want in TARGETS * 2:
        targets = arm.move_joints(q)
        assert tuple(targets.values()) == want
        enc = read_retrying(arm)
        assert max(abs(e - w) for e, w in zip(enc, want, strict=False)) <= MODEL.move_tolerance
    assert arm.transport.stats.retries > 0  # the line really was bad


@pytest.mark.parametrize("seed", SEEDS)
def test_stop_freezes_every_motor_on_a_bad_line(emulator, katana, seed: int) -> None:
    arm = katana(emulator(*NOISE, "--seed", str(seed), time_scale=1.0).url, timeout=READ_TIMEOUT)
    far = arm.model.encoders_from_joints(FAR)[0]
    start = read_retrying(arm)[0]
    arm.move_joints(FAR, wait=False)
    time.sleep(0.3)  # motor 1 is on its way (≈ 13,000 ticks to go at 180 ticks per 10 ms)
    report = arm.stop()
    assert report.rounds >= 1 and len(report.encoders) == 6
    a = read_retrying(arm)
    time.sleep(0.2)
    b = read_retrying(arm)
    assert max(abs(x - y) for x, y in zip(a, b, strict=True)) <= 3, (a, b)  # all still
    assert abs(b[0] - far) > 1000 and abs(b[0] - start) > 100, (start, b[0], far)


@pytest.mark.parametrize("seed", SEEDS[:4])
def test_trajectory_runs_on_a_bad_line(emulator, katana, seed: int) -> None:
    arm = katana(emulator(*NOISE, "--seed", str(seed)).url, timeout=READ_TIMEOUT)
    arm.move_joints([0.0, 1.0, 0.0, 0.0, 0.0])
    points = [[0.2, 1.1, 0.2, -0.1, 0.1], [0.4, 1.2, 0.3, -0.2, 0.2]]
    arm.follow_trajectory([0.8, 1.6], points)
    want = arm.model.encoders_from_joints(points[-1])
    enc = read_retrying(arm)
    assert max(abs(e - w) for e, w in zip(enc, want, strict=False)) <= MODEL.move_tolerance


def test_a_stop_that_cannot_be_confirmed_names_every_motor(emulator, katana) -> None:
    # the arm answers the encoder read and the five targets of the move, then nothing
    arm = katana(emulator("--silence-after", "6", time_scale=1.0).url, timeout=0.05)
    arm.move_joints(FAR, wait=False)
    with pytest.raises(StopUnconfirmed) as info:
        arm.stop(timeout=0.5)
    assert info.value.motors == (1, 2, 3, 4, 5, 6)
    assert "freeze not acknowledged by 1, 2, 3, 4, 5, 6" in str(info.value)


class RunawayMotorArm:
    """A scripted device on a real pty: six motors, of which `runaway` (1-based) keeps
    moving (its encoder advances 50 ticks per read, its flag says 16) whatever it is
    sent; the others hold still and acknowledge everything. Replies are framed with the
    driver's codec (the codec itself is pinned in test_katana_protocol.py)."""

    def __init__(self, runaway: int) -> None:
        import os
        import pty
        import threading
        import tty

        from hardware.katana import protocol as p

        self._os, self._p = os, p
        self.master, self._slave = pty.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self.runaway = runaway
        self.encoders = [1000, -1000, 2000, 3000, 4000, 5000]
        self.freezes: list[int] = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        buf = b""
        while True:
            try:
                buf += self._os.read(self.master, 256)
            except OSError:
                return
            while len(buf) >= 3 and len(buf) >= 5 + buf[2]:
                payload, buf = buf[3 : 3 + buf[2]], buf[5 + buf[2] :]
                self._os.write(self.master, self._p.reply_frame(self._answer(payload)))

    def _answer(self, q: bytes) -> bytes:
        import struct

        if q == b"N\x03\x00":
            e = self.encoders[self.runaway - 1] + 50
            self.encoders[self.runaway - 1] = (e + 30000) % 60000 - 30000  # stays 16-bit
            return b"n" + struct.pack(">6h", *self.encoders)
        if q == b"N\x01\x00":
            flags = [16 if i + 1 == self.runaway else 8 for i in range(6)]
            return b"n" + bytes(flags) + bytes(6)
        if q[:1] == b"C":
            self.freezes.append(q[1])
            return b"c\x01" + q[1:2]
        if q[:1] == b"D":
            return b"d\x01\x08" + struct.pack(">hhb", self.encoders[q[1] - 1], 0, 0)
        return b"z"

    def close(self) -> None:
        self._os.close(self.master)
        self._os.close(self._slave)


def test_stop_names_the_one_motor_it_could_not_confirm() -> None:
    dev = RunawayMotorArm(runaway=3)
    try:
        with Katana.open(dev.path, timeout=0.2) as arm:
            with pytest.raises(StopUnconfirmed) as info:
                arm.stop(timeout=0.3)
        assert info.value.motors == (3,), str(info.value)
        assert "still moving or unread: 3" in str(info.value)
        assert set(dev.freezes) == {1, 2, 3, 4, 5, 6}  # every motor was sent its freeze
        assert dev.freezes.count(3) > 1  # and the runaway one again, round after round
    finally:
        dev.close()
