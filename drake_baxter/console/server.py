"""The console's web server: aiohttp on its own thread, serving the page and one websocket.

``GET /`` is the page (static/index.html, console.js from the package); ``/ws`` sends ``hello``, then
``status`` JSON and binary camera frames as the tap offers them (``(index, rgb)`` or ``(index, rgb,
stamp)``, stamp the frame's own (sim_t, epoch_ms) or None for the offer's) or as a process of their own
renders them (``offer_frames``, sent at once) (latest wins: a frame offered while
the last is still being encoded or sent replaces the one waiting; a camera's frame equal to the one
last sent is not encoded again), ``wants_frames()`` tells the cameras whether a frame rendered now
would be sent (a page is open and the sender is not still busy with the last), and an ``ack`` for each key press
the diagram has read; it receives the page's key messages (docs/console.md). Bad messages are
refused, answered with ``refused`` and counted (``rejected``), never a traceback.

It listens on 127.0.0.1 unless told otherwise. Its URL carries a per-session token (``?t=...``) that
the page passes on to ``/ws``: a websocket without it (another process on the machine) or whose Origin
is another site (a page elsewhere, through the operator's browser) is refused and counted, so only
the page printed to the operator can drive the robot.
"""

from __future__ import annotations

import asyncio
import hmac
import io
import json
import secrets
import sys
import threading
from importlib import resources
from typing import NamedTuple

import numpy as np
from aiohttp import WSMsgType, web

from drake_baxter.console.messages import ConsoleInputError, pack_frame, parse_page_message, status_message
from drake_baxter.errors import ConfigurationError
from drake_baxter.validation import port_number

__all__ = ["ConsoleServer", "EncodedFrame", "encode_jpeg"]

#: The largest websocket message aiohttp reads whole [bytes]; bigger closes that page's socket (counted).
_WS_MAX_BYTES = 64 * 1024
JPEG_QUALITY = 75


def encode_jpeg(rgb, quality: int = JPEG_QUALITY) -> bytes:
    """An (h, w, 3) uint8 image as JPEG bytes (Pillow)."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(rgb, "RGB").save(buffer, "JPEG", quality=quality)
    return buffer.getvalue()


class EncodedFrame(NamedTuple):
    """A frame that came encoded (the two-process operator's, from the robot's views): sent as it is."""

    jpeg: bytes
    width: int
    height: int
    sim_t: float
    epoch_ms: float


def _static(name: str) -> bytes:
    return resources.files("drake_baxter.console").joinpath("static", name).read_bytes()


class ConsoleServer:
    """Serves the console for ``keys`` (a ConsoleKeys); ``hello`` is the dict sent to each new page."""

    def __init__(self, keys, hello: dict, *, host: str = "127.0.0.1", port: int = 0, mounts=()):
        port_number(port, "--console-port")
        self._keys, self._hello, self._host, self._port = keys, hello, host, port
        self._lock = threading.Lock()
        self._latest = None  # (sim_t, epoch_ms, frames, arms): the tap's last offer, not yet sent
        self._pushed: dict[int, tuple] = {}  # camera index -> its newest pushed frame, not yet sent
        self._run = {"rate": 1.0, "behind": False, "head_pan_rad": 0.0}
        self.rejected = 0
        self.refusals: dict[str, int] = {}
        self.frames_sent = 0
        self.updates_failed = 0  # the page's updates that raised (each skipped: _failed_update)
        self._sending = False  # the sender is encoding or sending a tap's offer
        self._last_sent: dict[int, object] = {}  # camera index -> the last frame sent
        self._clients: set[web.WebSocketResponse] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._token = secrets.token_urlsafe(18)
        self.url = ""
        self.ws_url = ""
        self._mounts = list(mounts)  # mount(app, server): adds a page's routes (the study's, console/study_pages.py)

    @property
    def token(self) -> str:
        """The session's token (a mounted page's websocket admits it only)."""
        return self._token

    # --- from the simulation's thread ---------------------------------------------------------------
    def offer(self, sim_t: float, epoch_ms: float, frames, arms) -> None:
        """The tap's latest frames and readings (never blocks: replaces any not yet sent)."""
        with self._lock:
            self._latest = (sim_t, epoch_ms, frames, arms)
        self._call(self._wake.set)

    def offer_frames(self, frames) -> None:
        """Frames as they were rendered (``(index, rgb, (sim_t, epoch_ms))`` each, a process of their own's:
        RemoteCameras), sent at once rather than at the tap's next offer (never blocks: per camera, the
        newest replaces one not yet sent)."""
        with self._lock:
            for frame in frames:
                self._pushed[frame[0]] = frame
        self._call(self._wake.set)

    def wants_frames(self) -> bool:
        """Whether a camera frame rendered now would reach a page: one is connected and the sender is
        not still encoding or sending the last offer (it would be replaced unseen)."""
        return bool(self._clients) and not self._sending

    def set_run_status(self, rate: float, behind: bool, head_pan_rad: float) -> None:
        with self._lock:
            self._run = {"rate": rate, "behind": behind, "head_pan_rad": head_pan_rad}

    def ack(self, page_ms: float, code: str) -> None:
        """A key press the diagram has read: echoed to the pages at once (not behind the frames)."""
        self._call(
            lambda: self._loop.create_task(self._send_text(json.dumps({"type": "ack", "code": code, "t": page_ms})))
        )

    def _call(self, function) -> None:
        if self._loop is not None and not self._loop.is_closed():
            try:
                self._loop.call_soon_threadsafe(function)
            except RuntimeError:  # the loop closed in between: the session is ending
                pass

    # --- lifecycle ----------------------------------------------------------------------------------
    def start(self) -> str:
        """Starts the server's thread; returns its URL once it listens."""
        threading.Thread(target=self._serve, name="console-server", daemon=True).start()
        self._ready.wait(30.0)
        if self._error is not None:
            raise ConfigurationError(
                f"the console cannot listen on {self._host}:{self._port} ({self._error}); pick another --console-port"
            ) from None
        return self.url

    def stop(self) -> None:
        if self._loop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._stopping.set)

    def _serve(self) -> None:
        loop = self._loop = asyncio.new_event_loop()
        try:
            loop.run_until_complete(self._main())
        except BaseException as error:  # noqa: BLE001 - reported by start() on the caller's thread
            self._error = error
            self._ready.set()
        finally:
            loop.close()

    async def _main(self) -> None:
        self._wake, self._stopping = asyncio.Event(), asyncio.Event()
        app = web.Application()
        app.router.add_get("/", self._page("index.html", "text/html"))
        app.router.add_get("/console.js", self._page("console.js", "application/javascript"))
        app.router.add_get("/ws", self._websocket)
        for mount in self._mounts:
            mount(app, self)
        runner = web.AppRunner(app, access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, self._host, self._port)
        await site.start()
        port = site._server.sockets[0].getsockname()[1]
        self.url = f"http://{self._host}:{port}/?t={self._token}"
        self.ws_url = f"http://{self._host}:{port}/ws?t={self._token}"
        self._ready.set()
        sender = asyncio.ensure_future(self._sender())
        await self._stopping.wait()
        sender.cancel()
        for ws in list(self._clients):
            await ws.close()
        await runner.cleanup()

    def _page(self, name: str, content_type: str):
        body = _static(name)

        async def handler(request):
            return web.Response(body=body, content_type=content_type, headers={"Cache-Control": "no-store"})

        return handler

    # --- the websocket ------------------------------------------------------------------------------
    def _refuse(self, reason: str) -> str:
        self.rejected += 1
        kind = reason.split(" ")[0]
        self.refusals[kind] = self.refusals.get(kind, 0) + 1
        return json.dumps({"type": "refused", "reason": reason, "rejected": self.rejected})

    async def _websocket(self, request):
        if not hmac.compare_digest(request.query.get("t", ""), self._token):
            self._refuse("token missing or wrong: not the page this console printed")
            raise web.HTTPForbidden(text="the console admits the page it printed only")
        origin = request.headers.get("Origin")
        if origin is not None and origin.rstrip("/") != f"{request.scheme}://{request.host}":
            self._refuse(f"origin {origin[:60]!r}: not this console's page")
            raise web.HTTPForbidden(text="the console admits its own page only")
        ws = web.WebSocketResponse(max_msg_size=_WS_MAX_BYTES, heartbeat=None)
        await ws.prepare(request)
        await ws.send_str(json.dumps({"type": "hello", **self._hello}))
        self._clients.add(ws)
        self._last_sent.clear()  # the new page has none of the frames yet
        self._keys.connected = len(self._clients)
        known = self._hello["key_codes"]
        try:
            async for message in ws:
                if message.type == WSMsgType.ERROR:
                    self._refuse(f"socket error ({ws.exception()})")
                    break
                data = message.data if message.type in (WSMsgType.TEXT, WSMsgType.BINARY) else None
                try:
                    event = parse_page_message(data, known)
                except ConsoleInputError as error:
                    await ws.send_str(self._refuse(str(error)))
                    continue
                self._keys.push(event.code, event.page_ms)
            if ws.close_code == 1009:  # aiohttp closed it: a message past _WS_MAX_BYTES
                self._refuse(f"message over {_WS_MAX_BYTES} bytes: the socket was closed")
        finally:
            self._clients.discard(ws)
            self._keys.connected = len(self._clients)
        return ws

    async def _send_text(self, text: str) -> None:
        for ws in list(self._clients):
            try:
                await ws.send_str(text)
            except (ConnectionError, RuntimeError):
                self._clients.discard(ws)

    async def _sender(self) -> None:
        while True:
            await self._wake.wait()
            self._wake.clear()
            with self._lock:
                latest, self._latest, run = self._latest, None, dict(self._run)
                pushed, self._pushed = list(self._pushed.values()), {}
            if (latest is None and not pushed) or not self._clients:
                continue
            self._sending = True
            try:
                if latest is not None:
                    sim_t, epoch_ms, frames, arms = latest
                    await self._send_text(
                        status_message(sim_t, run["rate"], run["behind"], arms, run["head_pan_rad"], self.rejected)
                    )
                    await self._send_frames(frames, sim_t, epoch_ms)
                await self._send_frames(pushed, None, None)
            except Exception as error:  # noqa: BLE001 - one bad update must not end the page's updates
                self._failed_update(error)
            finally:
                self._sending = False

    def _failed_update(self, error: Exception) -> None:
        """Counts an update the page could not be sent (an exception here once stopped every later one,
        unseen) and says so once on stderr."""
        self.updates_failed += 1
        if self.updates_failed == 1:
            reason = f"{type(error).__name__}: {error}"
            print(f"console: an update could not be sent to the page ({reason}); the page skips it, and any later "
                  "one that fails is counted", file=sys.stderr, flush=True)  # fmt: skip

    async def _send_frames(self, frames, sim_t, epoch_ms) -> None:
        """Encodes and sends ``frames`` (``(index, rgb)`` or ``(index, rgb, stamp)``; a frame without a
        stamp is the offer's ``sim_t``, ``epoch_ms``), skipping any the page already shows."""
        for index, rgb, *stamp in frames:
            last = self._last_sent.get(index)
            if isinstance(rgb, EncodedFrame):
                if last is rgb:
                    continue  # the view the page already shows
                message = pack_frame(index, rgb.width, rgb.height, rgb.sim_t, rgb.epoch_ms, rgb.jpeg)
            elif last is not None and last.shape == rgb.shape and np.array_equal(last, rgb):
                continue  # a held frame the page already shows
            else:
                jpeg = await asyncio.to_thread(encode_jpeg, rgb)
                frame_t, frame_ms = stamp[0] if stamp and stamp[0] is not None else (sim_t, epoch_ms)
                message = pack_frame(index, rgb.shape[1], rgb.shape[0], frame_t, frame_ms, jpeg)
            for ws in list(self._clients):
                try:
                    await ws.send_bytes(message)
                except (ConnectionError, RuntimeError):
                    self._clients.discard(ws)
            self._last_sent[index] = rgb
            self.frames_sent += 1
