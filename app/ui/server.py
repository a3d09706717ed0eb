"""HTTP + WebSocket server of the tablet page (docs/ui.md).

One asyncio loop in a background thread serves the static files of ``static/`` and the
WebSocket ``/ws``. Each WebSocket is one page: it first gets ``hello`` (whether a login is
needed), then, once logged in, the latest of every stream and every new sample; its
requests are forwarded by :class:`app.ui.bridge.Bridge` off the loop.

Page → server messages: ``{"type": "login", "user", "password"}`` and
``{"type": "request", "req": int, "op": str, "payload": {...}}``; the server answers a
request with ``{"type": "reply", "req", "ok", "data"}``.
"""

from __future__ import annotations

import asyncio
import json
import mimetypes
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from websockets.asyncio.server import ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from .bridge import Bridge

STATIC = Path(__file__).with_name("static")
MAX_MESSAGE = 64 * 1024  # bytes: a page's request is a few hundred bytes
OUTBOX = 256  # messages queued per page before the oldest are dropped


def _static_response(path: str) -> Response:
    name = path.split("?", 1)[0].lstrip("/") or "index.html"
    target = (STATIC / name).resolve()
    if STATIC.resolve() not in target.parents or not target.is_file():
        return Response(404, "Not Found", Headers([("Content-Type", "text/plain")]),
                        b"not found\n")
    ctype = mimetypes.guess_type(target.name)[0] or "application/octet-stream"
    if target.suffix == ".js":
        ctype = "text/javascript"
    headers = Headers([("Content-Type", f"{ctype}; charset=utf-8" if ctype.startswith("text")
                        else ctype), ("Cache-Control", "no-cache")])
    return Response(200, "OK", headers, target.read_bytes())


class UiServer:
    """Serves the page on ``host:port`` (0 = a free port) until ``close()``."""

    def __init__(self, bridge: Bridge, host: str = "127.0.0.1", port: int = 0) -> None:
        self.bridge = bridge
        self._host, self._port = host, port
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._stop: asyncio.Future[None] | None = None
        self._error: BaseException | None = None
        self.port = 0
        self._thread = threading.Thread(target=self._run, name="ui-server", daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0):
            raise RuntimeError("the UI server did not start within 10 s")
        if self._error is not None:
            raise RuntimeError(f"the UI server could not listen on {host}:{port}: {self._error}")

    @property
    def url(self) -> str:
        return f"http://{self._host}:{self.port}/"

    # -- the loop ---------------------------------------------------------------------------
    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._main())
        except BaseException as exc:  # reported to the constructor
            self._error = exc
            self._ready.set()

    async def _main(self) -> None:
        self._stop = self._loop.create_future()

        def process_request(conn: ServerConnection, request: Request) -> Response | None:
            if request.path.split("?", 1)[0] == "/ws":
                return None  # the WebSocket handshake goes on
            return _static_response(request.path)

        async with serve(self._page, self._host, self._port, process_request=process_request,
                         max_size=MAX_MESSAGE, ping_interval=5, ping_timeout=5) as server:
            self.port = server.sockets[0].getsockname()[1]
            self._ready.set()
            await self._stop

    async def _page(self, ws: ServerConnection) -> None:
        outbox: asyncio.Queue[dict[str, Any]] = asyncio.Queue(OUTBOX)
        loop = self._loop

        def push(msg: dict[str, Any]) -> None:
            def put() -> None:
                if outbox.full():
                    outbox.get_nowait()  # a slow page loses the oldest, never blocks others
                outbox.put_nowait(msg)

            loop.call_soon_threadsafe(put)

        logged_in = not self.bridge.cfg.login_required
        await ws.send(json.dumps({"type": "hello", "data": {
            "robot": self.bridge.cfg.robot, "login_required": not logged_in}}))
        sender: asyncio.Task[None] | None = None
        try:
            if logged_in:
                sender = self._start_stream(ws, outbox, push)
            async for raw in ws:
                msg = _parse(raw)
                if msg is None:
                    await ws.send(json.dumps({"type": "error", "data": {
                        "error": "bad_request", "message": "messages are JSON objects"}}))
                    continue
                if msg.get("type") == "login":
                    ok = self.bridge.check_login(msg.get("user"), msg.get("password"))
                    await ws.send(json.dumps({"type": "login", "data": {
                        "ok": ok, "message": "" if ok else "wrong user or password"}}))
                    if ok and not logged_in:
                        logged_in = True
                        sender = self._start_stream(ws, outbox, push)
                    continue
                if not logged_in:
                    await ws.send(json.dumps({"type": "login", "data": {
                        "ok": False, "message": "log in first"}}))
                    continue
                if msg.get("type") == "request":
                    asyncio.ensure_future(self._request(ws, msg))
        except ConnectionClosed:
            pass
        finally:
            self.bridge.remove_listener(push)
            if sender is not None:
                sender.cancel()

    def _start_stream(self, ws: ServerConnection, outbox: asyncio.Queue[dict[str, Any]],
                      push: Callable[[dict[str, Any]], None]) -> asyncio.Task[None]:
        for msg in self.bridge.add_listener(push):
            outbox.put_nowait(msg)

        async def sender() -> None:
            while True:
                msg = await outbox.get()
                if "received" in msg:  # how old it is now: a replayed sample is not fresh
                    msg = dict(msg, age=max(time.time() - msg["received"], 0.0))
                await ws.send(json.dumps(msg))

        return asyncio.ensure_future(sender())

    async def _request(self, ws: ServerConnection, msg: dict[str, Any]) -> None:
        req = msg.get("req")
        op = msg.get("op")
        payload = msg.get("payload") if isinstance(msg.get("payload"), dict) else {}
        if not isinstance(op, str):
            result = {"ok": False, "data": {"error": "bad_request", "message": "op missing"}}
        else:
            result = await self._loop.run_in_executor(None, self.bridge.request, op, payload)
        try:
            await ws.send(json.dumps({"type": "reply", "req": req, **result}))
        except ConnectionClosed:
            pass

    def close(self) -> None:
        if self._stop is not None and not self._stop.done():
            self._loop.call_soon_threadsafe(self._stop.set_result, None)
        self._thread.join(5.0)


def _parse(raw: str | bytes) -> dict[str, Any] | None:
    try:
        msg = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        return None
    return msg if isinstance(msg, dict) else None
