"""The console's Zenoh side: every robot's publications and presence, commands, the planner.

One session (built by :func:`raptor.link.config.open_session_async`, so never Zenoh's defaults)
subscribes to ``<prefix>/*/{pose,state,health,telemetry,obstacle}`` and to the liveliness tokens
``<prefix>/*/alive``. Zenoh calls back in its own threads; the callbacks only copy the payload
and hand it over with ``loop.call_soon_threadsafe`` (:func:`raptor.link.client.hand_over`).
On the loop, each sample is decoded strictly (a bad one is counted and skipped) and folded into
that robot's :class:`RobotView` — latest messages, the driven trail and the live coverage —
and the resulting page message goes to :attr:`Hub.emit` (the web server's fan-out).

The session is a Zenoh *client* by default, like ``raptor ctl`` (a peer behind a router with
gossip off would not see the robots' liveliness); while nothing listens yet it is opened again
every :data:`OPEN_RETRY_S`, and once open Zenoh reconnects it by itself. The link is watched by
polling the session's peers and routers every :data:`LINK_POLL_S`: none means the link is lost
(``{"type": "link", "zenoh": false}``), shown on the page at once.
While pages that may command are connected, the console holds an operator liveliness token on
each online robot (``<robot>/operator/console-<pid>``), which is what the robot's link-loss
policy watches.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from raptor.console.coverage import Footprint, LiveCoverage
from raptor.link import codec
from raptor.link.client import NoReply, ask, hand_over
from raptor.link.errors import CodecError, LinkError, RemoteError
from raptor.link.keys import TOPICS, RobotKeys, all_alive, check_name, planner_plan

if TYPE_CHECKING:
    import zenoh

    from raptor.link.config import ZenohSettings

log = logging.getLogger(__name__)

LINK_POLL_S = 0.25
OPEN_RETRY_S = 1.0
TRAIL_MAX_POINTS = 20_000
TRAIL_STEP_M = 0.01
COMMAND_TIMEOUT_S = 3.0
#: Mission states from which a start at motion 0 is a new run (coverage starts again).
RESTING = frozenset({"idle", "done"})
PLANNER_TIMEOUT_S = 600.0
#: what the console subscribes to: the periodic topics and the obstacles a blocked robot marks
#: (each published once; the page also draws them from ``health.blocked.obstacles``)
CONSOLE_TOPICS = (*TOPICS, "obstacle")


def _number(value: object) -> float | None:
    """A JSON number (a bool is not one), else None."""
    return value if isinstance(value, int | float) and not isinstance(value, bool) else None


class PlanLibrary:
    """Plan documents by plan id: files named with ``--plan`` and plans uploaded from the page.

    Files are read again when they change, so ``--plan out/demo/plan.json`` works even when
    the demo writes the file after the console started.
    """

    def __init__(self, paths: tuple[str, ...] = ()) -> None:
        self.paths = tuple(Path(p) for p in paths)
        self._mtimes: dict[Path, float] = {}
        self.plans: dict[str, dict[str, Any]] = {}

    @staticmethod
    def plan_id(doc: dict[str, Any]) -> str:
        from raptor.plan import plan_from_json, plan_hash

        return plan_hash(plan_from_json(doc))

    def add(self, doc: dict[str, Any]) -> str:
        pid = self.plan_id(doc)
        self.plans[pid] = doc
        return pid

    def rescan(self) -> None:
        import json

        from raptor.errors import PlanError

        for path in self.paths:
            try:
                mtime = path.stat().st_mtime
            except OSError:
                continue
            if self._mtimes.get(path) == mtime:
                continue
            self._mtimes[path] = mtime
            try:
                self.add(json.loads(path.read_text()))
            except (OSError, ValueError, PlanError) as exc:
                log.warning("console: plan %s not usable: %s", path, exc)

    def get(self, pid: str) -> dict[str, Any] | None:
        if pid not in self.plans:
            self.rescan()
        return self.plans.get(pid)


@dataclass
class HubStats:
    samples: int = 0
    bad_samples: int = 0
    poses: int = 0


class RobotView:
    """What the console knows about one robot, and the page messages that change it."""

    def __init__(self, name: str, resolution_m: float) -> None:
        self.name = name
        self.resolution_m = resolution_m
        self.online: bool | None = None
        self.changed_at = 0.0
        self.latest: dict[str, dict[str, Any]] = {}
        self.seen_at: dict[str, float] = {}
        self.trail: deque[tuple[float, float]] = deque(maxlen=TRAIL_MAX_POINTS)
        self.plan_id: str | None = None
        self.plan: dict[str, Any] | None = None
        self.coverage: LiveCoverage | None = None
        self.coverage_note = "no plan yet"
        self.mission_state: str | None = None
        self.obstacles: dict[int, dict[str, Any]] = {}

    def on_obstacle(self, fields: dict[str, Any]) -> None:
        """An ``obstacle`` message: the keep-out it marked (by index; kept until the console
        ends — the robot keeps them across restarts too)."""
        ob = fields.get("obstacle")
        if isinstance(ob, dict) and isinstance(ob.get("index"), int):
            self.obstacles[ob["index"]] = ob

    def set_plan(self, pid: str | None, doc: dict[str, Any] | None,
                 restart: bool = False, missing: str = "") -> None:
        """A new plan, or a plan started again from its first motion: the trail and the
        coverage start again (a mission resumed from its journal keeps them). ``missing``:
        what became of asking the robot for a plan the console has no document for."""
        from raptor.console.designs import summary

        if restart or (pid != self.plan_id and self.plan_id is not None):
            self.trail.clear()
        self.plan_id = pid
        self.plan = summary(doc) if doc is not None else None
        footprint = Footprint.of_plan(doc) if doc is not None else None
        self.coverage = LiveCoverage(footprint, self.resolution_m) if footprint else None
        self.coverage_note = ("" if self.coverage is not None
                              else "no plan" if pid is None
                              else f"plan {pid} is unknown to the console{missing} (upload it "
                                   "from here or start the console with --plan FILE)"
                              if doc is None
                              else f"plan {pid} has no camera or design")

    def on_pose(self, fields: dict[str, Any]) -> dict[str, Any]:
        x, y, yaw = (_number(fields.get(k)) for k in ("x_m", "y_m", "yaw_rad"))
        point = cov = None
        if x is not None and y is not None and yaw is not None:
            if not self.trail or max(abs(x - self.trail[-1][0]),
                                     abs(y - self.trail[-1][1])) >= TRAIL_STEP_M:
                point = [round(x, 4), round(y, 4)]
                self.trail.append((point[0], point[1]))
            if self.coverage is not None:
                if fields.get("health") == "lost":
                    self.coverage.forget_last()
                else:
                    cov = self.coverage.add_pose(x, y, yaw)
        return {"type": "pose", "robot": self.name, "pose": fields, "trail": point,
                "cov": cov or [],
                "covered_fraction": None if self.coverage is None else self.coverage.fraction}

    def snapshot(self, now: float) -> dict[str, Any]:
        return {"type": "snapshot", "robot": self.name, "online": self.online,
                "online_changed_s": now - self.changed_at if self.online is not None else None,
                "latest": self.latest,
                "ages_s": {k: now - t for k, t in self.seen_at.items()},
                "trail": [list(p) for p in self.trail], "plan_id": self.plan_id,
                "plan": self.plan,
                "coverage": None if self.coverage is None else self.coverage.to_json(),
                "coverage_note": self.coverage_note,
                "obstacles": list(self.obstacles.values())}


class Hub:
    """Owns the Zenoh session while :meth:`run` runs (until cancelled)."""

    def __init__(self, settings: ZenohSettings, prefix: str = "raptor",
                 plans: PlanLibrary | None = None, resolution_m: float = 0.02,
                 command_timeout_s: float = COMMAND_TIMEOUT_S) -> None:
        self.settings = settings
        self.command_timeout_s = command_timeout_s
        self.prefix = prefix
        self.plans = plans or PlanLibrary()
        self.resolution_m = resolution_m
        self.views: dict[str, RobotView] = {}
        self.stats = HubStats()
        self.session: zenoh.Session | None = None
        self.zenoh_up = False
        self.zenoh_changed_at = 0.0
        #: Where page messages go: ``emit(robot or None, message)``; set by the web server.
        self.emit: Callable[[str | None, dict[str, Any]], None] = lambda robot, msg: None
        self.ready = asyncio.Event()
        self._want_operator = False
        self._tokens: dict[str, Any] = {}
        self._ident = f"console-{os.getpid()}"
        #: where the plan fetches run (:meth:`run`'s TaskGroup); None while not running
        self._tasks: asyncio.TaskGroup | None = None
        self._fetching: set[str] = set()
        #: plan id -> why the robot did not send it (it is not asked again)
        self._fetch_failed: dict[str, str] = {}

    # ---- running -------------------------------------------------------------------------

    async def run(self) -> None:
        import zenoh

        from raptor.link.config import open_session_async

        loop = asyncio.get_running_loop()
        self.zenoh_changed_at = loop.time()
        session = self.session = await self._open(open_session_async)
        entities: list[Any] = []
        try:
            for topic in CONSOLE_TOPICS:
                entities.append(session.declare_subscriber(
                    f"{self.prefix}/*/{topic}",
                    lambda s: hand_over(loop, self._on_sample, str(s.key_expr),
                                        s.payload.to_bytes())))
            entities.append(session.liveliness().declare_subscriber(
                all_alive(self.prefix),
                lambda s: hand_over(loop, self._on_alive, str(s.key_expr),
                                    s.kind == zenoh.SampleKind.PUT), history=True))
            async with asyncio.TaskGroup() as tasks:
                self._tasks = tasks
                self.ready.set()
                while True:
                    self._poll_link(loop.time())
                    await asyncio.sleep(LINK_POLL_S)
        finally:
            self._tasks = None
            self.ready.clear()
            for token in self._tokens.values():
                with contextlib.suppress(Exception):
                    token.undeclare()
            self._tokens.clear()
            for entity in reversed(entities):
                with contextlib.suppress(Exception):
                    entity.undeclare()
            session.close()
            self.session = None
            self.zenoh_up = False

    async def _open(self, opener) -> zenoh.Session:
        """Open the session, retrying every :data:`OPEN_RETRY_S` while nobody listens (a client
        session cannot open before its router or robot is up; the page shows the link lost)."""
        from raptor.link.errors import LinkUnreachable

        attempts = 0
        while True:
            try:
                return await opener(self.settings)
            except LinkUnreachable as exc:
                if attempts % 30 == 0:
                    log.warning("console: %s; retrying every %g s", exc, OPEN_RETRY_S)
                attempts += 1
                await asyncio.sleep(OPEN_RETRY_S)

    def _poll_link(self, now: float) -> None:
        assert self.session is not None
        info = self.session.info
        up = bool(info.peers_zid()) or bool(info.routers_zid())
        if up != self.zenoh_up:
            self.zenoh_up, self.zenoh_changed_at = up, now
            log.info("console: Zenoh link %s", "up" if up else "lost")
            self.emit(None, self.link_message(now))

    def link_message(self, now: float) -> dict[str, Any]:
        return {"type": "link", "zenoh": self.zenoh_up,
                "changed_s": now - self.zenoh_changed_at,
                "endpoints": list(self.settings.connect or self.settings.listen)}

    def robots_message(self, now: float) -> dict[str, Any]:
        return {"type": "robots", "robots": [
            {"name": v.name, "online": bool(v.online),
             "changed_s": now - v.changed_at,
             "state": v.latest.get("state", {}).get("state")}
            for v in sorted(self.views.values(), key=lambda v: v.name)]}

    def snapshot(self, name: str, now: float) -> dict[str, Any]:
        """A page's view of ``name``; a robot not seen yet gets an empty one (not kept, so a
        page cannot fill the robot list with names)."""
        view = self.views.get(name) or RobotView(name, self.resolution_m)
        return view.snapshot(now)

    def view(self, name: str) -> RobotView:
        v = self.views.get(name)
        if v is None:
            v = self.views[name] = RobotView(name, self.resolution_m)
        return v

    # ---- samples (on the loop) -------------------------------------------------------------

    def _robot_of(self, key: str, suffix: str) -> str | None:
        head = f"{self.prefix}/"
        if not (key.startswith(head) and key.endswith(f"/{suffix}")):
            return None
        name = key[len(head):-len(suffix) - 1]
        try:
            return check_name(name)
        except ValueError:
            return None

    def _on_sample(self, key: str, payload: bytes) -> None:
        self.stats.samples += 1
        kind = key.rsplit("/", 1)[-1]
        robot = self._robot_of(key, kind)
        try:
            msg = codec.decode_message(payload, kind)
            if robot is None or msg.robot != robot:
                raise CodecError("robot", f"{msg.robot!r:.40} published on {key!r:.80}")
        except CodecError as exc:
            self.stats.bad_samples += 1
            if self.stats.bad_samples in (1, 10, 100, 1000):
                log.warning("console: unreadable %s (%d so far): %s", key,
                            self.stats.bad_samples, exc)
            return
        now = asyncio.get_running_loop().time()
        view = self.view(robot)
        view.latest[kind], view.seen_at[kind] = msg.fields, now
        if kind == "pose":
            self.stats.poses += 1
            self.emit(robot, view.on_pose(msg.fields))
            return
        if kind == "obstacle":
            view.on_obstacle(msg.fields)
            self.emit(robot, {"type": "obstacle", "robot": robot, "obstacle": msg.fields,
                              "obstacles": list(view.obstacles.values())})
            return
        if kind == "state":
            pid = msg.fields.get("plan_id")
            pid = pid if isinstance(pid, str) else None
            state, before = msg.fields.get("state"), view.mission_state
            view.mission_state = state
            fresh = (before in RESTING and state not in RESTING and state is not None
                     and msg.fields.get("motion_index") == 0)
            if fresh or pid != view.plan_id or (pid is not None and view.plan is None
                                                and self.plans.get(pid) is not None):
                doc = self.plans.get(pid) if pid else None
                missing = "" if pid is None or doc is not None else self._ask_plan(robot, pid)
                view.set_plan(pid, doc, restart=fresh, missing=missing)
                self.emit(robot, view.snapshot(now))
                self.emit(None, self.robots_message(now))
                return
        self.emit(robot, {"type": kind, "robot": robot, kind: msg.fields,
                          "bad_samples": self.stats.bad_samples})

    def _on_alive(self, key: str, present: bool) -> None:
        robot = self._robot_of(key, "alive")
        if robot is None or robot == "planner":
            return
        now = asyncio.get_running_loop().time()
        view = self.view(robot)
        view.online, view.changed_at = present, now
        if not present and view.coverage is not None:
            view.coverage.forget_last()
        self._update_tokens()
        self.emit(None, self.robots_message(now))

    # ---- plans the robot made (a replan around an obstacle) -----------------------------------

    def _ask_plan(self, robot: str, pid: str) -> str:
        """Ask ``robot`` for plan ``pid`` (once per id, in the background); returns the coverage
        note's addition that says so."""
        if pid in self._fetch_failed:
            return f" and {robot} did not send it ({self._fetch_failed[pid]})"
        if pid not in self._fetching and self._tasks is not None:
            self._fetching.add(pid)
            self._tasks.create_task(self._fetch_plan(robot, pid))
        return f": asking {robot} for it"

    async def _fetch_plan(self, robot: str, pid: str) -> None:
        """``get-plan`` for ``pid``; on the reply the robot's view follows the plan (while it
        still names it). A failure is kept: that id is not asked for again."""
        from raptor.errors import PlanError

        why = ""
        try:
            result = await self.command(robot, "get-plan", {"plan_id": pid})
            doc = result.get("plan")
            if not isinstance(doc, dict):
                why = "its reply carries no plan"
            elif self.plans.add(doc) != pid:
                why = "it sent another plan"
        except RemoteError as exc:
            why = f"{exc.code}: {exc.reason}"
        except (LinkError, CodecError, PlanError) as exc:  # a CodecError: an id not sendable
            why = str(exc)
        finally:
            self._fetching.discard(pid)
        if why:
            self._fetch_failed[pid] = why[:200]
            log.warning("console: plan %s not fetched from %s: %s", pid, robot, why)
        view = self.views.get(robot)
        if view is None or view.plan_id != pid:
            return
        view.set_plan(pid, self.plans.get(pid), missing=self._ask_plan(robot, pid) if why
                      else "")
        now = asyncio.get_running_loop().time()
        self.emit(robot, view.snapshot(now))

    # ---- operator presence -------------------------------------------------------------------

    def want_operator(self, wanted: bool) -> None:
        self._want_operator = wanted
        self._update_tokens()

    def _update_tokens(self) -> None:
        if self.session is None:
            return
        wanted = {v.name for v in self.views.values() if v.online} if self._want_operator \
            else set()
        for name in set(self._tokens) - wanted:
            with contextlib.suppress(Exception):
                self._tokens.pop(name).undeclare()
        for name in wanted - set(self._tokens):
            key = RobotKeys(name, self.prefix).operator(self._ident)
            self._tokens[name] = self.session.liveliness().declare_token(key)

    # ---- asking ------------------------------------------------------------------------------

    async def command(self, robot: str, verb: str, args: dict[str, Any]) -> dict[str, Any]:
        """One ``cmd/<verb>`` query; raises RemoteError (refused) or LinkError (no answer)."""
        timeout_s = self.command_timeout_s
        if self.session is None:
            raise LinkError("the console has no Zenoh session (yet)")
        keys = RobotKeys(robot, self.prefix)
        try:
            return await ask(self.session, keys.cmd(verb), codec.encode_request(verb, args),
                             timeout_s)
        except NoReply as exc:
            view = self.views.get(robot)
            if view is not None and view.online:
                raise RemoteError("unauthorised", f"{robot} is online but did not answer "
                                  f"{verb}: this console's identity is not permitted to send "
                                  "it (access control)") from exc
            raise NoReply(f"robot {robot!r} is not reachable: no answer to {verb} within "
                          f"{timeout_s:g} s") from exc

    async def plan(self, request: dict[str, Any],
                   on_progress: Callable[[float], None]) -> dict[str, Any]:
        if self.session is None:
            raise LinkError("the console has no Zenoh session (yet)")
        try:
            return await ask(self.session, planner_plan(self.prefix), codec.encode(request),
                             PLANNER_TIMEOUT_S, on_progress)
        except NoReply as exc:
            raise NoReply(f"no planner answered on {planner_plan(self.prefix)} (is `raptor "
                          "planner serve` running?)") from exc
