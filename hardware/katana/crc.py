"""CRC-16/ARC (reflected polynomial 0x8005 = 0xA001 reflected, init 0, no final xor), the
checksum of every Katana frame payload. Check value: crc16_arc(b"123456789") == 0xBB3D."""

from __future__ import annotations


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_TABLE = _make_table()


def crc16_arc(data: bytes) -> int:
    """CRC-16/ARC of `data` as an unsigned 16-bit integer."""
    crc = 0
    for byte in data:
        crc = (crc >> 8) ^ _TABLE[(crc ^ byte) & 0xFF]
    return crc
