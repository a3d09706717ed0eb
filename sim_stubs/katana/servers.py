"""Serve a `KatanaFirmware` from background threads on a pseudo-terminal or a TCP port:
bytes in → `FrameParser` → `respond` → reply bytes out, each reply in one write."""

from __future__ import annotations

import os
import pty
import select
import socket
import threading
import time
import tty
from collections.abc import Callable
from typing import TYPE_CHECKING

from .framing import FrameParser

if TYPE_CHECKING:
    from .firmware import KatanaFirmware

POLL = 0.02  # s between checks for bytes and for stop()


class Server:
    """Serve one firmware in background threads; `stop()` (or leaving the `with` block)
    ends them."""

    def __init__(self, emulator: KatanaFirmware) -> None:
        self.emulator = emulator
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def _serve(self, read: Callable[[], bytes | None], write: Callable[[bytes], None]) -> None:
        parser = FrameParser()
        while not self._stop.is_set():
            try:
                data = read()
            except OSError:
                return
            if data is None:  # closed
                return
            for payload in parser.feed(data, time.monotonic()):
                reply = self.emulator.respond(payload)
                if reply and payload[:1] == b"N" and self.emulator.read_latency > 0:
                    time.sleep(self.emulator.read_latency)
                if reply:
                    try:
                        write(reply)
                    except OSError:
                        return
            self.emulator.bad_frames = parser.bad

    def _spawn(self, target: Callable[..., None], *args: object) -> None:
        th = threading.Thread(target=target, args=args, daemon=True, name="katana-emulator")
        th.start()
        self._threads = [t for t in self._threads if t.is_alive()] + [th]  # drop ended clients

    def stop(self) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)

    def __enter__(self) -> Server:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


class PtyServer(Server):
    """The firmware on a pseudo-terminal; `path` is the device a driver opens."""

    def __init__(self, emulator: KatanaFirmware) -> None:
        super().__init__(emulator)
        self._master, self._slave = pty.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self._spawn(self._serve, self._read, self._write)

    def _read(self) -> bytes:
        ready, _, _ = select.select([self._master], [], [], POLL)
        return os.read(self._master, 4096) if ready else b""

    def _write(self, data: bytes) -> None:
        while data:
            data = data[os.write(self._master, data) :]

    def stop(self) -> None:
        super().stop()
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


class TcpServer(Server):
    """The firmware on TCP `host:port` (``socket://host:port``; port 0 picks a free one,
    see `port`). Every connection is served, each in its own thread."""

    def __init__(self, emulator: KatanaFirmware, port: int = 0, host: str = "127.0.0.1") -> None:
        super().__init__(emulator)
        self._sock = socket.create_server((host, port))
        self._sock.settimeout(POLL * 5)
        self.host, self.port = self._sock.getsockname()[:2]
        self._spawn(self._accept)

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._spawn(self._client, conn)

    def _client(self, conn: socket.socket) -> None:
        def read() -> bytes | None:
            ready, _, _ = select.select([conn], [], [], POLL)
            if not ready:
                return b""
            return conn.recv(4096) or None

        with conn:
            self._serve(read, conn.sendall)

    def stop(self) -> None:
        super().stop()
        self._sock.close()
