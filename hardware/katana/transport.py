"""The serial link to the Katana: 57600 8N1 over anything `serial.serial_for_url` opens
(a device, a pty, ``socket://host:port``, ``loop://``). One exchange = flush the input,
write the request frame, read the fixed-length reply; a timeout, a short reply, a bad CRC
or a wrong echo is retried (3 tries in all, as KNI does) for requests that are harmless
to repeat; segment uploads and starts are sent once (a retry could replay a segment). A
firmware error frame (byte 192) is not retried: its text is requested and raised as
`FirmwareError`. One lock serialises exchanges so that concurrent callers never
interleave frames."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import TypeVar

import serial

from . import protocol
from .errors import DeviceTimeout, FirmwareError, LinkError
from .protocol import Request

log = logging.getLogger(__name__)
R = TypeVar("R")

BAUDRATE = 57600
READ_TIMEOUT = 0.3  # s, as KNI
TRIES = 3


@dataclass
class LinkStats:
    """Counters of the link since it was opened."""

    exchanges: int = 0
    retries: int = 0
    failures: int = 0


class Transport:
    """Request/reply exchanges with the Katana master board over one serial port."""

    def __init__(self, port: serial.SerialBase, tries: int = TRIES) -> None:
        self._port = port
        self._tries = max(1, tries)
        self._lock = threading.RLock()
        self.stats = LinkStats()

    @classmethod
    def open(cls, url: str, timeout: float = READ_TIMEOUT, tries: int = TRIES) -> Transport:
        """Open `url` at 57600 8N1 without flow control; `timeout` (s) per reply read."""
        port = serial.serial_for_url(
            url,
            baudrate=BAUDRATE,
            bytesize=serial.EIGHTBITS,
            parity=serial.PARITY_NONE,
            stopbits=serial.STOPBITS_ONE,
            timeout=timeout,
            xonxoff=False,
            rtscts=False,
            dsrdtr=False,
        )
        return cls(port, tries)

    @property
    def lock(self) -> threading.RLock:
        """The link's lock; hold it to run several exchanges back to back."""
        return self._lock

    def close(self) -> None:
        with self._lock:
            self._port.close()

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def exchange(self, request: Request[R]) -> R:
        """Send `request`, return its decoded reply. Raises the last LinkError after the
        tries are used up, FirmwareError at once."""
        with self._lock:
            self.stats.exchanges += 1
            last: LinkError | None = None
            # a lost reply may mean an executed command: repeat only harmless ones
            for attempt in range(self._tries if request.idempotent else 1):
                if attempt:
                    self.stats.retries += 1
                try:
                    return request.decode(self._once(request))
                except LinkError as e:
                    log.debug(
                        "katana exchange %r try %d failed: %s", request.payload[:1], attempt + 1, e
                    )
                    last = e
            self.stats.failures += 1
            assert last is not None
            tries = self._tries if request.idempotent else 1
            raise type(last)(f"{last} (after {tries} {'tries' if tries > 1 else 'try'})") from last

    def _once(self, request: Request[R]) -> bytes:
        port = self._port
        port.reset_input_buffer()
        port.write(protocol.frame(request.payload))
        first = port.read(1)
        if not first:
            raise DeviceTimeout(f"no reply to {request.name} within {port.timeout} s")
        if first[0] == protocol.ERROR_FLAG and request.echo != protocol.ERROR_FLAG:
            self._drain()
            raise self._firmware_error(request)
        raw = first + port.read(request.reply_len + 1)
        return protocol.check_reply(raw, request)

    def _drain(self, quiet: float = 0.01) -> None:
        """Read until the line has been quiet for `quiet` s (the rest of an error frame)."""
        old = self._port.timeout
        self._port.timeout = quiet
        try:
            deadline = time.monotonic() + 0.2
            while self._port.read(64) and time.monotonic() < deadline:
                pass
        finally:
            self._port.timeout = old

    def _firmware_error(self, request: Request[R]) -> FirmwareError:
        req = protocol.error_text()
        try:
            info = req.decode(self._once(req))
        except LinkError as e:
            return FirmwareError(0, f"error text unavailable ({e})", 0, request.command)
        return FirmwareError(info.code, info.text, info.axis, info.command)
