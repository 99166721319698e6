"""Property tests: any chunking, and any insertions, deletions and flips, lose no untouched frame.

The stream is the real capture with one frame of every code interleaved. For every untouched
frame the parser must emit it, in order, from the very ``feed`` call that delivered its last
byte; memory stays bounded; and every byte is accounted for.
"""

from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.marvelmind import MarvelmindParser, encode
from drivers.marvelmind.codec import MAX_FRAME

from .test_marvelmind_codec import ALL_FRAMES

CAPTURE = (Path(__file__).parent / "data" / "hedgehog-2016-stationary.bin").read_bytes()


def _split(data: bytes) -> list[bytes]:
    out, pos = [], 0
    while pos < len(data):
        n = data[pos + 4] + 7
        out.append(data[pos:pos + n])
        pos += n
    return out


def _stream() -> tuple[bytes, list[tuple[int, int]]]:
    wires = _split(CAPTURE)
    extra = [encode(f) for f in ALL_FRAMES]
    mixed = []
    for i, w in enumerate(wires):
        mixed.append(w)
        if i % 6 == 5 and extra:
            mixed.append(extra.pop())
    mixed += extra
    spans, pos = [], 0
    for w in mixed:
        spans.append((pos, pos + len(w)))
        pos += len(w)
    return b"".join(mixed), spans


STREAM, SPANS = _stream()
FRAMES = MarvelmindParser().feed(STREAM)
assert len(FRAMES) == len(SPANS)

mutation = st.tuples(st.integers(0, len(STREAM) - 1),
                     st.sampled_from(["insert", "delete", "flip"]),
                     st.integers(0, 255))
chunking = st.lists(st.integers(1, 300), min_size=1, max_size=60)


def feed_in_chunks(parser, data: bytes, sizes: list[int]):
    """Feed ``data`` cut by ``sizes`` (cycled); return (frame, range of the chunk that gave it)."""
    out, pos, i = [], 0, 0
    while pos < len(data):
        end = min(len(data), pos + sizes[i % len(sizes)])
        for frame in parser.feed(data[pos:end]):
            out.append((frame, range(pos, end)))
        assert parser.pending_bytes < MAX_FRAME
        pos, i = end, i + 1
    return out


def mutate(data: bytes, ops) -> tuple[bytes, list[int | None], set[int], set[int]]:
    """Apply the ops; return the new bytes, old→new index map, and touched/inserted positions."""
    by_pos = {}
    for pos, kind, value in ops:
        by_pos.setdefault(pos, (kind, value))
    out = bytearray()
    new_index: list[int | None] = []
    changed, inserted_before = set(), set()
    for i, b in enumerate(data):
        op = by_pos.get(i)
        if op is not None and op[0] == "insert":
            out.append(op[1])
            inserted_before.add(i)
        if op is not None and op[0] == "delete":
            changed.add(i)
            new_index.append(None)
            continue
        if op is not None and op[0] == "flip":
            changed.add(i)
            b ^= op[1] or 0x01
        new_index.append(len(out))
        out.append(b)
    return bytes(out), new_index, changed, inserted_before


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sizes=chunking)
def test_any_chunking_gives_the_same_frames_at_once(sizes):
    parser = MarvelmindParser()
    got = feed_in_chunks(parser, STREAM, sizes)
    assert [f for f, _ in got] == FRAMES
    assert all(end - 1 in chunk for (_, chunk), (_, end) in zip(got, SPANS, strict=True))
    assert parser.stats.crc_errors == 0 and parser.stats.bytes_skipped == 0


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ops=st.lists(mutation, min_size=1, max_size=25), sizes=chunking)
def test_corruption_never_loses_an_untouched_frame(ops, sizes):
    data, new_index, changed, inserted_before = mutate(STREAM, ops)
    expected = []
    for frame, (start, end) in zip(FRAMES, SPANS, strict=True):
        touched = any(start <= i < end for i in changed) or any(
            start < i < end for i in inserted_before)
        if not touched:
            expected.append((frame, new_index[end - 1]))
    parser = MarvelmindParser()
    got = feed_in_chunks(parser, data, sizes)
    j = 0
    for frame, last in expected:
        while j < len(got) and not (got[j][0] == frame and last in got[j][1]):
            j += 1
        assert j < len(got), f"lost untouched frame {frame}"
        j += 1
    emitted = sum(len(encode(f)) for f, _ in got)
    assert emitted + parser.stats.bytes_skipped + parser.pending_bytes == len(data)
    assert parser.stats.frames == len(got)


@settings(max_examples=200, deadline=None)
@given(junk=st.binary(max_size=3000), sizes=chunking)
def test_random_bytes_never_crash_and_are_accounted(junk, sizes):
    parser = MarvelmindParser()
    got = feed_in_chunks(parser, junk, sizes)
    emitted = sum(len(encode(f)) for f, _ in got)
    assert emitted + parser.stats.bytes_skipped + parser.pending_bytes == len(junk)


@settings(max_examples=100, deadline=None)
@given(junk=st.lists(st.sampled_from([b"\xff", b"\xff\x47", b"\xff\x4a", b"\xff\x47\x11\x00",
                                      b"\xff\x47\x81\x00\xff", b"\x16", b"\x00"]), max_size=80),
       at=st.integers(0, len(SPANS) - 1), sizes=chunking)
def test_header_like_garbage_between_frames_costs_nothing(junk, at, sizes):
    cut = SPANS[at][0]
    data = STREAM[:cut] + b"".join(junk) + STREAM[cut:]
    got = feed_in_chunks(MarvelmindParser(), data, sizes)
    assert [f for f, _ in got] == FRAMES
