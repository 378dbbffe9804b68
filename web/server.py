"""The web view's server: one page and its two files (shipped in the package), and a
WebSocket that streams a source's frames (`sources`). It runs its own event loop in a thread
of its own, so a slow or closed browser never holds up the run: each browser has a bounded
queue, and a frame that finds it full is dropped and counted (that browser gets a whole
snapshot once it has room again). It binds to loopback unless told, serves nothing but its
own files, and with a token asks for it (`?token=`) before it streams anything."""
from __future__ import annotations

import asyncio
import hmac
import json
import logging
import threading
from collections import Counter
from dataclasses import dataclass, field
from hashlib import sha256
from importlib.resources import files
from typing import Protocol

from aiohttp import WSMsgType, web

from .commands import MAX_FRAME, BadFrame, Command, parse
from .sources import Session

log = logging.getLogger(__name__)

FPS = 10  # frames per wall second to each browser
QUEUE = 4  # frames waiting for one browser at most
FILES = {"view.js": "text/javascript", "view.css": "text/css"}  # /static/<name>
CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; "
       "img-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")


class WebError(OSError):
    """The server could not listen (the message is one line naming the flag)."""


class Source(Protocol):
    live: bool

    def hello(self) -> dict: ...

    def snapshot(self, session: Session) -> dict: ...

    def frame(self) -> dict | None: ...

    def command(self, cmd: Command, session: Session) -> dict | None: ...


def web_token(key: str) -> str:
    """The token a swarm key asks for in the page's URL (derived, so the key itself never
    shows in a URL)."""
    return hmac.new(key.encode(), b"gcbha web view", sha256).hexdigest()[:32]


@dataclass
class WebStats:
    frames: int = 0  # frames sent, to all browsers
    dropped: int = 0  # frames dropped on a full queue
    clients: int = 0  # browsers that connected
    refused: Counter = field(default_factory=Counter)  # frames and requests refused, by reason


@dataclass(eq=False)
class _Client:
    ws: web.WebSocketResponse
    session: Session
    queue: asyncio.Queue
    stale: bool = False  # it missed frames: send a snapshot next


def _encode(frame: dict) -> str:
    return json.dumps(frame, separators=(",", ":"))


class WebServer:
    """Serve `source` on host:port (0: a free port) until `stop`."""

    def __init__(self, source: Source, host: str = "127.0.0.1", port: int = 0,
                 token: str | None = None, fps: float = FPS, queue: int = QUEUE,
                 flag: str = "--web") -> None:
        self.source, self.host, self.port = source, host, port
        self.token, self.fps, self.queue_size, self.flag = token, fps, queue, flag
        self.stats = WebStats()
        self._clients: set[_Client] = set()
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: str | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._files = {name: (files("gcbha.web") / "static" / name).read_bytes()
                       for name in (*FILES, "index.html")}

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/" + (f"?token={self.token}" if self.token else "")

    def start(self) -> str:
        """Bind and serve in a thread; the page's URL, or `WebError` (a port in use)."""
        self._thread = threading.Thread(target=self._main, name="gcbha-web", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            self._thread.join()
            raise WebError(self._error)
        return self.url

    def stop(self) -> None:
        """Close every browser's socket and the listener (idempotent)."""
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(stop.set)
            except RuntimeError:
                pass
        if self._thread is not None:
            self._thread.join(timeout=5)

    # --- the server's thread ------------------------------------------------------------
    def _main(self) -> None:
        loop = asyncio.new_event_loop()
        try:
            loop.run_until_complete(self._serve())
        finally:
            loop.close()

    async def _serve(self) -> None:
        self._loop, self._stop = asyncio.get_running_loop(), asyncio.Event()
        app = web.Application(client_max_size=MAX_FRAME)
        app.router.add_get("/", self._index)
        app.router.add_get("/static/{name}", self._static)
        app.router.add_get("/ws", self._socket)
        app.router.add_get("/favicon.ico", self._no_icon)
        runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await runner.setup()
        try:
            site = web.TCPSite(runner, self.host, self.port)
            await site.start()
        except OSError as exc:
            self._error = (f"{self.flag} {self.host}:{self.port}: cannot listen: "
                           f"{exc.strerror or exc}")
            await runner.cleanup()
            self._ready.set()
            return
        self.port = site._server.sockets[0].getsockname()[1]  # noqa: SLF001 (port 0)
        self._ready.set()
        pump = asyncio.create_task(self._pump()) if self.source.live else None
        await self._stop.wait()
        if pump is not None:
            pump.cancel()
        for c in list(self._clients):
            await c.ws.close()
        await runner.cleanup()

    def _allowed(self, request: web.Request) -> bool:
        if self.token is None:
            return True
        given = request.query.get("token", "")
        return hmac.compare_digest(given.encode(), self.token.encode())

    async def _index(self, request: web.Request) -> web.Response:
        if not self._allowed(request):
            self.stats.refused["no token or a wrong one"] += 1
            return web.Response(status=403, text="this view asks for its token: open the URL "
                                                 "the command printed (?token=...)\n")
        return web.Response(body=self._files["index.html"], content_type="text/html",
                            headers={"Content-Security-Policy": CSP,
                                     "X-Content-Type-Options": "nosniff",
                                     "Cache-Control": "no-store"})

    async def _no_icon(self, request: web.Request) -> web.Response:
        return web.Response(status=204)

    async def _static(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in FILES:  # only its own files, by name
            raise web.HTTPNotFound()
        return web.Response(body=self._files[name], content_type=FILES[name],
                            headers={"X-Content-Type-Options": "nosniff",
                                     "Cache-Control": "no-store"})

    async def _socket(self, request: web.Request) -> web.StreamResponse:
        if not self._allowed(request):
            self.stats.refused["no token or a wrong one"] += 1
            raise web.HTTPForbidden()
        origin = request.headers.get("Origin")
        if origin is not None and origin.split("://", 1)[-1] != request.host:
            self.stats.refused["a page of another origin"] += 1  # (another site's page)
            raise web.HTTPForbidden()
        ws = web.WebSocketResponse(max_msg_size=MAX_FRAME, autoping=True)
        await ws.prepare(request)
        client = _Client(ws, Session(), asyncio.Queue(self.queue_size))
        self.stats.clients += 1
        sender = asyncio.create_task(self._send(client))
        try:
            await ws.send_str(_encode(self.source.hello()))
            await ws.send_str(_encode(self.source.snapshot(client.session)))
            self._clients.add(client)
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    self._answer(client, msg.data)
                elif msg.type == WSMsgType.BINARY:
                    self.stats.refused["binary frame"] += 1
                elif msg.type == WSMsgType.ERROR:
                    self.stats.refused["broken frame"] += 1
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            pass  # (the browser went away)
        finally:
            self._clients.discard(client)
            sender.cancel()
            await asyncio.gather(sender, return_exceptions=True)
        return ws

    def _answer(self, client: _Client, text: str) -> None:
        try:
            reply = self.source.command(parse(text), client.session)
        except BadFrame as exc:
            self.stats.refused[str(exc)] += 1
            return
        if reply is not None:
            self._offer(client, _encode(reply))

    def _offer(self, client: _Client, data: str) -> None:
        """Queue a frame for one browser, or drop it (and what waits) when the queue is full."""
        try:
            client.queue.put_nowait(data)
        except asyncio.QueueFull:
            dropped = 1
            while not client.queue.empty():
                client.queue.get_nowait()
                dropped += 1
            self.stats.dropped += dropped
            client.stale = True

    async def _send(self, client: _Client) -> None:
        try:
            while True:
                data = await client.queue.get()
                await client.ws.send_str(data)
                self.stats.frames += 1
        except (ConnectionError, RuntimeError):
            pass

    async def _pump(self) -> None:
        """One frame of what changed every 1/fps wall seconds, encoded once for every browser;
        a browser that missed frames gets a snapshot instead."""
        period = 1.0 / self.fps
        loop = asyncio.get_running_loop()
        next_at = loop.time()
        while True:
            next_at += period
            await asyncio.sleep(max(0.0, next_at - loop.time()))
            if loop.time() - next_at > period:
                next_at = loop.time()  # (fell behind: no burst of frames)
            if not self._clients:
                continue  # (a browser that connects gets a snapshot)
            frame = self.source.frame()
            data = _encode(frame) if frame is not None else None
            for c in list(self._clients):
                if c.stale:
                    if c.queue.empty():
                        c.stale = False
                        self._offer(c, _encode(self.source.snapshot(c.session)))
                elif data is not None:
                    self._offer(c, data)
