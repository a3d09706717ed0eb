"""The serial link to the base: anything `serial.serial_for_url` opens (a device at
9600 8N1 as ARCOS starts, a pty, ``socket://host:port`` as MobileSim serves). Writes are
serialised by one lock so that packets from several threads never interleave; reads
return whatever arrived within the short read timeout. `reopen()` replaces a failed port."""

from __future__ import annotations

import threading

import serial

from .errors import BadPortUrl

BAUDRATE = 9600
READ_TIMEOUT = 0.05  # s


class Link:
    def __init__(self, url: str, baudrate: int = BAUDRATE, timeout: float = READ_TIMEOUT) -> None:
        self.url, self.baudrate, self.timeout = url, baudrate, timeout
        self._lock = threading.Lock()
        self._port: serial.SerialBase | None = None
        self.written = 0
        self.reopen()

    def reopen(self) -> None:
        """(Re)open the port; serial.SerialException / OSError when it cannot be,
        BadPortUrl when no pyserial handler knows the URL."""
        with self._lock:
            self._close_port()
            try:
                port = serial.serial_for_url(
                    self.url, baudrate=self.baudrate, timeout=self.timeout, write_timeout=1.0
                )
            except ValueError as e:  # pyserial's "invalid URL, protocol 'foo' not known"
                raise BadPortUrl(f"cannot use serial URL {self.url!r}: {e}") from None
            port.reset_input_buffer()
            self._port = port

    def write(self, data: bytes) -> None:
        with self._lock:
            if self._port is None:
                raise serial.SerialException(f"{self.url} is closed")
            self._port.write(data)
            self.written += 1

    def read(self) -> bytes:
        """Bytes that arrived: waits up to the read timeout for the first one."""
        port = self._port
        if port is None:
            raise serial.SerialException(f"{self.url} is closed")
        first = port.read(1)
        if not first:
            return b""
        waiting = port.in_waiting
        return first + (port.read(waiting) if waiting else b"")

    def discard_input(self) -> None:
        port = self._port
        if port is not None:
            port.reset_input_buffer()

    def close(self) -> None:
        with self._lock:
            self._close_port()

    def _close_port(self) -> None:
        if self._port is not None:
            try:
                self._port.close()
            except (OSError, serial.SerialException):
                pass
            self._port = None
