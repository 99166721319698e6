"""Codec facts: CRC check values, the reference's worked frames, encoder→parser round trips."""

import json
import math

import pytest

from drivers.marvelmind import (
    BeaconPositions,
    Code,
    Distance,
    FrameError,
    FusedImu,
    HedgehogPosition,
    MarvelmindParser,
    PathItem,
    Quality,
    RawDistances,
    RawImu,
    StationaryBeacon,
    Telemetry,
    TimestampKind,
    UnknownFrame,
    UserPayload,
    ZoneItem,
    as_dict,
    crc16_modbus,
    encode,
    encode_frame,
    encode_write_ack,
)
from drivers.marvelmind.codec import ACC_M_S2_PER_LSB as ACC
from drivers.marvelmind.codec import COMPASS_XY_GAUSS_PER_LSB as CXY
from drivers.marvelmind.codec import COMPASS_Z_GAUSS_PER_LSB as CZ
from drivers.marvelmind.codec import GYRO_RAD_S_PER_LSB as GYRO
from drivers.marvelmind.crc import append_crc


def one(hexstr: str):
    parser = MarvelmindParser()
    frames = parser.feed(bytes.fromhex(hexstr))
    assert len(frames) == 1, parser.stats
    assert parser.stats.crc_errors == 0 and parser.stats.bytes_skipped == 0
    assert encode(frames[0]) == bytes.fromhex(hexstr)
    return frames[0]


def test_crc_check_values():
    assert crc16_modbus(b"123456789") == 0x4B37
    assert crc16_modbus(bytes.fromhex("ff031041")) != 0
    assert append_crc(bytes.fromhex("ff03104100 00")[:6]) == bytes.fromhex("ff0310410000") + \
        crc16_modbus(bytes.fromhex("ff0310410000")).to_bytes(2, "little")
    assert crc16_modbus(bytes.fromhex("ff0310410000")) == 0xC004
    assert crc16_modbus(bytes.fromhex("ff0300500000")) == 0x0550
    for n in range(0, 40):
        data = bytes(range(7, 7 + n))
        crc = 0xFFFF
        for byte in data:
            crc ^= byte
            for _ in range(8):
                crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        assert crc16_modbus(data) == crc
        assert crc16_modbus(append_crc(data)) == 0


def test_frame_a_position_mm_local():
    f = one("ff 47 11 00 16 40 e2 01 00 d2 04 00 00 c9 fd ff ff 7a 03 00 00 02 07 00 20 3c 00"
            " a2 24")
    assert isinstance(f, HedgehogPosition) and f.code == 0x0011
    assert (f.x_m, f.y_m, f.z_m) == (1.234, -0.567, 0.890)
    assert f.timestamp_raw == 123456 and f.timestamp_kind is TimestampKind.LOCAL_MS
    assert f.timestamp_ms == 123456.0 and f.device_time_s == pytest.approx(123.456)
    assert f.position_valid and f.address == 7 and f.latency_ms == 60
    assert f.heading_rad is None and f.vx_m_s is None


def test_frame_b_position_realtime_and_speed_extension():
    f = one("ff 47 81 00 1a 7b 68 e5 cf 8b 01 00 00 d2 04 00 00 c9 fd ff ff 7a 03 00 00 02 07 84 13"
            " 2d 00 37 5e")
    assert f.code == 0x0081 and f.timestamp_kind is TimestampKind.UNIX_MS
    assert f.timestamp_raw == 1700000000123 and f.latency_ms == 45
    assert f.heading_rad == pytest.approx(math.radians(90.0)) and f.centre_of_pair
    b2 = one("ff 47 81 00 21 7b 68 e5 cf 8b 01 00 00 d2 04 00 00 c9 fd ff ff 7a 03 00 00 02 07 84"
             " 13 2d 00 01 fa 00 9c ff 00 00 59 28")
    assert (b2.vx_m_s, b2.vy_m_s, b2.vz_m_s) == (0.25, -0.1, 0.0)
    assert b2.x_m == f.x_m and b2.extension == b""


def test_position_realtime_tolerates_unknown_tail():
    base = HedgehogPosition(0x0081, 1700000000123, 1.0, 2.0, 0.5, 0x02, 7, vx_m_s=0.1, vy_m_s=0.0,
                            vz_m_s=0.0, extension=b"\x09\x01\x02")
    wire = encode(base)
    assert wire[4] == 26 + 7 + 3
    (got,) = MarvelmindParser().feed(wire)
    assert got == base


def test_frame_c_and_0084_raw_distances():
    c = one("ff 47 04 00 20 07 01 29 09 00 00 00 02 80 0d 00 00 00 03 d7 11 00 00 00 00 00 00 00"
            " 00 00 04 e2 01 00 3c 00 00 2b 3a")
    assert isinstance(c, RawDistances) and c.address == 7
    assert [(d.beacon_address, d.distance_m, d.valid) for d in c.distances] == [
        (1, 2.345, True), (2, 3.456, True), (3, 4.567, True), (0, 0.0, False)]
    assert c.timestamp_raw == 123396 and c.latency_ms == 60
    rt = one("ff 47 84 00 24 07 01 29 09 00 00 00 02 80 0d 00 00 00 03 d7 11 00 00 00 00 00 00 00"
             " 00 00 3f 68 e5 cf 8b 01 00 00 3c 00 00 da c3")
    assert rt.distances == c.distances and rt.timestamp_raw == 1700000000063
    assert rt.timestamp_kind is TimestampKind.UNIX_MS


def test_frame_d_failed_measurement():
    f = one("ff 47 11 00 16 7e e2 01 00 00 00 00 00 00 00 00 00 00 00 00 00 03 07 00 20 3c 00"
            " ec 62")
    assert not f.position_valid and f.timestamp_raw == 123518


def test_beacon_list_mm():
    f = one("ff 47 12 00 1d 02 01 00 00 00 00 00 00 00 00 d0 07 00 00 00 02 a0 0f 00 00 00 00 00 00"
            " d0 07 00 00 00 a0 43")
    assert f == BeaconPositions(0x0012, (StationaryBeacon(1, 0.0, 0.0, 2.0),
                                         StationaryBeacon(2, 4.0, 0.0, 2.0)))


def test_beacon_list_from_issue_3():
    f = one("ff 47 12 00 39 04 0d b3 02 00 00 1f fd ff ff 00 00 00 00 00 0c 88 ff ff ff 53 fd ff ff"
            " 00 00 00 00 00 0f 08 03 00 00 56 00 00 00 00 00 00 00 00 0b 00 00 00 00 00 00 00 00"
            " 00 00 00 00 00 9b dd")
    assert [(b.address, b.x_m, b.y_m, b.z_m) for b in f.beacons] == [
        (13, 0.691, -0.737, 0.0), (12, -0.120, -0.685, 0.0), (15, 0.776, 0.086, 0.0),
        (11, 0.0, 0.0, 0.0)]


def test_telemetry_and_quality():
    t = one("ff 47 06 00 10 93 0f c4 07 00 00 00 00 00 00 00 00 00 00 00 00 93 f4")
    assert t == Telemetry(battery_v=3.987, rssi_dbm=-60, address=7)
    q = one("ff 47 07 00 10 07 5f 00 00 00 00 00 00 00 00 00 00 00 00 00 00 5e d8")
    assert q == Quality(address=7, quality_pct=95, geofence_zone=0)


def test_raw_imu_units():
    f = one("ff 47 03 00 20 0c 00 f8 ff eb 03 05 00 fd ff 01 00 64 00 38 ff 2c 01 07 00 00 00 00 00"
            " 40 e2 01 00 00 00 00 00 03 ab")
    assert isinstance(f, RawImu) and f.address == 7 and f.timestamp_raw == 123456
    assert f.acc_z_m_s2 == pytest.approx(1.003 * 9.80665)
    assert f.acc_y_m_s2 == pytest.approx(-0.008 * 9.80665)
    assert f.gyro_x_rad_s == pytest.approx(math.radians(5 * 0.0175))
    assert f.compass_x_gauss == pytest.approx(100 / 1100)
    assert f.compass_z_gauss == pytest.approx(300 / 980)
    assert f.acc_valid and f.gyro_valid and f.compass_valid
    rt = one("ff 47 83 00 24 0c 00 f8 ff eb 03 05 00 fd ff 01 00 64 00 38 ff 2c 01 07 00 00 00 00"
             " 00 7b 68 e5 cf 8b 01 00 00 00 00 00 00 ee 44")
    assert rt.timestamp_raw == 1700000000123 and rt.acc_z_m_s2 == f.acc_z_m_s2


def test_fused_imu_units_and_yaw():
    f = one("ff 47 05 00 2a d2 04 00 00 c9 fd ff ff 7a 03 00 00 10 27 00 00 00 00 00 00 0a 00 00 00"
            " 00 00 00 00 00 00 00 00 07 00 40 e2 01 00 00 00 00 00 b0 58")
    assert isinstance(f, FusedImu)
    assert (f.x_m, f.y_m, f.z_m, f.qw, f.vx_m_s) == (1.234, -0.567, 0.890, 1.0, 0.01)
    assert f.yaw_rad == 0.0 and f.timestamp_raw == 123456
    rt = one("ff 47 85 00 2e d2 04 00 00 c9 fd ff ff 7a 03 00 00 10 27 00 00 00 00 00 00 0a 00 00"
             " 00 00 00 00 00 00 00 00 00 07 00 7b 68 e5 cf 8b 01 00 00 00 00 00 00 82 10")
    assert rt.timestamp_kind is TimestampKind.UNIX_MS
    half = math.radians(30) / 2
    turned = FusedImu(0x0005, 0, 0, 0, math.cos(half), 0, 0, math.sin(half), 0, 0, 0, 0, 0, 0, 7,
                      1, 0)
    (back,) = MarvelmindParser().feed(encode(turned))
    assert back.yaw_rad == pytest.approx(math.radians(30), abs=2e-4)


def test_write_packets_and_ack():
    p = one("ff 4a 01 02 0c 06 00 03 96 00 fa 00 00 00 00 00 00 40 47")
    assert p == PathItem(movement=6, item_index=0, item_count=3, param1=150, param2=250, param3=0)
    assert encode_write_ack(7, Code.PATH_ITEM) == bytes.fromhex("07 4a 01 02 a0 d7")
    u = one("ff 4a 80 02 0c 7b 68 e5 cf 8b 01 00 00 01 02 03 04 a9 e3")
    assert u == UserPayload(1700000000123, b"\x01\x02\x03\x04")
    assert u.timestamp_kind is TimestampKind.UNIX_MS


ALL_FRAMES = [
    HedgehogPosition(0x0001, 5542, 0.07, -0.16, 1.56, 0x00, 0, 0, 0),
    HedgehogPosition(0x0011, 123456, 1.234, -0.567, 0.89, 0x02, 7, 0x2000, 60),
    HedgehogPosition(0x0011, 4_000_000_000, -2000.0, 2000.0, -1.0, 0xFF, 255, 0xFFFF, 65535),
    HedgehogPosition(0x0081, 1700000000123, 1.234, -0.567, 0.89, 0x02, 7, 0x1384, 45),
    HedgehogPosition(0x0081, -5, 1.0, 2.0, 3.0, 0x43, 9, 0x0123, 1, 0.25, -0.1, 0.0),
    BeaconPositions(0x0002, ()),
    BeaconPositions(0x0002, (StationaryBeacon(1, 0.0, 0.0, 2.0),
                             StationaryBeacon(2, 4.0, -1.5, 2.0))),
    BeaconPositions(0x0012, tuple(StationaryBeacon(i, i * 0.5, -i * 0.25, 2.1, i & 1)
                                  for i in range(1, 19))),
    RawImu(0x0003, *(k * ACC for k in (12, -8, 1003)), *(k * GYRO for k in (5, -3, 1)),
           100 * CXY, -200 * CXY, 300 * CZ, 7, 123456, 0),
    RawImu(0x0083, *(k * ACC for k in (-32768, 0, 32767)), *(k * GYRO for k in (-1, 32767, 2)),
           -100 * CXY, 0.0, -32768 * CZ, 7, 1700000000123, 0x07),
    RawDistances(0x0004, 7, (Distance(1, 2.345), Distance(2, 3.456), Distance(3, 4.567, 1),
                             Distance(0, 0.0)), 123396, 60),
    RawDistances(0x0084, 7, (Distance(1, 2.345), Distance(2, 3.456), Distance(3, 4.567),
                             Distance(4, 0.001)), 1700000000063, 60),
    FusedImu(0x0005, 1.234, -0.567, 0.89, 0.7071, 0.0, 0.0, 0.7071, 0.01, -0.02, 0.0, 0.1, -0.2,
             0.0, 7, 123456, 0),
    FusedImu(0x0085, 1.0, 2.0, 0.2, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 7,
             1700000000123, 0x0F),
    Telemetry(3.987, -60, 7),
    Quality(7, 95, 3),
    PathItem(6, 0, 3, 150, 250, 0),
    ZoneItem(1, 6, 4, 0x09, 2, ((1.0, 2.0), (-1.5, 0.25), (0.0, 0.0), (0.0, 0.0))),
    UserPayload(1700000000123, b""),
    UserPayload(1700000000123, bytes(range(200))),
    UnknownFrame(0x47, 0x0042, b"\x01\x02\x03"),
    UnknownFrame(0x4A, 0x0299, bytes(255)),
]


@pytest.mark.parametrize("frame", ALL_FRAMES, ids=lambda f: f"{type(f).__name__}-{f.code:04x}")
def test_round_trip_every_code(frame):
    parser = MarvelmindParser()
    wire = encode(frame)
    got = parser.feed(wire)
    assert got == [frame]
    assert encode(got[0]) == wire
    assert parser.stats.frames == 1 and parser.stats.crc_errors == 0
    assert parser.stats.unknown_codes == (1 if isinstance(frame, UnknownFrame) else 0)


def test_every_known_code_has_a_round_trip():
    covered = {(getattr(f, "packet_type", 0x47), int(f.code)) for f in ALL_FRAMES}
    from drivers.marvelmind.codec import SPECS

    assert {(s.packet_type, int(s.code)) for s in SPECS.values()} <= covered


@pytest.mark.parametrize("frame", ALL_FRAMES, ids=lambda f: f"{type(f).__name__}-{f.code:04x}")
def test_as_dict_is_json_with_code_and_type(frame):
    view = json.loads(json.dumps(as_dict(frame)))
    assert view["code"] == f"0x{frame.code:04x}" and view["type"] == type(frame).__name__
    assert view["packet_type"] == f"0x{getattr(frame, 'packet_type', 0x47):02x}"


def test_encoder_rejects_out_of_range_values():
    with pytest.raises(FrameError):
        encode(HedgehogPosition(0x0011, 0, 0.0, 0.0, 0.0, 0, 0, vx_m_s=1.0))
    with pytest.raises(FrameError):
        encode(HedgehogPosition(0x0001, 0, 400.0, 0.0, 0.0, 0, 0))
    with pytest.raises(FrameError):
        encode(HedgehogPosition(0x0003, 0, 0.0, 0.0, 0.0, 0, 0))
    with pytest.raises(FrameError):
        encode(BeaconPositions(0x0012, tuple(StationaryBeacon(i, 0, 0, 0) for i in range(20))))
    with pytest.raises(FrameError):
        encode_frame(0x47, 0x0042, bytes(256))


def test_inconsistent_beacon_count_is_counted_as_malformed():
    bad = encode_frame(0x47, 0x0002, bytes([2]) + bytes(8))  # says 2 beacons, carries 1
    good = encode(Telemetry(4.0, -50, 3))
    parser = MarvelmindParser()
    assert parser.feed(bad + good) == [Telemetry(4.0, -50, 3)]
    assert parser.stats.malformed == 1 and parser.stats.bytes_skipped == len(bad)


def test_decoded_frames_are_frozen_and_hash_like_constructed_ones():
    import dataclasses

    for frame in ALL_FRAMES:
        (got,) = MarvelmindParser().feed(encode(frame))
        assert got == frame and hash(got) == hash(frame) and type(got) is type(frame)
        name = dataclasses.fields(got)[0].name
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(got, name, 1)
