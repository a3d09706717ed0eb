"""The driver's ARCOS codec, byte-exact against the protocol's worked examples, and the
reader's handling of corrupt input (docs/base.md)."""

from __future__ import annotations

import struct

import pytest

from hardware.base import codec
from hardware.base.codec import Cmd, PacketReader


@pytest.mark.parametrize(
    ("packet", "wire"),
    [
        (codec.frame(Cmd.SYNC0), "FA FB 03 00 00 00"),
        (codec.frame(Cmd.OPEN), "FA FB 03 01 00 01"),
        (codec.command(Cmd.ENABLE, 1), "FA FB 06 04 3B 01 00 05 3B"),
        (codec.command(Cmd.VEL, 200), "FA FB 06 0B 3B C8 00 D3 3B"),
    ],
)
def test_worked_examples_byte_exact(packet: bytes, wire: str) -> None:
    assert packet == bytes.fromhex(wire)


def test_negative_and_string_arguments() -> None:
    neg = codec.command(Cmd.VEL, -200)
    assert neg[:7] == bytes.fromhex("FA FB 06 0B 1B C8 00")
    body = neg[3:-2]
    assert neg[-2:] == codec.checksum(body).to_bytes(2, "big")
    # by hand: 0x0B1B + 0xC800 = 0xD31B, odd byte none
    assert codec.checksum(body) == 0xD31B
    s = codec.string_command(0x2E, b"abc")
    assert s[3:8] == bytes([0x2E, 0x2B, 3]) + b"ab"
    assert s[2] == len(s) - 3


def test_checksum_odd_byte_is_xored() -> None:
    assert codec.checksum(bytes([0x12, 0x34, 0x56])) == 0x1234 ^ 0x56
    assert codec.checksum(bytes([0xFF, 0xFF, 0x00, 0x02])) == 0x0001  # wraps at 16 bits


def test_argument_out_of_16_bits_is_refused() -> None:
    with pytest.raises(ValueError, match="16 bits"):
        codec.command(Cmd.MOVE, 70000)


def _sip(x: int = 100, y: int = 200, th: int = 1024, stall: int = 0) -> bytes:
    data = struct.pack("<HHhhhBHhHB", x, y, th, 100, 120, 125, stall, th, 1, 0)
    data += bytes([0]) + bytes(5) + struct.pack("<HBhH", 125, 0, 123, 0)
    return codec.frame(0x33, data)


def test_reader_drops_bad_checksum_and_resyncs_on_garbage() -> None:
    good = _sip()
    bad = good[:-1] + bytes([good[-1] ^ 1])
    r = PacketReader()
    got = r.feed(b"\x00\x17garbage\xfa" + bad + b"\xfa\xfb\xff" + good)
    assert [pid for pid, _ in got] == [0x33]
    assert r.stats.bad_checksums == 1
    assert r.stats.garbage_bytes > 0


def test_reader_drops_counts_over_204_and_handles_split_input() -> None:
    r = PacketReader()
    assert r.feed(b"\xfa\xfb\xcd" + bytes(205)) == []
    packets = []
    for b in _sip() + codec.frame(Cmd.SYNC0):
        packets += r.feed(bytes([b]))
    assert [pid for pid, _ in packets] == [0x33, 0]


def test_every_single_byte_corruption_is_rejected() -> None:
    """The well-known trap: a checksum test that accepts corrupt packets. Flip each
    byte after the count in turn: no corrupted frame may come out as a packet."""
    good = _sip()
    for i in range(3, len(good)):
        for flip in (0x01, 0x80, 0xFF):
            bad = bytearray(good)
            bad[i] ^= flip
            out = PacketReader().feed(bytes(bad))
            assert out == [], (i, flip)


def test_sip_fields_and_wrap() -> None:
    [(pid, data)] = PacketReader().feed(_sip(x=0x7FFF, y=5, th=-2048, stall=0x0101))
    sip = codec.parse_sip(pid, data)
    assert (sip.xpos, sip.ypos, sip.thpos) == (0x7FFF, 5, -2048)
    assert sip.moving and sip.motors_enabled and sip.left_stalled and sip.right_stalled
    assert sip.theta == pytest.approx(-3.141592653589793)
    assert sip.voltage == pytest.approx(12.5)
    assert sip.rot_vel == 123


def test_short_sip_named() -> None:
    with pytest.raises(ValueError, match="packet ends"):
        codec.parse_sip(0x32, bytes(10))


def test_identity_and_config() -> None:
    ident = codec.parse_identity(b"MobileSim\0Pioneer\0p3dx\0")
    assert (ident.name, ident.robot_class, ident.subclass) == ("MobileSim", "Pioneer", "p3dx")
    with pytest.raises(ValueError, match="subclass"):
        codec.parse_identity(b"only-one")
