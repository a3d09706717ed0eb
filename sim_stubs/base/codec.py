"""Framing of ARCOS packets on the emulator's side: building the robot's packets and
cutting the client's byte stream into packets (bad checksums and oversize counts are
dropped; the reader re-synchronises on the next header)."""

from __future__ import annotations

import struct
from dataclasses import dataclass

from .checksum import arcos_checksum
from .constants import ARG_NEG, ARG_POS, ARG_STR, HEADER, MAX_COUNT


def packet(pid: int, data: bytes = b"") -> bytes:
    """A framed packet: header, count, ID, data, checksum (high byte first)."""
    body = bytes([pid]) + data
    if len(body) + 2 > MAX_COUNT:
        raise ValueError(f"packet of {len(body) + 2} counted bytes is too long")
    return HEADER + bytes([len(body) + 2]) + body + struct.pack(">H", arcos_checksum(body))


@dataclass(frozen=True)
class Command:
    """A decoded client command: `arg` is the integer argument (signed), `text` the
    string argument, both None when absent."""

    cmd: int
    arg: int | None = None
    text: bytes | None = None


def decode_command(pid: int, data: bytes) -> Command:
    if len(data) >= 3 and data[0] in (ARG_POS, ARG_NEG):
        magnitude = int.from_bytes(data[1:3], "little")
        return Command(pid, magnitude if data[0] == ARG_POS else -magnitude)
    if len(data) >= 2 and data[0] == ARG_STR:
        return Command(pid, None, bytes(data[2 : 2 + data[1]]))
    return Command(pid)


class Deframer:
    """Incremental parser: `feed(bytes)` returns the complete valid packets as
    (id, data) pairs; counters say what was dropped."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.bad_checksums = 0
        self.oversize = 0

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        buf = self._buf
        buf += data
        out: list[tuple[int, bytes]] = []
        while True:
            start = buf.find(HEADER)
            if start < 0:
                del buf[: max(len(buf) - 1, 0)]  # keep a trailing 0xFA
                return out
            del buf[:start]
            if len(buf) < 3:
                return out
            count = buf[2]
            if count < 3 or count > MAX_COUNT:
                self.oversize += count > MAX_COUNT
                del buf[:2]
                continue
            if len(buf) < 3 + count:
                return out
            body = bytes(buf[3 : 1 + count])
            want = int.from_bytes(buf[1 + count : 3 + count], "big")
            if arcos_checksum(body) != want:
                self.bad_checksums += 1
                del buf[:2]  # the next header may lie inside this frame
                continue
            del buf[: 3 + count]
            out.append((body[0], body[1:]))
