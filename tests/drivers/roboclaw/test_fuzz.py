"""Property tests: whatever bytes arrive, parsers give a typed result or a typed error."""

import asyncio
import itertools

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.roboclaw.client import RoboclawClient
from drivers.roboclaw.codec import COMMANDS, Cmd, Kind, encode_request
from drivers.roboclaw.errors import AckError, CrcError, FrameError, RoboclawError
from drivers.roboclaw.parser import ReplyDecoder, Request, RequestParser
from drivers.transport import PortLost, Transport

CMDS = sorted(COMMANDS)
READS = [c for c in CMDS if COMMANDS[c].kind is Kind.READ]


def chunked(data, cuts):
    cuts = sorted({c % (len(data) + 1) for c in cuts})
    edges = [0, *cuts, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(edges)]


@settings(max_examples=1000, deadline=None)
@given(cmd=st.sampled_from(CMDS), data=st.binary(max_size=80),
       cuts=st.lists(st.integers(0, 80), max_size=6), form=st.sampled_from([None, 2, 4]))
def test_reply_decoder_gives_typed_result_or_typed_error(cmd, data, cuts, form):
    dec = ReplyDecoder(0x80, cmd, status_form=form)
    try:
        for piece in chunked(data, cuts):
            if dec.feed(piece):
                break
        else:
            dec.on_silence()
    except (CrcError, AckError, FrameError):
        return
    if dec.done:
        assert COMMANDS[cmd].kind is Kind.WRITE or dec.value is not None
        assert dec.received <= COMMANDS[cmd].reply_len
    else:
        assert dec.bytes_needed > 0


@settings(max_examples=1000, deadline=None)
@given(garbage=st.binary(max_size=64), gaps=st.lists(st.floats(0, 0.05), max_size=8),
       cuts=st.lists(st.integers(0, 64), max_size=7))
def test_request_parser_never_raises_and_recovers_after_a_gap(garbage, gaps, cuts):
    parser = RequestParser()
    t = 0.0
    for piece, gap in zip(chunked(garbage, cuts), [*gaps, *[0.0] * 8], strict=False):
        t += gap
        for item in parser.feed(piece, t):
            assert isinstance(item, Request) or item.value
    good = encode_request(0x80, Cmd.SPEED_M1M2, 10, -10)
    out = parser.feed(good, t + 0.02)
    assert isinstance(out[-1], Request) and out[-1].values == (10, -10)


class ScriptedTransport(Transport):
    """In-memory device that answers every request with the same scripted bytes (a unit seam:
    the client's reply handling in isolation, without pty timing)."""

    name = "scripted"

    def __init__(self, reply: bytes):
        self.reply = reply
        self._rx = bytearray()
        self._ready = asyncio.Event()
        self._open = False

    @property
    def is_open(self):
        return self._open

    async def open(self):
        self._open = True

    async def close(self):
        self._open = False

    async def write(self, data):
        if not self._open:
            raise PortLost("closed")
        self._rx += self.reply
        self._ready.set()

    async def read(self, max_bytes=4096):
        while not self._rx:
            self._ready.clear()
            await self._ready.wait()
        out = bytes(self._rx[:max_bytes])
        del self._rx[:max_bytes]
        return out

    def discard_input(self):
        n = len(self._rx)
        self._rx.clear()
        return n


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cmd=st.sampled_from([*READS, Cmd.SPEED_M1M2]), reply=st.binary(max_size=60))
def test_client_request_gives_typed_result_or_typed_error(cmd, reply):
    async def scenario():
        client = RoboclawClient(ScriptedTransport(reply), margin_s=0.001, retries=1)
        await client.open()
        args = (0, 0) if cmd == Cmd.SPEED_M1M2 else ()
        try:
            value = await client.request(cmd, *args)
        except RoboclawError:
            assert client.stats.failed == 1
        else:
            assert client.stats.ok == 1
            assert value is not None or cmd == Cmd.SPEED_M1M2

    asyncio.run(scenario())
