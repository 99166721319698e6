"""The real 2016 hedgehog capture, and the parser's streaming guarantees on it."""

import itertools
from pathlib import Path

import pytest

from drivers.marvelmind import (
    BeaconPositions,
    HedgehogPosition,
    MarvelmindParser,
    Telemetry,
    TimestampKind,
    encode,
)
from drivers.marvelmind.codec import MAX_FRAME

CAPTURE = Path(__file__).parent / "data" / "hedgehog-2016-stationary.bin"


@pytest.fixture(scope="module")
def capture() -> bytes:
    return CAPTURE.read_bytes()


def decode_all(data: bytes):
    parser = MarvelmindParser()
    return parser.feed(data), parser.stats


def cm(v: float) -> int:
    return round(v * 100)


def test_capture_decodes_to_143_frames(capture):
    frames, stats = decode_all(capture)
    assert len(frames) == 143
    assert stats.as_dict() == {"frames": 143, "crc_errors": 0, "bytes_skipped": 0,
                               "unknown_codes": 0, "malformed": 0}
    positions = [f for f in frames if isinstance(f, HedgehogPosition)]
    lists = [(i, f) for i, f in enumerate(frames) if isinstance(f, BeaconPositions)]
    assert len(positions) == 142
    assert lists == [(95, BeaconPositions(0x0002, ()))]
    assert b"".join(encode(f) for f in frames) == capture


def test_capture_positions_match_readme(capture):
    frames, _ = decode_all(capture)
    pos = [f for f in frames if isinstance(f, HedgehogPosition)]
    assert all(p.code == 0x0001 and p.flags == 0 and p.address == 0 for p in pos)
    assert all(p.orientation == 0 and p.latency_ms == 0 and p.position_valid for p in pos)
    assert all(p.timestamp_kind is TimestampKind.LOCAL_TICKS_64 for p in pos)
    assert all(p.heading_rad is None for p in pos)
    ticks = [p.timestamp_raw for p in pos]
    assert (ticks[0], ticks[-1]) == (5542, 6097)
    assert pos[0].device_time_s == pytest.approx(86.594, abs=1e-3)
    assert pos[-1].device_time_s == pytest.approx(95.266, abs=1e-3)
    steps = [b - a for a, b in itertools.pairwise(ticks)]
    assert (steps.count(4), steps.count(3), steps.count(5)) == (126, 12, 3)
    xs, ys, zs = ([cm(p.x_m) for p in pos], [cm(p.y_m) for p in pos], [cm(p.z_m) for p in pos])
    assert (sum(xs), sum(ys), sum(zs)) == (2906, -3325, 22223)
    assert (min(xs), max(xs), min(ys), max(ys), min(zs), max(zs)) == (7, 33, -34, -16, 151, 176)
    before, after = slice(0, 54), slice(54, 142)
    assert (min(xs[before]), max(xs[before]), min(ys[before]), max(ys[before])) == (7, 10, -20, -16)
    assert (min(zs[before]), max(zs[before])) == (155, 159)
    assert (ticks[53], ticks[54]) == (5751, 5755)
    assert sum(xs[before]) / 54 == pytest.approx(7.9, abs=0.05)
    assert sum(ys[before]) / 54 == pytest.approx(-17.1, abs=0.05)
    assert sum(zs[before]) / 54 == pytest.approx(155.7, abs=0.05)
    assert (min(xs[after]), max(xs[after]), min(ys[after]), max(ys[after])) == (21, 33, -34, -24)
    assert (min(zs[after]), max(zs[after])) == (151, 176)
    assert sum(xs[after]) / 88 == pytest.approx(28.2, abs=0.05)
    assert sum(ys[after]) / 88 == pytest.approx(-27.3, abs=0.05)
    assert sum(zs[after]) / 88 == pytest.approx(157.0, abs=0.05)


@pytest.mark.parametrize(("offset", "expected"), [
    (0, (5542, 7, -16, 156)), (23, (5546, 7, -17, 156)), (2162, (5912, 28, -27, 159)),
    (2193, (5916, 27, -27, 158)), (3251, (6097, 24, -24, 155))])
def test_capture_individual_frames(capture, offset, expected):
    (f,) = MarvelmindParser().feed(capture[offset:offset + 23])
    assert (f.timestamp_raw, cm(f.x_m), cm(f.y_m), cm(f.z_m)) == expected


def test_frame_released_on_its_last_byte(capture):
    parser = MarvelmindParser()
    released_at = []
    for i in range(len(capture)):
        for _ in parser.feed(capture[i:i + 1]):
            released_at.append(i + 1)
    ends, pos = [], 0
    while pos < len(capture):
        pos += capture[pos + 4] + 7
        ends.append(pos)
    assert released_at == ends
    assert parser.pending_bytes == 0


@pytest.mark.parametrize("start", range(1, 23))
def test_mid_frame_start_recovers_every_later_frame(capture, start):
    frames, stats = decode_all(capture[start:])
    assert len(frames) == 142
    assert stats.bytes_skipped == 23 - start


def test_false_header_does_not_swallow_following_frames():
    # Reference §7 defect 3: a position tail holding ``ff 47 00 00 c8`` (y = 18431 mm, z = 200 mm)
    # once made the official reader wait for 200 bytes and drop 7 of 12 good frames.
    victim = encode(HedgehogPosition(0x0011, 1000, 0.5, 18.431, 0.2, 0x02, 7, 0x2000, 60))
    assert bytes.fromhex("ff 47 00 00 c8") in victim
    tail = victim[victim.index(bytes.fromhex("ff 47 00 00 c8")):]
    good = [encode(HedgehogPosition(0x0011, 1000 + 62 * i, 0.01 * i, 0.2, 0.1, 0x02, 7, 0x2000,
                                    60)) for i in range(12)]
    parser = MarvelmindParser()
    assert parser.feed(tail) == []
    got = []
    for i, g in enumerate(good):
        got += parser.feed(g)
        assert len(got) == i + 1  # each released as soon as its own last byte came
    assert [encode(f) for f in got] == good


def test_false_headers_of_unknown_codes_cannot_delay_a_frame():
    good = encode(Telemetry(3.9, -70, 5))
    for garbage in (bytes.fromhex("ff 47 42 00 ff"), bytes.fromhex("ff 4a 00 02 f0 01 02"),
                    bytes.fromhex("ff 47 81 00 ff 00")):
        parser = MarvelmindParser()
        assert parser.feed(garbage) == []
        assert parser.feed(good) == [Telemetry(3.9, -70, 5)]
        assert parser.stats.bytes_skipped == len(garbage)


def test_memory_stays_bounded_on_garbage():
    import random

    rng = random.Random(7)
    parser = MarvelmindParser()
    worst, frames = 0, []
    for _ in range(300):
        chunk = bytes(rng.choice((0xFF, 0x47, 0x4A, rng.randrange(256))) for _ in range(97))
        frames += parser.feed(chunk)
        worst = max(worst, parser.pending_bytes)
    assert worst < MAX_FRAME
    emitted = sum(len(encode(f)) for f in frames)
    assert parser.stats.bytes_skipped + parser.pending_bytes + emitted == 300 * 97
