"""The ARCOS packet checksum, the emulator's own implementation."""

from __future__ import annotations


def arcos_checksum(body: bytes) -> int:
    """Sum of `body` (ID byte to last argument) read as big-endian 16-bit words, kept to
    16 bits; an odd trailing byte is XORed in."""
    c = 0
    n = len(body) - len(body) % 2
    for i in range(0, n, 2):
        c = (c + (body[i] << 8 | body[i + 1])) & 0xFFFF
    if len(body) % 2:
        c ^= body[-1]
    return c
