"""Replay: a transport that serves a capture to the real drivers and checks what they send.

:class:`ReplayTransport` is a :class:`drivers.transport.Transport` the drivers cannot tell from a
real port. For its port it

* serves the recorded rx chunks in order, each released at its recorded loop time — but a chunk
  recorded after a tx (a reply) is not released before that tx has been reproduced: it comes at
  ``max(recorded time, time the tx was matched + the recorded tx→rx delay)``. So solicited replies
  stay causal, and unsolicited streams (the hedgehog) flow at their recorded times. Nothing comes
  before the port is opened; what was recorded between the recorded and the replayed open
  arrives at once when it opens;
* checks every byte written against the recorded tx byte stream (write boundaries need not match
  the recorded ones) and reports the first divergence — replay time, recorded time, port, byte
  offset, expected and got bytes — to the shared :class:`ReplaySession`. A matching write made
  earlier than recorded returns at the recorded time (a port may take time to accept bytes): a
  runtime that runs ahead of the recording — on a virtual loop it spends no time on what cost
  the recorded process time, e.g. under load — is held to the recorded timeline, so a reply
  released at its recorded time never overruns a timeout the driver started after writing;
* replays the port's life: a loss recorded while a read was waiting raises
  :class:`~drivers.transport.PortLost` from ``read`` at that point, a loss recorded on a write
  raises it from that write; after a loss, ``open()`` fails until half-way between the last
  recorded failure and the recorded successful reopen (so the jitter of a real-time recording
  does not flip an attempt made on the nominal schedule), then succeeds. The first open (and a
  reopen after the runtime's own close) always succeeds. A successful ``open()`` returns at its
  recorded time, not before: time the recorded process spent starting up (imports, config) costs
  nothing on a virtual loop, and this puts the replay back on the recorded timeline.

Only ``loop.time()`` and ``loop.call_at`` are used, so the same code runs on the virtual loop (as
fast as possible, deterministic: two replays give identical results) and on a real or scaled loop
(paced). Recorded time t maps to loop time ``t + offset``; the offset is fixed when the first
transport is first used, and is 0 on :meth:`ReplaySession.virtual_loop`, which starts at the
capture's start time.

Every recorded rx byte was read by the driver during the recording, so ``discard_input`` drops
nothing: a discard in the recording only ever dropped bytes that were never recorded.
"""

from __future__ import annotations

import asyncio
import bisect
import collections
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from drivers.transport import PortLost, Transport
from raptor.capture import format as fmt
from raptor.capture.reader import Capture, read_capture
from raptor.clock import VirtualEventLoop
from raptor.errors import RaptorError

#: An error recorded this soon after a tx was raised by that write (the tap stamps both within
#: one call); a later one was raised by a read.
_WRITE_FAILURE_S = 50e-6
#: how a failed open() reads in a capture (drivers.transport.SerialTransport.open)
_OPEN_FAILED = ": cannot open "


class ReplayError(RaptorError):
    """A replay cannot be set up (e.g. the runtime asks for a port the capture does not have)."""


@dataclass(frozen=True)
class Divergence:
    """The first point where the replayed runtime did something the recording did not."""

    port: str
    t_s: float
    recorded_t_s: float | None
    tx_offset: int
    expected: bytes
    got: bytes
    reason: str

    def __str__(self) -> str:
        rec = f" (recorded at {self.recorded_t_s:.6f} s)" if self.recorded_t_s is not None else ""
        return (f"{self.port}: {self.reason} at t={self.t_s:.6f} s{rec}, tx byte "
                f"{self.tx_offset}: expected [{self.expected.hex(' ')}] got [{self.got.hex(' ')}]")


@dataclass(frozen=True)
class PortReport:
    port: str
    rx_bytes_served: int
    rx_bytes_recorded: int
    tx_bytes_matched: int
    tx_bytes_recorded: int
    tx_writes: int
    losses_replayed: int
    opens: int
    max_tx_lag_s: float
    #: reads cancelled (timed out) in the replay that the recording completed; see read()
    timeouts_overridden: int = 0
    #: rx recorded after the recorded shutdown began, still unread when the replay closed
    rx_bytes_after_shutdown: int = 0

    @property
    def complete(self) -> bool:
        return (self.rx_bytes_served + self.rx_bytes_after_shutdown == self.rx_bytes_recorded
                and self.tx_bytes_matched == self.tx_bytes_recorded)


@dataclass(frozen=True)
class ReplayReport:
    divergence: Divergence | None
    ports: dict[str, PortReport]

    @property
    def ok(self) -> bool:
        """No divergence and every recorded byte served and reproduced."""
        return self.divergence is None and all(p.complete for p in self.ports.values())


class _Incoming(NamedTuple):
    """An rx chunk (``lost`` None) or a loss, released after action ``dep`` was reproduced.
    (The script's items are named tuples: a replay builds one per recorded record.)"""

    t_s: float
    data: bytes
    lost: str | None
    dep: int


class _Tx(NamedTuple):
    t_s: float
    data: bytes
    start: int
    action: int
    fails: str | None


class _Open(NamedTuple):
    t_s: float
    action: int
    not_before_s: float | None
    absent_reason: str


class _Script:
    """What one port's recording expects, split into incoming items, tx chunks and opens."""

    def __init__(self, port: str, records: list[fmt.SerialRecord], start_s: float) -> None:
        self.port = port
        self.incoming: list[_Incoming] = []
        self.tx: list[_Tx] = []
        self.opens: list[_Open] = []
        #: per action (a request), when the recording's reads given up after it were given up
        self.cancels: dict[int, list[float]] = {}
        self.action_t_s: list[float] = []
        self.action_is_open: list[bool] = []
        tx_pos = 0
        is_open = False
        lost_reason: str | None = None
        last_action = -1
        first = records[0].kind if records else fmt.Kind.OPEN
        if first not in (fmt.Kind.OPEN, fmt.Kind.RECONNECT, fmt.Kind.ERROR):
            last_action = self._action(start_s, is_open=True)  # recorded while already open
            self.opens.append(_Open(start_s, last_action, None, ""))
            is_open = True
        prev: fmt.SerialRecord | None = None
        last_error_s = start_s
        TX, RX = fmt.Kind.TX, fmt.Kind.RX
        # the common kinds first, and inline (one record of each a few ms of a recording)
        tx, incoming = self.tx, self.incoming
        action_t, action_open = self.action_t_s, self.action_is_open
        for r in records:
            t = r.t_ns / 1e9
            kind = r.kind
            if kind is TX:
                last_action = len(action_t)  # self._action(t)
                action_t.append(t)
                action_open.append(False)
                tx.append(_Tx(t, r.data, tx_pos, last_action, None))
                tx_pos += len(r.data)
            elif kind is RX:
                incoming.append(_Incoming(t, r.data, None, last_action))
            elif kind is fmt.Kind.CANCELLED:
                self.cancels.setdefault(last_action, []).append(t)
                continue
            elif kind in (fmt.Kind.OPEN, fmt.Kind.RECONNECT):
                last_action = self._action(t, is_open=True)
                not_before = (last_error_s + t) / 2 if lost_reason is not None else None
                self.opens.append(_Open(t, last_action, not_before, lost_reason or ""))
                is_open, lost_reason = True, None
            elif kind is fmt.Kind.CLOSE:
                is_open = False
            elif kind is fmt.Kind.ERROR and not is_open:
                last_error_s = t
                lost_reason = lost_reason or r.detail or "port absent"
            elif kind is fmt.Kind.ERROR and _OPEN_FAILED in r.detail:
                # A reopen failing while the port looked open: the loss itself was seen by the
                # driver through ``is_open`` (a hang-up noticed by the event loop, no read or
                # write failing), which the tap does not see. It came after the port's last
                # record, and before the driver's next transaction, which it made fail.
                t_lost = prev.t_s if prev is not None else t
                self.incoming.append(_Incoming(t_lost, b"", r.detail, last_action))
                last_error_s = t
                is_open, lost_reason = False, r.detail
            elif kind is fmt.Kind.ERROR:
                last_error_s = t
                is_open, lost_reason = False, r.detail or "port lost"
                if (prev is not None and prev.kind is fmt.Kind.TX
                        and t - prev.t_s <= _WRITE_FAILURE_S):
                    self.tx[-1] = _Tx(prev.t_s, prev.data, self.tx[-1].start,
                                      self.tx[-1].action, lost_reason)
                else:
                    self.incoming.append(_Incoming(t, b"", lost_reason, last_action))
            prev = r
        self.tx_stream = b"".join(c.data for c in self.tx)
        self.tx_starts = [c.start for c in self.tx]
        self.rx_bytes = sum(len(i.data) for i in self.incoming)

    def _action(self, t_s: float, is_open: bool = False) -> int:
        self.action_t_s.append(t_s)
        self.action_is_open.append(is_open)
        return len(self.action_t_s) - 1


class ReplaySession:
    """One replay of a capture: its transports, the time offset and the first divergence."""

    def __init__(self, capture: Capture | str | Path, *, offset_s: float | None = None) -> None:
        self.capture = capture if isinstance(capture, Capture) else read_capture(capture)
        self.start_s = self.capture.start_ns / 1e9
        self.end_s = self.capture.end_ns / 1e9
        #: when the recorded run's shutdown acted (its first ``/shutdown`` record), if known
        self.shutdown_s: float | None = next(
            (j.t_s for j in self.capture.json if j.topic == "/shutdown"), None)
        self.offset_s = offset_s
        self.divergence: Divergence | None = None
        self.diverged = asyncio.Event()
        self._records: dict[str, list[fmt.SerialRecord]] = {}
        for r in self.capture.serial:
            self._records.setdefault(r.port, []).append(r)
        self.transports: dict[str, ReplayTransport] = {}

    @property
    def ports(self) -> list[str]:
        return sorted(self._records)

    def virtual_loop(self, start_s: float | None = None) -> VirtualEventLoop:
        """A virtual event loop on the capture's clock (offset 0), starting at ``start_s``.

        The default is the capture's start. A runtime that starts its tick grid at the loop's
        time when its control task starts should be given the first recorded tick's time
        (``tick_times()[0]``): its ticks then fall exactly on the recorded grid.
        """
        self.offset_s = 0.0
        return VirtualEventLoop(start_s=self.start_s if start_s is None else start_s)

    def transport(self, port: str) -> ReplayTransport:
        """The replay transport of ``port`` (one per port and session)."""
        if port not in self.transports:
            if port not in self._records:
                raise ReplayError(f"the capture has no port {port!r}; it has "
                                  f"{', '.join(self.ports) or 'none'}")
            self.transports[port] = ReplayTransport(self, port)
        return self.transports[port]

    def tick_times(self, topic: str = "/tick", key: str = "t_s") -> list[float]:
        """The recorded control ticks' nominal times, on the replay loop's clock.

        A runtime that reads its clock to schedule ticks would, on a virtual loop, tick a little
        earlier than it did in the recording (the recorded process spent real time between its
        clock reads); a measurement arriving in between would then be used in one run and not in
        the other. Replaying the recorded schedule removes that: tick at these times.
        """
        offset = self.offset_s if self.offset_s is not None else 0.0
        return [j.obj[key] + offset for j in self.capture.json
                if j.topic == topic and isinstance(j.obj, dict) and key in j.obj]

    def anchor(self, loop: asyncio.AbstractEventLoop) -> float:
        if self.offset_s is None:
            self.offset_s = loop.time() - self.start_s
        return self.offset_s

    def report_divergence(self, d: Divergence) -> None:
        if self.divergence is None:
            self.divergence = d
            self.diverged.set()

    def report(self) -> ReplayReport:
        return ReplayReport(self.divergence, {p: t.report() for p, t in
                                              sorted(self.transports.items())})


class ReplayTransport(Transport):
    """A port served from a capture; see the module docstring for what it replays."""

    def __init__(self, source: ReplaySession | Capture | str | Path, port: str) -> None:
        session = source if isinstance(source, ReplaySession) else ReplaySession(source)
        if session.transports.get(port, self) is not self:
            raise ReplayError(f"port {port!r} already has a replay transport in this session")
        if port not in session._records:
            raise ReplayError(f"the capture has no port {port!r}; it has "
                              f"{', '.join(session.ports) or 'none'}")
        session.transports[port] = self
        self.session = session
        self.name = port
        self.rx_overflow_bytes = 0
        self._script = _Script(port, session._records[port], session.start_s)
        self._done_at: list[float | None] = [None] * len(self._script.action_t_s)
        self._last_action = -1
        self._loop: asyncio.AbstractEventLoop | None = None
        #: the loop when it is virtual (a replayed write then skips its sleep when it can)
        self._vloop: VirtualEventLoop | None = None
        self._offset = 0.0
        self._next_in = 0
        self._next_open = 0
        self._tx_pos = 0
        self._tx_done = 0
        self._rx = bytearray()
        self._rx_times: collections.deque[tuple[int, float]] = collections.deque()
        self._rx_pos = 0
        #: the pending read's wake-up (one reader at a time, as every driver reads): a bare
        #: future, which costs the loop less than an ``asyncio.Event`` per reply released
        self._waiter: asyncio.Future[None] | None = None
        self._open = False
        self._lost: str | None = None
        self._handle: asyncio.TimerHandle | None = None
        self._rx_served = 0
        self._tx_writes = 0
        self._losses = 0
        self._opens = 0
        self._max_lag_s = 0.0
        self._absorbed = 0
        self._after_shutdown = 0

    # -- Transport ---------------------------------------------------------------------------

    @property
    def is_open(self) -> bool:
        return self._open and self._lost is None

    async def open(self) -> None:
        loop = self._bind()
        now = loop.time()
        script = self._script
        if self._next_open >= len(script.opens):
            self._diverge(now, None, b"", b"", "open() that the recording does not have")
            self._open, self._lost = True, None
            return
        o = script.opens[self._next_open]
        if o.not_before_s is not None and now < o.not_before_s + self._offset:
            raise PortLost(f"{self.name}: device absent in the recording ({o.absent_reason})")
        if now < o.t_s + self._offset:
            await asyncio.sleep(o.t_s + self._offset - now)
            now = loop.time()
        self._next_open += 1
        self._opens += 1
        self._open, self._lost = True, None
        self._rx_pos += len(self._rx)
        self._rx.clear()
        self._rx_times.clear()
        self._waiter = None  # a read left waiting across the reopen is never woken
        self._reproduced(o.action, now)

    async def close(self) -> None:
        self._open = False
        self._wake()
        shutdown_s = self.session.shutdown_s
        if self._next_open >= len(self._script.opens) and shutdown_s is not None:
            # The final close. What the recording read after its shutdown began, until its
            # reader was cancelled, arrived in the µs the stopping took; on the virtual loop
            # the stopping takes no time, so it is never read (and could change nothing).
            rest = self._script.incoming[self._next_in:]
            self._after_shutdown = len(self._rx) + sum(
                len(i.data) for i in rest if i.t_s >= shutdown_s)

    async def write_due(self) -> None:
        """At the recorded moment of the next write (see :meth:`Transport.write_due`)."""
        loop = self._bind()
        if self.is_open and self.session.divergence is None and \
                self._tx_done < len(self._script.tx):
            await self._until_tx_due(loop, loop.time())

    async def _until_tx_due(self, loop: asyncio.AbstractEventLoop, now: float) -> float:
        due = self._script.tx[self._tx_done].t_s + self._offset
        if now < due:
            vloop = self._vloop
            if not (vloop is not None and vloop.jump_if_idle(due - now)):
                await asyncio.sleep(due - now)
            now = loop.time()
        return now

    async def write(self, data: bytes) -> None:
        loop = self._loop or self._bind()
        if not self._open or self._lost is not None:
            raise PortLost(f"{self.name}: {self._lost or 'not open'}")
        now = loop.time()
        data = bytes(data)
        self._tx_writes += 1
        script = self._script
        tx = script.tx
        pos = self._tx_pos
        end = pos + len(data)
        expected = script.tx_stream[pos:end]
        if expected != data and self.session.divergence is None:
            i = next((k for k, (a, b) in enumerate(zip(expected, data, strict=False)) if a != b),
                     len(expected))
            k = bisect.bisect_right(script.tx_starts, pos + i) - 1
            rec_t = script.tx[k].t_s if 0 <= k < len(script.tx) and pos + i < len(
                script.tx_stream) else None
            reason = ("tx bytes differ" if pos + i < len(script.tx_stream)
                      else "tx after the end of the recorded tx")
            self._diverge(now, rec_t, expected, data, reason, offset=pos + i)
        elif self._tx_done < len(tx):
            due = tx[self._tx_done].t_s + self._offset  # (_until_tx_due, inlined)
            if now < due:
                vloop = self._vloop
                if not (vloop is not None and vloop.jump_if_idle(due - now)):
                    await asyncio.sleep(due - now)
                now = loop.time()
        self._tx_pos = end
        fails = None
        k, n = self._tx_done, len(tx)
        while k < n:
            c = tx[k]
            if c.start + len(c.data) > end:
                break
            k += 1
            self._tx_done = k
            lag = abs(now - (c.t_s + self._offset))
            if lag > self._max_lag_s:
                self._max_lag_s = lag
            self._reproduced(c.action, now)
            fails = fails or c.fails
        if fails is not None:
            self._mark_lost(fails)
            raise PortLost(f"{self.name}: {fails}")

    async def read(self, max_bytes: int = 4096) -> bytes:
        loop = self._loop or self._bind()
        absorbed = False
        while not self._rx:
            if not self._open or self._lost is not None:
                raise PortLost(f"{self.name}: {self._lost or 'not open'}")
            waiter = self._waiter = loop.create_future()
            try:
                await waiter
            except asyncio.CancelledError:
                if absorbed or not self._reply_pending():
                    await self._as_late_as_recorded()
                    raise
                # The recording's read got this reply (it is recorded, before any further
                # write): its loop, stalled, ran the I/O before the timer that cancels us here.
                absorbed = True
                self._absorbed += 1
        rx = self._rx
        if len(rx) <= max_bytes:
            data = bytes(rx)
            rx.clear()
        else:
            data = bytes(rx[:max_bytes])
            del rx[:max_bytes]
        rx_pos = self._rx_pos = self._rx_pos + len(data)
        times = self._rx_times
        last = None
        while times and times[0][0] <= rx_pos:
            last = times.popleft()
        if last is not None and last[0] == rx_pos:
            self.last_rx_t_s = last[1]
        elif times:  # the last byte returned is in a chunk not read to its end
            self.last_rx_t_s = times[0][1]
        self._rx_served += len(data)
        return data

    async def _as_late_as_recorded(self) -> None:
        """A read given up (a reply timeout) ends no earlier than the recording's read given
        up after the same request: a starved recording ran its timeout late — after the ticks
        that had come due before it, which handed the device a newer set-point — and on
        time here the device would act on the older one, or find a controller silent for
        less long. Captures made before the tap recorded this replay the timeout on time. Once
        the replay has diverged (a stop the recording did not send: an interrupted replay) the
        recorded moments no longer belong to these reads, and the timeout runs on time."""
        times = self._script.cancels.get(self._last_action, [])
        if times and self.session.divergence is None:
            due = times.pop(0) + self._offset
            loop = self._bind()
            if due > loop.time():
                await asyncio.sleep(due - loop.time())

    def _reply_pending(self) -> bool:
        """The next recorded item is a reply to a write already reproduced: the recorded read
        that was waiting for it got it (a timed-out request is retried, and what arrives
        before the retry is discarded, never recorded as read)."""
        s = self._script
        if self._next_in >= len(s.incoming):
            return False
        item = s.incoming[self._next_in]
        return (item.lost is None and item.dep >= 0 and not s.action_is_open[item.dep]
                and self._done_at[item.dep] is not None)

    def discard_input(self) -> int:
        return 0

    # -- replay machinery ---------------------------------------------------------------------

    def report(self) -> PortReport:
        s = self._script
        return PortReport(
            port=self.name,
            rx_bytes_served=self._rx_served,
            rx_bytes_recorded=s.rx_bytes,
            tx_bytes_matched=min(self._tx_pos, len(s.tx_stream)),
            tx_bytes_recorded=len(s.tx_stream),
            tx_writes=self._tx_writes,
            losses_replayed=self._losses,
            opens=self._opens,
            max_tx_lag_s=self._max_lag_s,
            timeouts_overridden=self._absorbed,
            rx_bytes_after_shutdown=self._after_shutdown,
        )

    def _bind(self) -> asyncio.AbstractEventLoop:
        if self._loop is None:
            self._loop = asyncio.get_running_loop()
            self._vloop = self._loop if isinstance(self._loop, VirtualEventLoop) else None
            self._offset = self.session.anchor(self._loop)
        return self._loop

    def _diverge(self, now: float, rec_t: float | None, expected: bytes, got: bytes,
                 reason: str, offset: int | None = None) -> None:
        self.session.report_divergence(Divergence(
            self.name, now, rec_t, self._tx_pos if offset is None else offset,
            expected, got, reason))

    def _reproduced(self, action: int, now: float) -> None:
        self._done_at[action] = now
        self._last_action = action
        if self._handle is None:
            self._pump()

    def _pump(self) -> None:
        """Release every incoming item that is due; wait (a timer, or an action) for the next.

        An item is due at its recorded time; a reply (``dep``: the request it answers) no
        earlier than the request's reproduction plus the recorded request→reply delay; a
        device's stream (``dep`` an open) no earlier than the reproduced open. (Inlined: a
        replay runs this for every chunk it releases.)"""
        self._handle = None
        loop = self._loop
        assert loop is not None
        script = self._script
        incoming = script.incoming
        n = len(incoming)
        i = self._next_in
        now = loop.time()
        offset = self._offset
        done_at = self._done_at
        released = False
        while i < n:
            t_s, data, lost, dep = incoming[i]
            due = t_s + offset
            if dep >= 0:
                done = done_at[dep]
                if done is None:
                    break
                if script.action_is_open[dep]:
                    if done > due:  # a device streams whenever the host opens its port
                        due = done
                else:
                    done += t_s - script.action_t_s[dep]
                    if done > due:
                        due = done
            if due > now:
                self._handle = loop.call_at(due, self._pump)
                break
            i += 1
            self._next_in = i
            released = True
            if lost is None:
                rx = self._rx
                rx += data
                # the recorded time of the bytes, for last_rx_t_s (a reply may be released
                # later than recorded, when its request was reproduced late)
                self._rx_times.append((self._rx_pos + len(rx), t_s + offset))
            else:
                self._mark_lost(lost)
        if released:
            self._wake()

    def _mark_lost(self, reason: str) -> None:
        self._lost = reason
        self._losses += 1
        self._wake()

    def _wake(self) -> None:
        waiter = self._waiter
        if waiter is not None:
            self._waiter = None
            if not waiter.done():
                waiter.set_result(None)
