"""``raptor console``: the operator's web page, served next to a Zenoh client in one process.

An aiohttp server (asyncio) serves the page's assets (``raptor/console/static``, shipped in the
package: no build step, no CDN) and one WebSocket, ``/ws``, that carries telemetry to the page
and commands back (:mod:`raptor.console.protocol`). The Zenoh side is :class:`~raptor.console.
hub.Hub`. Both run under one TaskGroup on one event loop.

Safety and security:

* Bound to 127.0.0.1 by default. Bound to any other address, the console requires a token
  (generated and printed at start, or read from ``--token-file``): the page's URL carries it
  (``/?token=…``) and the WebSocket is refused (HTTP 403) without it. It also needs a
  ``--config`` whose ``[link]`` authenticates to Zenoh (``[link.auth]`` or ``[link.tls]``).
* A WebSocket whose ``Origin`` is not this server is refused: another web site open in the
  operator's browser must not be able to drive the robot through it.
* ``--read-only``: everything is shown, the controls are hidden, and ``command`` / ``upload``
  are refused (``unauthorised``) whatever the page sends.
* A bad message gets an ``error`` reply naming the field and changes nothing; each request runs
  in its own task, so a long planner request never delays an E-STOP.
* A page that cannot keep up loses its queued updates and gets a fresh snapshot instead
  (:data:`QUEUE_MAX`), so one slow phone costs the others nothing.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import hmac
import ipaddress
import logging
import secrets
import sys
from importlib import resources
from typing import TYPE_CHECKING, Any

from raptor.errors import UsageError

if TYPE_CHECKING:
    from aiohttp import web

    from raptor.console.hub import Hub

log = logging.getLogger(__name__)

DEFAULT_PORT = 8080
QUEUE_MAX = 400
_RESYNC = "resync"
CSP = ("default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'; "
       "connect-src 'self' ws: wss:; frame-ancestors 'none'")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from raptor.link.cli_common import add_link_arguments

    p.add_argument("--bind", default="127.0.0.1", metavar="ADDR",
                   help="address to serve the page on (default 127.0.0.1; any other needs a "
                        "token and Zenoh authentication)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT,
                   help=f"TCP port of the page (default {DEFAULT_PORT}; 0 picks a free one)")
    p.add_argument("--read-only", action="store_true",
                   help="show everything, hide the controls and refuse commands")
    p.add_argument("--plan", action="append", default=[], metavar="FILE",
                   help="a plan file the robot may be driving (repeatable; read again when it "
                        "changes) - gives the camera footprint for the covered area")
    p.add_argument("--token-file", metavar="FILE",
                   help="read the page token from FILE instead of generating one")
    p.add_argument("--coverage-resolution", type=float, default=0.02, metavar="M",
                   help="cell size of the live coverage raster in metres (default 0.02)")
    add_link_arguments(p, listen=False, connect=True)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Client:
    """One connected page: its socket, its outgoing queue and what it follows."""

    def __init__(self, ws: web.WebSocketResponse, may_command: bool) -> None:
        self.ws = ws
        self.may_command = may_command
        self.robot: str | None = None
        self.queue: asyncio.Queue[str] = asyncio.Queue()
        self.plan_doc: dict[str, Any] | None = None
        self.members: dict[int, dict[str, Any]] = {}
        self.planning = False
        self.dropped = 0
        #: this page's requests in flight; cancelled when the page goes
        self.tasks: set[asyncio.Task] = set()

    def spawn(self, tg: asyncio.TaskGroup, coro) -> None:
        task = tg.create_task(coro)
        self.tasks.add(task)
        task.add_done_callback(self.tasks.discard)

    def offer(self, text: str) -> None:
        if self.queue.qsize() >= QUEUE_MAX:
            self.dropped += self.queue.qsize()
            while not self.queue.empty():
                self.queue.get_nowait()
            self.queue.put_nowait(_RESYNC)
            return
        self.queue.put_nowait(text)


class Console:
    """The web side: routes page messages to the hub and hub messages to the pages."""

    def __init__(self, hub: Hub, *, read_only: bool = False, token: str | None = None) -> None:
        self.hub = hub
        self.read_only = read_only
        self.token = token
        self.clients: set[Client] = set()
        self.bad_messages = 0
        hub.emit = self.deliver

    # ---- the aiohttp application ---------------------------------------------------------------

    def app(self) -> web.Application:
        from aiohttp import web

        app = web.Application()
        app.on_response_prepare.append(_security_headers)
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/static/{name}", self._static)
        return app

    @staticmethod
    def _asset(name: str) -> bytes | None:
        if name not in ("index.html", "app.js", "style.css"):
            return None
        return resources.files("raptor.console").joinpath("static", name).read_bytes()

    async def _index(self, request: web.Request) -> web.Response:
        from aiohttp import web

        return web.Response(body=self._asset("index.html"), content_type="text/html",
                            charset="utf-8")

    async def _static(self, request: web.Request) -> web.Response:
        from aiohttp import web

        name = request.match_info["name"]
        body = self._asset(name)
        if body is None:
            raise web.HTTPNotFound()
        kind = "application/javascript" if name.endswith(".js") else "text/css"
        return web.Response(body=body, content_type=kind, charset="utf-8")

    def check_access(self, request: web.Request) -> str | None:
        """Why this WebSocket request is refused, or None."""
        origin = request.headers.get("Origin")
        if origin is not None and origin not in (f"http://{request.host}",
                                                 f"https://{request.host}"):
            return f"origin {origin!r} is not this console"
        if self.token is not None:
            given = request.query.get("token", "")
            if not hmac.compare_digest(given.encode(), self.token.encode()):
                return "a valid token is needed (the URL printed at start)"
        return None

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        from aiohttp import WSMsgType, web

        from raptor.console import protocol
        from raptor.console.protocol import MAX_MESSAGE_BYTES

        refusal = self.check_access(request)
        if refusal is not None:
            log.warning("console: WebSocket from %s refused: %s", request.remote, refusal)
            raise web.HTTPForbidden(text=refusal)
        ws = web.WebSocketResponse(heartbeat=5.0, max_msg_size=4 * MAX_MESSAGE_BYTES)
        await ws.prepare(request)
        client = Client(ws, may_command=not self.read_only)
        self.clients.add(client)
        self._operator_presence()
        try:
            async with asyncio.TaskGroup() as tg:
                sender = tg.create_task(self._sender(client))
                self._greet(client)
                async for msg in ws:
                    if msg.type in (WSMsgType.TEXT, WSMsgType.BINARY):
                        try:
                            self.handle(client, msg.data, tg)
                        except Exception as exc:  # a bug here must not drop the operator
                            log.exception("console: message not handled")
                            self.send(client, protocol.error(f"{type(exc).__name__}: {exc}",
                                                             None, "internal"))
                    elif msg.type == WSMsgType.ERROR:
                        break
                sender.cancel()
                for task in list(client.tasks):  # nobody is left to read their answers
                    task.cancel()
        finally:
            self.clients.discard(client)
            self._operator_presence()
        return ws

    async def _sender(self, client: Client) -> None:
        with contextlib.suppress(ConnectionError, RuntimeError):
            while True:
                text = await client.queue.get()
                if text is _RESYNC:
                    self._greet(client)
                    continue
                await client.ws.send_str(text)

    def _operator_presence(self) -> None:
        self.hub.want_operator(any(c.may_command for c in self.clients))

    # ---- to the pages ------------------------------------------------------------------------

    def _now(self) -> float:
        return asyncio.get_running_loop().time()

    def send(self, client: Client, msg: dict[str, Any]) -> None:
        from raptor.console.protocol import dumps

        client.offer(dumps(msg))

    def _greet(self, client: Client) -> None:
        now = self._now()
        self.send(client, {"type": "hello", "read_only": not client.may_command,
                           "prefix": self.hub.prefix, "dropped": client.dropped})
        self.send(client, self.hub.link_message(now))
        self.send(client, self.hub.robots_message(now))
        if client.robot is not None:
            self.send(client, self.hub.snapshot(client.robot, now))

    def deliver(self, robot: str | None, msg: dict[str, Any]) -> None:
        """From the hub: to every page (robot None) or to those following ``robot``."""
        from raptor.console.protocol import dumps

        text = None
        for client in list(self.clients):
            if robot is None or client.robot == robot:
                text = text or dumps(msg)
                client.offer(text)

    # ---- from the pages ------------------------------------------------------------------------

    def handle(self, client: Client, data: str | bytes, tg: asyncio.TaskGroup) -> None:
        """One page message: answered at once, or by a task of the connection's TaskGroup."""
        from raptor.console import protocol

        try:
            req = protocol.parse(data)
            if req.type in protocol.MUTATING and not client.may_command:
                raise protocol.BadMessage("this console is read-only: commands are refused",
                                          req.id)
        except protocol.BadMessage as exc:
            self.bad_messages += 1
            code = "unauthorised" if "read-only" in exc.reason else exc.code
            self.send(client, protocol.error(exc.reason, exc.msg_id, code))
            return
        if req.type == "ping":
            self.send(client, {"type": "pong", "id": req.id})
        elif req.type == "select":
            client.robot = req.robot
            self.send(client, self.hub.snapshot(req.robot, self._now()))
        elif req.type == "command":
            client.spawn(tg, self._command(client, req.id, req.robot, req.verb, req.args))
        elif req.type == "plan":
            if client.planning:
                self.send(client, protocol.error("a plan is already being computed for this "
                                                 "page; wait for it", req.id, "busy"))
                return
            client.planning = True
            client.spawn(tg, self._plan(client, req.id, req.args))
        elif req.type == "design":
            client.spawn(tg, self._design(client, req.id, req.index))
        elif req.type == "upload":
            client.spawn(tg, self._upload(client, req.id, req.robot, req.index))

    async def _command(self, client: Client, msg_id: int | None, robot: str, verb: str,
                       args: dict[str, Any]) -> None:
        from raptor.console import protocol
        from raptor.link.errors import LinkError, RemoteError

        try:
            result = await self.hub.command(robot, verb, args)
            msg = protocol.reply_ok(msg_id, verb, robot, result)
        except RemoteError as exc:
            msg = protocol.reply_error(msg_id, verb, robot, exc.code, exc.reason)
        except LinkError as exc:
            msg = protocol.reply_error(msg_id, verb, robot, "unreachable", str(exc))
        except Exception as exc:
            log.exception("console: %s %s failed", robot, verb)
            msg = protocol.reply_error(msg_id, verb, robot, "internal",
                                       f"{type(exc).__name__}: {exc}")
        log.info("console: %s %s -> %s", robot, verb,
                 "ok" if msg["ok"] else msg["error"]["code"])
        self.send(client, msg)

    async def _plan(self, client: Client, msg_id: int | None, request: dict[str, Any]) -> None:
        from raptor.console import designs, protocol
        from raptor.link.errors import LinkError, RemoteError

        def progress(fraction: float) -> None:
            self.send(client, {"type": "progress", "id": msg_id, "fraction": fraction})

        try:
            doc = await self.hub.plan(request, progress)
            client.plan_doc, client.members = doc, {}
            front = designs.front_of(doc)
            selected = (doc.get("selection") or {}).get("index", 0)
            member = await self._member(client, selected if front else 0)
            self.send(client, {"type": "plan-result", "id": msg_id, "model": doc.get("model"),
                               "bed": doc.get("bed"), "selected": selected,
                               "front": [{"design": m.get("design"),
                                          "objectives": m.get("objectives")} for m in front],
                               "algorithm": doc.get("algorithm"), **member})
        except RemoteError as exc:
            self.send(client, protocol.error(f"planner refused: {exc.reason}", msg_id, exc.code))
        except LinkError as exc:
            self.send(client, protocol.error(str(exc), msg_id, "unreachable"))
        except Exception as exc:
            log.exception("console: planning failed")
            self.send(client, protocol.error(f"{type(exc).__name__}: {exc}", msg_id, "internal"))
        finally:
            client.planning = False

    async def _member(self, client: Client, index: int) -> dict[str, Any]:
        """Front member ``index`` of the page's last plan: its plan and predicted coverage."""
        from raptor.console import designs

        assert client.plan_doc is not None
        doc = client.plan_doc

        def build() -> dict[str, Any]:
            plan = designs.member_plan(doc, index)
            return {"plan_doc": plan,
                    "coverage": designs.predicted_coverage(plan, self.hub.resolution_m)}

        built = await asyncio.to_thread(build)
        client.members[index] = built["plan_doc"]
        return {"index": index, "plan": designs.summary(built["plan_doc"]),
                "coverage": built["coverage"]}

    async def _design(self, client: Client, msg_id: int | None, index: int) -> None:
        from raptor.console import protocol
        from raptor.errors import PlanError

        if client.plan_doc is None:
            self.send(client, protocol.error("no plan yet: ask the planner first", msg_id,
                                             "not-found"))
            return
        try:
            self.send(client, {"type": "design-result", "id": msg_id,
                               **await self._member(client, index)})
        except PlanError as exc:
            self.send(client, protocol.error(str(exc), msg_id))
        except Exception as exc:
            log.exception("console: design %d failed", index)
            self.send(client, protocol.error(f"{type(exc).__name__}: {exc}", msg_id, "internal"))

    async def _upload(self, client: Client, msg_id: int | None, robot: str, index: int) -> None:
        from raptor.console import protocol

        doc = client.members.get(index)
        if doc is None:
            self.send(client, protocol.reply_error(
                msg_id, "plan", robot, "not-found",
                f"design {index} has not been looked at on this page (click it first)"))
            return
        self.hub.plans.add(doc)
        await self._command(client, msg_id, robot, "plan", {"plan": doc})


async def _security_headers(request: web.Request, response: web.StreamResponse) -> None:
    response.headers.setdefault("Content-Security-Policy", CSP)
    response.headers.setdefault("X-Content-Type-Options", "nosniff")
    response.headers.setdefault("Referrer-Policy", "no-referrer")
    response.headers.setdefault("Cache-Control", "no-store")


# ---- the command ---------------------------------------------------------------------------------

def _token(args: argparse.Namespace) -> str | None:
    if args.token_file:
        try:
            with open(args.token_file) as f:
                token = f.read().strip()
        except OSError as exc:
            raise UsageError("--token-file", f"cannot read {args.token_file}: "
                             f"{exc.strerror}") from exc
        if len(token) < 16:
            raise UsageError("--token-file", "the token must be at least 16 characters")
        return token
    if is_loopback(args.bind):
        return None
    return secrets.token_urlsafe(18)


def _settings(args: argparse.Namespace):
    from raptor.link.cli_common import DEFAULT_ENDPOINT, settings_from_args
    from raptor.link.config import Mode

    settings, prefix = settings_from_args(args, Mode.CLIENT, default_connect=(DEFAULT_ENDPOINT,))
    if not is_loopback(args.bind) and settings.auth is None and settings.tls is None:
        raise UsageError("--bind", f"serving on {args.bind} (beyond loopback) needs --config "
                         "with a [link.auth] or [link.tls] table: the console must "
                         "authenticate to the robots' Zenoh link")
    return settings, prefix


def _check_plan_files(paths: list[str]) -> list[str]:
    """A ``--plan`` file that exists must be a plan (refused before serving, one line); one
    that does not exist yet is allowed — it is read when it appears (a demo writes it later).
    Returns those."""
    import json
    from pathlib import Path

    from raptor.errors import PlanError
    from raptor.plan import plan_from_json

    missing = []
    for path in paths:
        try:
            text = Path(path).read_text()
        except FileNotFoundError:
            missing.append(path)
            continue
        except OSError as exc:
            raise UsageError("--plan", f"cannot read {path}: {exc.strerror}") from exc
        except UnicodeDecodeError as exc:
            raise UsageError("--plan", f"{path} is not a plan: not UTF-8 text") from exc
        try:
            doc = json.loads(text)
        except ValueError as exc:
            raise UsageError("--plan", f"{path} is not JSON ({exc}); give a plan written by "
                             "raptor plan --out") from exc
        try:
            plan_from_json(doc)
        except PlanError as exc:
            raise UsageError("--plan", f"{path} is not a plan: {exc}") from exc
    return missing


def run(args: argparse.Namespace) -> int:
    if not 0 <= args.port <= 65535:
        raise UsageError("--port", f"must be in [0, 65535], got {args.port}")
    if not 0.005 <= args.coverage_resolution <= 0.5:
        raise UsageError("--coverage-resolution",
                         f"must be in [0.005, 0.5] m, got {args.coverage_resolution:g}")
    try:
        ipaddress.ip_address(args.bind)
    except ValueError:
        if args.bind != "localhost":
            raise UsageError("--bind", f"must be an IP address, got {args.bind!r}") from None
    missing_plans = _check_plan_files(args.plan)
    settings, prefix = _settings(args)
    token = _token(args)
    if not is_loopback(args.bind) and token is None:
        raise UsageError("--token-file", "needed beyond loopback")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for path in missing_plans:
        log.info("console: plan %s does not exist yet; it is read when it appears", path)
    from raptor.console.hub import Hub, PlanLibrary

    hub = Hub(settings, prefix, PlanLibrary(tuple(args.plan)), args.coverage_resolution)
    console = Console(hub, read_only=args.read_only, token=token)
    from raptor.interrupt import run_interruptible

    return run_interruptible(serve(console, args.bind, args.port))


async def serve(console: Console, host: str, port: int,
                started: asyncio.Future | None = None) -> int:
    """Serve until cancelled (``run`` cancels it on SIGTERM/SIGINT); ``started`` gets the
    page's URL."""
    from aiohttp import web

    runner = web.AppRunner(console.app(), access_log=None, handle_signals=False)
    await runner.setup()
    try:
        site = web.TCPSite(runner, host, port)
        try:
            await site.start()
        except OSError as exc:
            print(f"raptor console: cannot serve on {host}:{port}: {exc.strerror}",
                  file=sys.stderr)
            return 3
        bound = runner.addresses[0][1] if runner.addresses else port
        url = url_of(host, bound, console.token)
        print(f"console {url}", flush=True)
        if console.read_only:
            print("read-only: the page shows everything and refuses commands", flush=True)
        if started is not None and not started.done():
            started.set_result(url)
        with contextlib.suppress(asyncio.CancelledError):
            await console.hub.run()
        return 0
    finally:
        for client in list(console.clients):
            with contextlib.suppress(Exception):
                await client.ws.close()
        await runner.cleanup()


def url_of(host: str, port: int, token: str | None) -> str:
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/" + (f"?token={token}" if token else "")
