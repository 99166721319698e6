"""The robot's side of the Zenoh link: telemetry out, operator commands in.

The runtime builds it with :func:`make_robot_link` from its ``[link]`` config and runs
``await link.run(handler)`` under its TaskGroup; the control loop calls the ``publish_*``
methods (the runtime's ``TelemetrySink``).

Contracts:

* **Publishing never blocks the control loop.** ``publish_*`` encode and hand the sample to
  Zenoh with congestion control ``DROP``: with no subscriber the sample goes nowhere, and a slow
  subscriber loses samples rather than stalling the caller. They never raise; failures are
  counted in :class:`LinkStats` (added to every telemetry message as ``link``).
* **Commands run on the event loop, and no Python runs per query anywhere else.** The
  queryable on ``<robot>/cmd/*`` queues each query inside Zenoh (a ring of :data:`QUERY_QUEUE`;
  when it is full the oldest is dropped unanswered, by Zenoh, in Rust). Every
  :data:`QUERY_POLL_S` the link's task takes up to :data:`QUERIES_PER_POLL` of them on the loop:
  beyond :data:`COMMAND_RATE_PER_S` a command is answered ``busy`` at once, and beyond
  :data:`BUSY_RATE_PER_S` more it is left in the queue (a flood's excess ends unanswered, at no
  cost to the loop); the commands within the budget are started one per loop iteration, each
  as a task in the link's TaskGroup that decodes it strictly, calls
  ``handler.handle_command(verb, args)`` and replies ``ok`` with the handler's result, or an
  error with a code: ``bad-request`` (malformed JSON, unknown field, wrong type — caught here
  before the runtime sees it), or the code of the handler's ``CommandError``
  (``invalid-state``, ``not-found``, …), or ``internal``. Why not a callback: zenoh-python runs
  a callback in a Python thread of its own, which takes the GIL for every query (for the
  callback, again after the reply and after the drop); under a flood the control loop then waits
  for the GIL on its wake-ups — on a busy host behind a thread the OS has preempted.
* **An e-stop has its own queue.** A second queryable on ``<robot>/cmd/estop`` (Zenoh delivers
  an e-stop query to both; each side leaves the other's queries alone) is emptied first at
  every poll and never limited, so no flood of other commands can delay it by more than a poll
  or push it out of a full queue.
* ``start`` with ``plan_request`` asks the planner service for the plan first, then starts it.
* :meth:`ZenohRobotLink.ask_replan` asks the planner service's ``planner/replan`` for the rest
  of a blocked robot's plan, from the runtime's replan worker thread (a blocking query).
* **Zenoh's threads run at the lowest priority** (:mod:`raptor.link.priority`): a flood's
  network work takes the CPU the loop leaves, not the loop's.
* **Presence and link loss.** The link holds the liveliness token ``<robot>/alive`` while it
  runs. Watching operators hold ``<robot>/operator/<id>`` tokens; when the last one vanishes the
  configured policy applies: ``continue`` (default; counted) or ``pause`` (the mission pauses
  with reason ``operator link lost``).
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections import deque
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

from raptor.link import codec
from raptor.link.client import NoReply, ask, ask_blocking, hand_over
from raptor.link.config import ZenohSettings, open_session_async, settings_from_link_config
from raptor.link.errors import CodecError, LinkError, LinkUnreachable, RemoteError
from raptor.link.keys import VERBS, RobotKeys, planner_plan, planner_replan
from raptor.link.priority import ZENOH_NICE, lower_new_threads, thread_ids
from raptor.runtime.api import CommandError, ErrorCode, LinkLossPolicy

if TYPE_CHECKING:
    import zenoh

    from raptor.runtime.api import CommandHandler, LinkConfig

log = logging.getLogger(__name__)

#: A full queue makes a DROP publication wait this long before dropping (Zenoh's default 1 ms).
DROP_WAIT_US = 50
#: A command the handler has not answered after this long is answered ``internal``.
HANDLER_TIMEOUT_S = 10.0
PLANNER_TIMEOUT_S = 300.0
#: Commands per second (and burst) the link hands to the runtime; beyond that it answers
#: ``busy`` without running the handler. E-stop is never limited. The burst is small: every
#: command is handled on the loop (a status reply is built there), and 50 at once made ticks
#: late on a loaded host (``python -m tools.bench.link burst``).
COMMAND_RATE_PER_S = 50.0
COMMAND_BURST = 10.0
#: ``busy`` replies per second (and burst) beyond the commands; queries beyond both are left in
#: Zenoh's queue, whose oldest end unanswered when it is full. A reply is a call into Zenoh from
#: the loop's thread (≈ 30 µs, and it can wait on Zenoh's own threads): a flood must not make
#: the loop pay one per query.
BUSY_RATE_PER_S = 50.0
BUSY_BURST = 50.0
#: How often (loop seconds) the loop takes the queries Zenoh has queued: an e-stop waits at
#: most this long before its handler runs.
QUERY_POLL_S = 0.005
#: Queries taken per poll: bounds what one poll costs the loop (a busy reply is ≈ 20 µs).
QUERIES_PER_POLL = 32
#: Queries Zenoh holds between polls; a flood beyond it loses its oldest queries unanswered
#: (the client's query just ends), at no cost to this process's Python.
QUERY_QUEUE = 256
#: E-stop queries Zenoh holds between polls (their own queue; all are taken at every poll).
ESTOP_QUEUE = 16


class CommandBudget:
    """A token bucket (``now_s`` is the caller's clock; used on the event loop only)."""

    def __init__(self, rate_per_s: float = COMMAND_RATE_PER_S,
                 burst: float = COMMAND_BURST) -> None:
        self.rate_per_s, self.burst = rate_per_s, burst
        self._tokens = burst
        self._t_s: float | None = None

    def ready(self, now_s: float) -> bool:
        """Whether :meth:`take` would succeed now."""
        if self._t_s is not None:
            self._tokens = min(self.burst, self._tokens + (now_s - self._t_s) * self.rate_per_s)
        self._t_s = now_s
        return self._tokens >= 1.0

    def take(self, now_s: float) -> bool:
        if not self.ready(now_s):
            return False
        self._tokens -= 1.0
        return True


@dataclass
class LinkStats:
    published: int = 0
    not_running: int = 0
    publish_errors: int = 0
    commands: int = 0
    command_errors: int = 0
    bad_requests: int = 0
    busy: int = 0
    operators: int = 0
    link_losses: int = 0


class ZenohRobotLink:
    """Implements the runtime's ``RobotLink`` (``run(handler)`` plus the ``publish_*`` sink)."""

    def __init__(self, keys: RobotKeys, settings: ZenohSettings,
                 link_loss: LinkLossPolicy | str = LinkLossPolicy.CONTINUE,
                 planner_timeout_s: float = PLANNER_TIMEOUT_S) -> None:
        self.keys = keys
        self.settings = (settings if settings.drop_wait_us is not None
                         else replace(settings, drop_wait_us=DROP_WAIT_US))
        self.link_loss = LinkLossPolicy(str(getattr(link_loss, "value", link_loss)))
        self.planner_timeout_s = planner_timeout_s
        self.stats = LinkStats()
        self.budget = CommandBudget()
        self.busy_budget = CommandBudget(BUSY_RATE_PER_S, BUSY_BURST)
        self.session: zenoh.Session | None = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._seq = dict.fromkeys(("pose", "state", "health", "telemetry", "obstacle"), 0)
        self._operators: set[str] = set()
        self._tg: asyncio.TaskGroup | None = None
        self._handler: CommandHandler | None = None
        self._waiting: deque[tuple[zenoh.Query, str, bytes]] = deque()
        self._busy_reply: tuple[float, bytes] = (math.nan, b"")
        #: Set once everything is declared (tests and benchmarks wait on it).
        self.ready = asyncio.Event()

    # ---- the telemetry sink (called from the control loop; returns at once, never raises) ----

    def publish_pose(self, pose: dict[str, Any]) -> None:
        self._publish("pose", pose)

    def publish_state(self, state: dict[str, Any]) -> None:
        self._publish("state", state)

    def publish_health(self, health: dict[str, Any]) -> None:
        self._publish("health", health)

    def publish_telemetry(self, telemetry: dict[str, Any]) -> None:
        self._publish("telemetry", {**telemetry, "link": asdict(self.stats)})

    def publish_obstacle(self, obstacle: dict[str, Any]) -> None:
        self._publish("obstacle", obstacle)

    def _publish(self, topic: str, fields: dict[str, Any]) -> None:
        pub = self._publishers.get(topic)
        if pub is None:
            self.stats.not_running += 1
            return
        try:
            seq = self._seq[topic]
            self._seq[topic] = seq + 1
            pub.put(codec.encode_message(topic, self.keys.robot, seq, fields))
            self.stats.published += 1
        except Exception as exc:
            self.stats.publish_errors += 1
            if self.stats.publish_errors == 1:
                log.warning("%s: cannot publish %s: %r", self.keys.robot, topic, exc)

    # ---- the link's task ---------------------------------------------------------------------

    async def run(self, handler: CommandHandler) -> None:
        """Serve until cancelled; the session is closed on the way out."""
        import zenoh

        loop = asyncio.get_running_loop()
        before = thread_ids()
        session = await open_session_async(self.settings)
        self.session = session
        log.debug("%s: %d Zenoh threads at nice %d", self.keys.robot,
                  lower_new_threads(before), ZENOH_NICE)
        declared: list[Any] = []
        try:
            async with asyncio.TaskGroup() as tg:
                self._tg, self._handler = tg, handler
                for topic in self._seq:
                    key = self.keys.obstacle if topic == "obstacle" else self.keys.topic(topic)
                    self._publishers[topic] = session.declare_publisher(
                        key, congestion_control=zenoh.CongestionControl.DROP, express=True)
                declared += self._publishers.values()
                # the e-stop's first: from the moment commands are served, it is
                estops = session.declare_queryable(
                    self.keys.cmd("estop"), zenoh.handlers.RingChannel(ESTOP_QUEUE))
                commands = session.declare_queryable(
                    self.keys.cmd_all, zenoh.handlers.RingChannel(QUERY_QUEUE))
                declared += [estops, commands]
                tg.create_task(self._take_queries(commands, estops))
                declared.append(session.liveliness().declare_subscriber(
                    self.keys.operators, lambda s: self._on_operator_sample(loop, s),
                    history=True))
                declared.append(session.liveliness().declare_token(self.keys.alive))
                self._log_reachability()
                self.ready.set()
                await loop.create_future()
        finally:
            self.ready.clear()
            self._publishers = {}
            self._tg = self._handler = None
            while self._waiting:
                self._waiting.popleft()[0].drop()
            for entity in reversed(declared):
                try:
                    entity.undeclare()
                except Exception as exc:
                    log.debug("undeclare: %r", exc)
            session.close()
            self.session = None

    def _log_reachability(self) -> None:
        """Say where operators can reach this robot — or, loudly, that nothing can."""
        s = self.settings
        if not (s.listen or s.connect):
            log.warning("%s: link up but unreachable: [link] has no listen or connect "
                        "endpoint, so no operator, planner or router can reach this robot "
                        "(add e.g. listen = [\"tcp/127.0.0.1:7447\"])", self.keys.robot)
            return
        where = [f"listening on {', '.join(s.listen)}"] if s.listen else []
        where += [f"connecting to {', '.join(s.connect)}"] if s.connect else []
        log.info("%s: link up (%s, %s); commands on %s", self.keys.robot, s.mode.value,
                 "; ".join(where), self.keys.cmd_all)

    # ---- commands ----------------------------------------------------------------------------

    async def _take_queries(self, commands: zenoh.Queryable[zenoh.Handler[zenoh.Query]],
                            estops: zenoh.Queryable[zenoh.Handler[zenoh.Query]]) -> None:
        """Every :data:`QUERY_POLL_S`: start every queued e-stop, then take up to
        :data:`QUERIES_PER_POLL` other queries while one of the budgets allows — those within
        the command budget queue for :meth:`_pump`, the others are answered ``busy`` right
        here; the rest wait in Zenoh's queue."""
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(QUERY_POLL_S)
            now_s = loop.time()
            while (query := estops.try_recv()) is not None:
                key = str(query.key_expr)
                if self.keys.verb_of(key) == "estop":
                    self._start(query, key, _payload(query))
                else:  # a wildcard such as <robot>/cmd/*: the other queryable answers it
                    query.drop()
            for _ in range(QUERIES_PER_POLL):
                if not (self.budget.ready(now_s) or self.busy_budget.ready(now_s)):
                    break
                if (query := commands.try_recv()) is None:
                    break
                self._on_command(query, now_s)

    def _on_command(self, query: zenoh.Query, now_s: float) -> None:
        key = str(query.key_expr)
        if self.keys.verb_of(key) == "estop":  # the e-stop queryable answers it
            query.drop()
        elif not self.budget.take(now_s):
            self.busy_budget.take(now_s)
            self.stats.busy += 1
            try:
                query.reply(key, self._busy_body())
            except Exception as exc:
                log.debug("busy reply not sent: %r", exc)
            finally:
                query.drop()
        else:
            self._waiting.append((query, key, _payload(query)))
            if len(self._waiting) == 1:
                asyncio.get_running_loop().call_soon(self._pump)

    def _busy_body(self) -> bytes:
        """The ``busy`` reply, encoded once per budget (a flood gets hundreds a second)."""
        rate, body = self._busy_reply
        if rate != self.budget.rate_per_s:
            rate = self.budget.rate_per_s
            body = codec.encode_error("busy", f"more than {rate:g} commands/s; try again")
            self._busy_reply = (rate, body)
        return body

    def _pump(self) -> None:
        if self._waiting:
            self._start(*self._waiting.popleft())
        if self._waiting:
            asyncio.get_running_loop().call_soon(self._pump)

    def _start(self, query: zenoh.Query, key: str, payload: bytes) -> None:
        try:
            if self._tg is None:
                raise RuntimeError("link stopped")
            self._tg.create_task(self._serve(query, key, payload))
        except RuntimeError:
            query.drop()

    async def _serve(self, query: zenoh.Query, key: str, payload: bytes) -> None:
        verb = self.keys.verb_of(key)
        self.stats.commands += 1
        try:
            body = codec.encode_ok(await self._command(verb, payload))
        except CodecError as exc:
            self.stats.bad_requests += 1
            body = codec.encode_error(exc.code, exc.reason)
        except CommandError as exc:
            self.stats.command_errors += 1
            body = codec.encode_error(exc.code.value, exc.reason)
            log.info("%s: %s refused: %s", self.keys.robot, verb, exc)
        except TimeoutError:
            self.stats.command_errors += 1
            body = codec.encode_error(ErrorCode.INTERNAL.value,
                                      f"{verb}: the runtime did not answer within "
                                      f"{HANDLER_TIMEOUT_S:g} s")
            log.warning("%s: %s timed out in the runtime", self.keys.robot, verb)
        except Exception as exc:
            self.stats.command_errors += 1
            body = codec.encode_error(ErrorCode.INTERNAL.value, f"{type(exc).__name__}: {exc}")
            log.warning("%s: %s failed: %r", self.keys.robot, verb, exc)
        try:
            # a wildcard query (raptor/*/cmd/status) is answered on this robot's own key
            query.reply(self.keys.cmd(verb) if verb in VERBS else query.key_expr, body)
        except Exception as exc:
            log.info("%s: reply to %s not sent: %r", self.keys.robot, key, exc)
        finally:
            query.drop()

    async def _command(self, verb: str | None, payload: bytes) -> dict[str, Any]:
        if verb is None:
            raise CommandError(ErrorCode.NOT_FOUND, "the query's key names no single command "
                               f"(end it with one of: {', '.join(VERBS)})")
        if verb not in VERBS:
            raise CommandError(ErrorCode.NOT_FOUND,
                               f"unknown command {verb!r:.40} (known: {', '.join(VERBS)})")
        args = codec.decode_request(verb, payload)
        if verb == "start" and "plan_request" in args:
            args = await self._plan_for_start(args)
        assert self._handler is not None
        async with asyncio.timeout(HANDLER_TIMEOUT_S):
            result = await self._handler.handle_command(verb, args)
        if not isinstance(result, dict):
            raise CommandError(ErrorCode.INTERNAL,
                               f"{verb}: the runtime returned {type(result).__name__}")
        return result

    async def _plan_for_start(self, args: dict[str, Any]) -> dict[str, Any]:
        """Ask the planner service for the plan, then start with it."""
        assert self.session is not None
        request = args.pop("plan_request")
        try:
            plan = await ask(self.session, planner_plan(self.keys.prefix), codec.encode(request),
                             self.planner_timeout_s)
        except RemoteError as exc:
            code = ErrorCode.BAD_REQUEST if exc.code == "bad-request" else ErrorCode.INTERNAL
            raise CommandError(code, f"planner: {exc.reason}") from exc
        except NoReply as exc:
            key = planner_plan(self.keys.prefix)
            raise CommandError(ErrorCode.INTERNAL, (
                f"planner: no planner answered on {key} (is `raptor planner serve` running "
                "and connected to this robot or its router?)" if not exc.served else
                f"planner: no plan from {key} within {self.planner_timeout_s:g} s")) from exc
        except LinkError as exc:
            raise CommandError(ErrorCode.INTERNAL, f"planner: {exc}") from exc
        return {**args, "plan": plan}

    def ask_replan(self, request: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        """The planner service's replan (``planner/replan``) of ``request``, blocking (a worker
        thread calls it: :func:`raptor.runtime.blocked_replan.run_replan`); raises a
        :class:`LinkError` naming the key when no plan comes."""
        session = self.session
        key = planner_replan(self.keys.prefix)
        if session is None:
            raise LinkUnreachable(f"{key}: the robot's link is not running")
        try:
            return ask_blocking(session, key, codec.encode(request), timeout_s)
        except NoReply as exc:
            raise NoReply(f"no planner answered on {key}" if not exc.served else
                          f"no plan from {key} within {timeout_s:g} s", exc.served) from exc

    # ---- operators and link loss -------------------------------------------------------------

    def _on_operator_sample(self, loop: asyncio.AbstractEventLoop, sample: zenoh.Sample) -> None:
        import zenoh

        hand_over(loop, self._on_operator, str(sample.key_expr),
                  sample.kind == zenoh.SampleKind.PUT)

    def _on_operator(self, key: str, present: bool) -> None:
        had = bool(self._operators)
        (self._operators.add if present else self._operators.discard)(key)
        self.stats.operators = len(self._operators)
        if had and not self._operators:
            self.stats.link_losses += 1
            log.warning("%s: operator link lost (policy %s)", self.keys.robot, self.link_loss)
            if self.link_loss is LinkLossPolicy.PAUSE and self._tg is not None:
                self._tg.create_task(self._pause_on_loss())

    async def _pause_on_loss(self) -> None:
        assert self._handler is not None
        try:
            await self._handler.handle_command("pause", {"reason": "operator link lost"})
        except Exception as exc:
            log.info("%s: link-loss pause not applied: %s", self.keys.robot, exc)


def _payload(query: zenoh.Query) -> bytes:
    return query.payload.to_bytes() if query.payload is not None else b""


def make_robot_link(config: LinkConfig, source: str = "[link]") -> ZenohRobotLink:
    """The runtime's entry point: a link for its validated ``[link]`` config."""
    keys = RobotKeys(config.robot_name, config.prefix)
    return ZenohRobotLink(keys, settings_from_link_config(config, source),
                          link_loss=config.on_link_loss)
