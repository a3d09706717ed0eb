"""The emulator's side of the Katana serial framing: CRC-16/ARC, request frames in, reply
frames out, the 3-byte error frame and the error text (docs/katana.md, "Emulator").

Request frame: ``01 18 N payload[N] CRC_hi CRC_lo``; the error-text request ``00 00 00 C1``
may also come raw (KNI sends it without header or CRC). Reply frame: ``payload CRC_hi
CRC_lo``. The CRC covers the payload only."""

from __future__ import annotations

import struct

from .constants import (
    ADDRESS,
    ERROR_FLAG,
    ERROR_TEXT_CHARS,
    ERROR_TEXT_FLAG,
    ERROR_TEXT_REQUEST,
    START,
)

PARTIAL_FRAME_TIMEOUT = 0.05  # s (real) before a half-received frame is discarded


def crc16_arc(data: bytes) -> int:
    """CRC-16/ARC: reflected polynomial 0xA001, initial value 0, no final xor, computed bit
    by bit. crc16_arc(b"123456789") == 0xBB3D."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0xA001 if crc & 1 else 0)
    return crc


def reply_frame(payload: bytes) -> bytes:
    """A reply as it goes on the wire: the payload, then its CRC, high byte first."""
    return bytes(payload) + struct.pack(">H", crc16_arc(payload))


def request_frame(payload: bytes) -> bytes:
    """A request as a client puts it on the wire (for tests and tools)."""
    if not 0 < len(payload) < 256:
        raise ValueError(f"payload length {len(payload)} outside 1…255")
    return bytes((START, ADDRESS, len(payload))) + reply_frame(payload)


def error_frame() -> bytes:
    """The firmware's answer to a refused or unknown command: 192 and its CRC (3 bytes)."""
    return reply_frame(bytes((ERROR_FLAG,)))


def error_text(command: int, code: int, axis: int, text: str) -> bytes:
    """The reply payload of the error-text request: 193, the refused command, the signed
    error code, the axis (0: none) and 51 bytes of NUL-padded ASCII."""
    raw = text.encode("ascii", "replace")[:ERROR_TEXT_CHARS].ljust(ERROR_TEXT_CHARS, b"\0")
    return bytes((ERROR_TEXT_FLAG, command & 0xFF)) + struct.pack(">bB", code, axis) + raw


class FrameParser:
    """Splits a byte stream into request payloads. Skips garbage, drops a frame with a
    wrong CRC (resynchronising on the next start byte) and a half frame left longer than
    `PARTIAL_FRAME_TIMEOUT`; `bad` counts what was dropped."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._since = 0.0
        self.bad = 0

    def feed(self, data: bytes, now: float) -> list[bytes]:
        """Add `data` received at real time `now` (s); the complete requests in order."""
        if data:
            self._since = now
        elif self._buf and now - self._since > PARTIAL_FRAME_TIMEOUT:
            self.bad += 1
            self._buf.clear()
        self._buf += data
        out: list[bytes] = []
        while self._buf:
            got = self._next()
            if got is None:
                break
            if got:
                out.append(got)
        return out

    def _next(self) -> bytes | None:
        """One request payload taken off the buffer, b"" for skipped bytes, None when the
        buffer holds only the beginning of something."""
        buf = self._buf
        raw = ERROR_TEXT_REQUEST
        if buf[0] == raw[0]:
            if len(buf) < len(raw):
                return None if raw.startswith(buf) else self._skip()
            if buf[: len(raw)] == raw:
                del buf[: len(raw)]
                return raw
            return self._skip()
        if buf[0] != START:
            return self._skip()
        if len(buf) < 3:
            return None
        n = buf[2]
        if buf[1] != ADDRESS or n == 0:
            return self._skip()
        if len(buf) < 5 + n:
            return None
        payload = bytes(buf[3 : 3 + n])
        if struct.unpack(">H", buf[3 + n : 5 + n])[0] != crc16_arc(payload):
            return self._skip()
        del buf[: 5 + n]
        return payload

    def _skip(self) -> bytes:
        self.bad += 1
        nxt = min(
            (i for i in (self._buf.find(START, 1), self._buf.find(0, 1)) if i > 0), default=-1
        )
        del self._buf[: nxt if nxt > 0 else len(self._buf)]
        return b""
