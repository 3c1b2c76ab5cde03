"""``gcs serve``: the operator's live map, an aiohttp HTTP + WebSocket server on a GCS Zenoh peer.

Theory of operation. One process holds one GCS peer session (:mod:`gcs.feed`
keeps a :class:`gcs.live.FleetView` up to date) and one aiohttp application:
``GET /`` the page (``gcs/static``, no external resources), ``GET /ws`` the
live frames (one JSON text per tick at ``--rate`` Hz, rendered once and sent
to every client), ``POST /api/preview`` what an action would do to whom, and
``POST /api/action`` the action itself, signed with the ``--key`` the server
was started with and published exactly as the CLI does.

Security. The default bind is 127.0.0.1. A non-loopback ``--listen`` needs a
token (``--token``, or one is generated and printed); with a token every HTTP
and WebSocket request must carry it (``?token=`` or ``Authorization: Bearer``)
or is answered 401. Requests from another site's page are refused whatever the
bind (an ``Origin`` that is not ours, a ``Host`` that is not loopback without a
token, a POST that is not ``application/json``): a browser lets any page open a
WebSocket or send a simple POST to 127.0.0.1. Without ``--key`` the map is read-only.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import signal
import sys
import time
from pathlib import Path
from typing import Any, TextIO
from urllib.parse import urlsplit

from aiohttp import WSCloseCode, WSMsgType, web

from agentd.security import Verifier, sign_message
from gcs import actions, messages
from gcs.config import GcsConfig
from gcs.errors import ActionRefused, GcsFailure
from gcs.feed import Feed
from gcs.link import Link
from gcs.live import FleetView
from gcs.serve_cli import ServeOptions

log = logging.getLogger("gcs.serve")
STATIC = Path(__file__).resolve().parent / "static"
PAGES = {"/": ("index.html", "text/html"), "/app.js": ("app.js", "text/javascript"),
         "/style.css": ("style.css", "text/css")}
MAX_BODY = 64 * 1024  # bytes of an action request: a zone of 64 vertices is under 4 kB
MAX_CLIENTS = 32  # open WebSockets; an operator's laptop, not a public site
PROGRESS_S = 5.0
SEND_TIMEOUT_S = 1.0  # for one frame to one page: a stalled page must not hold back the others
LOOPBACK_NAMES = {"127.0.0.1", "localhost", "::1"}


class Server:
    """The aiohttp application around one :class:`FleetView` and one :class:`Link`."""

    def __init__(self, config: GcsConfig, opts: ServeOptions, view: FleetView, link: Link) -> None:
        self.config, self.opts, self.view, self.link = config, opts, view, link
        self.clients: set[web.WebSocketResponse] = set()
        self.frame_text = ""
        self.frames = 0
        self.actions_sent = 0
        self.refused = 0
        self._geometry_sent: Any = None
        self._closing: set[asyncio.Task[Any]] = set()
        self.app = web.Application(middlewares=[self._auth], client_max_size=MAX_BODY)
        self.app.router.add_get("/ws", self._ws)
        self.app.router.add_post("/api/preview", self._preview)
        self.app.router.add_post("/api/action", self._action)
        for path in PAGES:
            self.app.router.add_get(path, self._page)

    # ------------------------------------------------------------------ auth

    @web.middleware
    async def _auth(self, request: web.Request, handler: Any) -> web.StreamResponse:
        token = self.opts.token
        if token is not None:
            given = request.query.get("token") or request.headers.get("Authorization", "").removeprefix("Bearer ")
            if not hmac.compare_digest(given.encode(), token.encode()):
                log.warning("serve.unauthorized path=%s peer=%s", request.path, request.remote)
                return web.json_response({"ok": False, "error": "missing or wrong token"}, status=401)
        elif urlsplit(f"//{request.host}").hostname not in LOOPBACK_NAMES:
            # no token means a loopback bind: another Host is a DNS-rebinding page reaching us through the browser
            return web.json_response({"ok": False, "error": f"unexpected Host {request.host[:80]!r}"}, status=403)
        origin = request.headers.get("Origin")
        if origin is not None and urlsplit(origin).netloc != request.host:
            # a page of another site (WebSockets and simple POSTs are not stopped by the browser's same-origin rule)
            return web.json_response({"ok": False, "error": "cross-origin request refused"}, status=403)
        if request.method == "POST" and request.content_type != "application/json":
            return web.json_response({"ok": False, "error": "expected Content-Type: application/json"}, status=415)
        return await handler(request)

    # ------------------------------------------------------------------ pages and frames

    async def _page(self, request: web.Request) -> web.Response:
        name, ctype = PAGES[request.path]
        return web.Response(body=(STATIC / name).read_bytes(), content_type=ctype,
                            headers={"Cache-Control": "no-store", "Content-Security-Policy": "default-src 'self'; "
                                     "connect-src 'self' ws: wss:; img-src 'self' data:; style-src 'self'"})

    def _hello(self) -> str:
        return json.dumps({"type": "hello", "fleet": self.config.fleet, "geometry": self.view.geometry,
                           "actions": self.opts.key is not None, "rate_hz": self.opts.rate_hz})

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        if len(self.clients) >= MAX_CLIENTS:
            return web.json_response({"ok": False, "error": f"at most {MAX_CLIENTS} pages at once"}, status=503)
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=4096)
        await ws.prepare(request)
        await ws.send_str(self._hello())
        if self.frame_text:
            await ws.send_str(self.frame_text)  # the first live frame at once, not at the next tick
        self.clients.add(ws)
        try:
            async for msg in ws:  # the page sends nothing; reading keeps the close handshake working
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self.clients.discard(ws)
        return ws

    async def broadcast(self) -> None:
        """Render the frame once per tick and send it to every open page."""
        period = 1.0 / self.opts.rate_hz
        while True:
            started = time.monotonic()
            hello = None
            if self.view.geometry is not self._geometry_sent:  # a mission arrived or changed revision
                self._geometry_sent, hello = self.view.geometry, self._hello()
            try:
                self.frame_text = json.dumps(self.view.frame(time.monotonic()), separators=(",", ":"))
                self.frames += 1
            except Exception:  # noqa: BLE001 - a bug in rendering one frame must not freeze every page for good
                log.exception("serve.frame_failed")
            texts = [t for t in (hello, self.frame_text) if t]
            for ws in list(self.clients):
                try:
                    for text in texts:  # a page that cannot take a frame in time is dropped, not waited for
                        await asyncio.wait_for(ws.send_str(text), SEND_TIMEOUT_S)
                except (ConnectionError, RuntimeError, asyncio.TimeoutError):
                    self.clients.discard(ws)
                    task = asyncio.get_running_loop().create_task(ws.close(code=WSCloseCode.GOING_AWAY))
                    self._closing.add(task)  # held until done: the loop keeps only weak references to tasks
                    task.add_done_callback(self._closing.discard)
            await asyncio.sleep(max(0.0, period - (time.monotonic() - started)))

    # ------------------------------------------------------------------ actions

    async def _checked(self, request: web.Request) -> actions.Action:
        try:
            body = await request.json()
        except (ValueError, UnicodeDecodeError):
            raise ActionRefused("the request is not JSON") from None
        g = self.view.geometry or {}
        template = [z["id"] for z in g.get("zones", ())]
        return actions.parse_action(body, known_vehicles=self.view.known_vehicles(), flight_zones=self.view.zones,
                                    template_zones=template)

    def _refused(self, e: Exception) -> web.Response:
        self.refused += 1
        log.info("serve.refused %s", e)
        return web.json_response({"ok": False, "error": str(e)}, status=400)

    async def _preview(self, request: web.Request) -> web.Response:
        try:
            action = await self._checked(request)
        except ActionRefused as e:
            return self._refused(e)
        frame = self.view.frame(time.monotonic())
        return web.json_response({"ok": True, "kind": action.kind, "target": action.target,
                                  "affected": actions.affected(action, frame["vehicles"], self.view.known_vehicles())})

    async def _action(self, request: web.Request) -> web.Response:
        if self.opts.key is None:
            self.refused += 1
            return web.json_response({"ok": False, "error": "actions are disabled: gcs serve was started without --key"},
                                     status=403)
        try:
            action = await self._checked(request)
            now = time.time()
            # bound to the highest mission revision the fleet's last status replies name (unbound before any)
            bound = messages.current_revision(t.status for t in self.view.vehicles.values() if t.status)
            cmd = messages.command(action.kind, action.target, action.args, now, self.config.fleet, bound)
            payload = sign_message(cmd, self.opts.key)
        except ActionRefused as e:
            return self._refused(e)
        except ValueError as e:  # over the payload limit: the one way a checked message fails to sign
            return self._refused(e)
        key = self.config.keys.cmd(action.target)
        await self.link.publish(key, payload)
        self.actions_sent += 1
        log.info("serve.sent kind=%s target=%s revision=%d", action.kind, action.target, cmd.revision)
        return web.json_response({"ok": True, "kind": action.kind, "target": action.target, "revision": cmd.revision,
                                  "message": f"{action.kind} revision {cmd.revision} signed by key {self.opts.key.id}, "
                                             f"published on {key}"})

    async def close_pages(self) -> None:
        """Tell every open page the server is going away."""
        for ws in list(self.clients):
            try:
                await asyncio.wait_for(ws.close(code=WSCloseCode.GOING_AWAY, message=b"gcs serve stopped"), 1.0)
            except (asyncio.TimeoutError, ConnectionError, RuntimeError):
                pass
        self.clients.clear()

    # ------------------------------------------------------------------ progress

    async def progress(self, out: TextIO) -> None:
        """A line every few seconds, so whoever started the server sees that it is alive and what it sees."""
        while True:
            await asyncio.sleep(PROGRESS_S)
            vs = self.view.frame(time.monotonic())["vehicles"]
            lost = [v["id"] for v in vs if v["lost"]]
            print(f"gcs serve: {len(vs)} vehicles ({len(lost)} lost{': ' + ','.join(map(str, lost)) if lost else ''}), "
                  f"{len(self.clients)} pages, {self.frames} frames, {self.actions_sent} actions sent, "
                  f"{self.refused} refused, {self.view.counters['dropped']} messages dropped", file=out, flush=True)


async def run_server(config: GcsConfig, opts: ServeOptions, view: FleetView, link: Link, *, fetch_mission: bool,
                     out: TextIO | None = None, stop: asyncio.Event | None = None) -> int:
    """Serve until SIGINT/SIGTERM (or ``stop`` is set); the link is closed on the way out."""
    out = sys.stdout if out is None else out
    verifier = Verifier([opts.key.public], fleet=config.fleet) if opts.key is not None else None
    feed = Feed(link, view, verifier, fetch_mission=fetch_mission)
    server = Server(config, opts, view, link)
    runner = web.AppRunner(server.app, access_log=None, handle_signals=False, shutdown_timeout=2.0)
    await runner.setup()
    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    tasks: list[asyncio.Task[None]] = []
    try:
        site = web.TCPSite(runner, opts.host, opts.port)
        try:
            await site.start()
        except OSError as e:
            raise GcsFailure(f"cannot listen on {opts.host}:{opts.port}: {e.strerror or e}") from None
        port = runner.addresses[0][1] if runner.addresses else opts.port  # the one picked for port 0
        feed.start()
        tasks = [loop.create_task(server.broadcast()), loop.create_task(server.progress(out))]
        host = f"[{opts.host}]" if ":" in opts.host else opts.host
        url = f"http://{host}:{port}/" + (f"?token={opts.token}" if opts.token else "")
        print(f"gcs serve: fleet {config.fleet} live map at {url}", file=out, flush=True)
        print(f"gcs serve: actions {'signed with key ' + opts.key.id if opts.key else 'disabled (no --key)'}; "
              f"{opts.rate_hz:g} frames/s; Ctrl-C stops", file=out, flush=True)
        await stop.wait()
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        await feed.close()
        await server.close_pages()  # an open WebSocket would hold the runner's cleanup for its whole timeout
        await runner.cleanup()
        await link.close()
    print("gcs serve: stopped", file=out, flush=True)
    return 0
