"""The serial link to the Katana: 57600 8N1 over anything `serial.serial_for_url` opens
(a device, a pty, ``socket://host:port``, ``loop://``); docs/katana.md, "Serial link".

One exchange = flush the input, write the request frame, read the fixed-length reply. A
timeout, a short reply, a bad CRC or a wrong echo is retried (3 tries in all, as KNI
does) for requests that are safe to repeat (reads and `C` targets); segment uploads and
starts are sent once (a retry could replay a segment). A firmware error frame (byte 192,
3 bytes; a longer variant is drained) is not retried: the error text is requested once
(never recursively: an error frame in answer to that request ends it) and raised as
`FirmwareError`. A failing port (unplugged, closed pty, dropped TCP connection) raises
`DeviceLost` at once; `reopen()` opens the same URL again. One lock serialises exchanges
so that concurrent callers never interleave frames.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TypeVar

import serial

from . import protocol
from .errors import BadPortUrl, DeviceLost, DeviceTimeout, FirmwareError, LinkError
from .protocol import Request

try:  # pyserial's POSIX backend lets termios.error through from tcflush
    from termios import error as _TermiosError
except ImportError:  # pragma: no cover - not POSIX

    class _TermiosError(Exception):  # type: ignore[no-redef]
        pass


log = logging.getLogger(__name__)
R = TypeVar("R")

BAUDRATE = 57600
READ_TIMEOUT = 0.3  # s, as KNI
TRIES = 3
ERROR_DRAIN_QUIET = 0.01  # s of silence that ends an error frame's trailing bytes
_PORT_ERRORS = (serial.SerialException, OSError, _TermiosError)


@dataclass
class LinkStats:
    """Counters of the link since it was opened."""

    exchanges: int = 0
    retries: int = 0
    failures: int = 0
    firmware_errors: int = 0


def open_port(url: str, timeout: float = READ_TIMEOUT) -> serial.SerialBase:
    """Open `url` at 57600 8N1 without flow control, `timeout` s per read. Raises
    BadPortUrl (no handler for the URL, bad timeout) or DeviceLost (cannot be opened)."""
    if not (isinstance(timeout, int | float) and 0 < timeout <= 60):
        raise BadPortUrl(f"read timeout {timeout!r} s is outside (0, 60]")
    try:
        return serial.serial_for_url(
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
    except ValueError as e:
        raise BadPortUrl(f"cannot use serial URL {url!r}: {e}") from None
    except _PORT_ERRORS as e:
        raise DeviceLost(f"cannot open {url}: {e}") from None


class Transport:
    """Request/reply exchanges with the Katana master board over one serial port."""

    def __init__(
        self,
        port: serial.SerialBase,
        tries: int = TRIES,
        url: str | None = None,
        timeout: float = READ_TIMEOUT,
    ) -> None:
        self._port = port
        self._tries = max(1, tries)
        self._url, self._timeout = url, timeout
        self._lock = threading.RLock()
        self.stats = LinkStats()

    @classmethod
    def open(cls, url: str, timeout: float = READ_TIMEOUT, tries: int = TRIES) -> Transport:
        """Open `url` (see `open_port`); `timeout` (s) per reply read."""
        return cls(open_port(url, timeout), tries, url, timeout)

    @property
    def url(self) -> str | None:
        return self._url

    @property
    def lock(self) -> threading.RLock:
        """The link's lock; hold it to run several exchanges back to back."""
        return self._lock

    def close(self) -> None:
        with self._lock:
            try:
                self._port.close()
            except _PORT_ERRORS as e:
                log.debug("closing the port: %s", e)

    def reopen(self) -> None:
        """Close the port and open the same URL again (DeviceLost if it cannot be)."""
        if self._url is None:
            raise DeviceLost("this transport was not opened from a URL: cannot reopen")
        with self._lock:
            self.close()
            self._port = open_port(self._url, self._timeout)

    @contextlib.contextmanager
    def urgent(self, reply_timeout: float) -> Iterator[None]:
        """Hold the link and wait at most `reply_timeout` s (never longer than the
        configured timeout) for each reply until the block ends: for the stop, where a
        lost reply must not cost KNI's full 0.3 s. Other threads' exchanges wait."""
        with self._lock:
            old = self._port.timeout
            self._port.timeout = min(reply_timeout, old) if old else reply_timeout
            try:
                yield
            finally:
                try:
                    self._port.timeout = old
                except _PORT_ERRORS as e:  # the port failed meanwhile: DeviceLost was raised
                    log.debug("restoring the reply timeout: %s", e)

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def exchange(self, request: Request[R]) -> R:
        """Send `request`, return its decoded reply. Raises the last LinkError after the
        tries are used up; FirmwareError and DeviceLost at once."""
        with self._lock:
            self.stats.exchanges += 1
            last: LinkError | None = None
            # a lost reply may mean an executed command: repeat only harmless ones
            tries = self._tries if request.idempotent else 1
            for attempt in range(tries):
                if attempt:
                    self.stats.retries += 1
                try:
                    return request.decode(self._once(request))
                except LinkError as e:
                    log.debug("katana %s try %d failed: %s", request.name, attempt + 1, e)
                    last = e
            self.stats.failures += 1
            assert last is not None
            raise type(last)(f"{last} (after {tries} {'tries' if tries > 1 else 'try'})") from last

    def _once(self, request: Request[R], error_text: bool = True) -> bytes:
        """One attempt. `error_text`: on an error frame, ask for the text (not when this
        request is itself the error-text request)."""
        try:
            port = self._port
            port.reset_input_buffer()
            port.write(protocol.frame(request.payload))
            first = port.read(1)
            if not first:
                raise DeviceTimeout(f"no reply to {request.name} within {port.timeout} s")
            if first[0] == protocol.ERROR_FLAG:
                frame = first + port.read(protocol.ERROR_FRAME_LEN - 1)
                self._drain()
                self.stats.firmware_errors += 1
                raise self._firmware_error(request, frame, error_text)
            raw = first + port.read(request.reply_len + 1)
        except _PORT_ERRORS as e:
            raise DeviceLost(f"the serial port failed: {type(e).__name__}: {e}") from None
        return protocol.check_reply(raw, request)

    def _drain(self) -> None:
        """Read until the line has been quiet for ERROR_DRAIN_QUIET s (an error frame
        longer than the firmware's 3 bytes, e.g. one with a CRC)."""
        port = self._port
        old = port.timeout
        port.timeout = ERROR_DRAIN_QUIET
        try:
            deadline = time.monotonic() + 0.2
            while port.read(64) and time.monotonic() < deadline:
                pass
        finally:
            port.timeout = old

    def _firmware_error(self, request: Request[R], frame: bytes, ask: bool) -> FirmwareError:
        where = f"error frame {frame.hex(' ')} in answer to {request.name}"
        if not ask:
            return FirmwareError(0, f"error text unavailable ({where})", 0, request.command)
        req = protocol.error_text()
        try:
            info = req.decode(self._once(req, error_text=False))
        except FirmwareError as e:
            return FirmwareError(0, e.text, 0, request.command)
        except LinkError as e:
            return FirmwareError(0, f"error text unavailable ({where}; {e})", 0, request.command)
        return FirmwareError(info.code, info.text, info.axis, request.command)
