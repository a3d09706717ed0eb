"""Serving a `PioneerEmulator` on a pseudo-terminal or a TCP port, from threads. Writes
never block the emulator: bytes nobody reads are dropped, as on an unplugged line."""

from __future__ import annotations

import os
import pty
import select
import socket
import threading
import tty
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .emulator import PioneerEmulator


class PtyServer:
    """The emulator on a pty; `path` is the device a driver opens (any number of times)."""

    def __init__(self, emulator: PioneerEmulator) -> None:
        self._emu = emulator
        self._master, self._slave = pty.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._detach = emulator.attach(self._write)
        self._thread = threading.Thread(target=self._serve, daemon=True, name="base-pty")
        self._thread.start()

    def _write(self, data: bytes) -> None:
        try:
            os.write(self._master, data)
        except BlockingIOError:
            pass  # nobody reads: the line drops it

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.05)
                if ready:
                    self._emu.feed(os.read(self._master, 4096))
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                return

    def stop(self) -> None:
        self._stop.set()
        self._detach()
        self._thread.join(timeout=1.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


class TcpServer:
    """The emulator on TCP (`socket://host:port`), as MobileSim serves a robot: one
    client at a time; a new connection replaces the old one. A dropped connection does
    not close the ARCOS session (the watchdog halts the base)."""

    def __init__(self, emulator: PioneerEmulator, port: int = 0, host: str = "127.0.0.1") -> None:
        self._emu = emulator
        self._sock = socket.create_server((host, port))
        self._sock.settimeout(0.1)
        self.host, self.port = self._sock.getsockname()[:2]
        self._stop = threading.Event()
        self._conn: socket.socket | None = None
        self._lock = threading.Lock()
        self._detach = emulator.attach(self._write)
        self._thread = threading.Thread(target=self._accept, daemon=True, name="base-tcp")
        self._thread.start()

    def _write(self, data: bytes) -> None:
        with self._lock:
            conn = self._conn
        if conn is not None:
            try:
                conn.send(data)
            except (BlockingIOError, OSError):
                pass

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.setblocking(False)
            with self._lock:
                old, self._conn = self._conn, conn
            if old is not None:
                old.close()
            threading.Thread(target=self._client, args=(conn,), daemon=True).start()

    def _client(self, conn: socket.socket) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([conn], [], [], 0.05)
                if not ready:
                    continue
                data = conn.recv(4096)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                break
            if not data:
                break
            self._emu.feed(data)
        with self._lock:
            if self._conn is conn:
                self._conn = None
        conn.close()

    def stop(self) -> None:
        self._stop.set()
        self._detach()
        self._sock.close()
        with self._lock:
            conn, self._conn = self._conn, None
        if conn is not None:
            conn.close()
        self._thread.join(timeout=1.0)
