"""Marvelmind frames: typed messages for every data code of the reference, and their codec.

Pure and I/O-free. ``decode_payload`` turns one CRC-checked frame into a frozen dataclass with SI
units in its field names; ``encode`` turns any of them back into the exact wire bytes (header,
payload, CRC-16/MODBUS low byte first), which the simulator and the tests use.

Layout of a frame: ``FF | type (0x47 stream, 0x4A write-to-user-device) | code u16 LE | N | N
payload bytes | CRC u16 LE``. Every multi-byte field is little-endian.

Timestamps keep the device's raw integer (``timestamp_raw``) together with its kind
(:class:`TimestampKind`): local milliseconds since the beacon woke up, local ticks of 1/64 s
(position codes from firmware < 5.20, flags bit 1 clear), or Unix milliseconds (the 0x008x
"real-time" codes, FW ≥ 7.200). ``timestamp_ms`` and ``device_time_s`` convert any kind to
milliseconds / seconds *on the device's clock*; aligning that clock to the host is the
estimator's job, not the codec's.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass, fields
from typing import Any, ClassVar

from drivers.marvelmind.crc import append_crc

DEST_HOST = 0xFF
TYPE_STREAM = 0x47
TYPE_WRITE = 0x4A
MAX_PAYLOAD = 255
MAX_FRAME = MAX_PAYLOAD + 7

G_M_S2 = 9.80665
ACC_M_S2_PER_LSB = 0.001 * G_M_S2
GYRO_RAD_S_PER_LSB = math.radians(0.0175)
COMPASS_XY_GAUSS_PER_LSB = 1.0 / 1100.0
COMPASS_Z_GAUSS_PER_LSB = 1.0 / 980.0
QUAT_SCALE = 10000.0


class FrameError(ValueError):
    """A frame that cannot be encoded, or a CRC-valid frame whose payload is inconsistent."""


class Code(enum.IntEnum):
    POSITION_CM = 0x0001
    POSITION_MM = 0x0011
    POSITION_RT = 0x0081
    BEACONS_CM = 0x0002
    BEACONS_MM = 0x0012
    RAW_IMU = 0x0003
    RAW_IMU_RT = 0x0083
    DISTANCES = 0x0004
    DISTANCES_RT = 0x0084
    FUSED_IMU = 0x0005
    FUSED_IMU_RT = 0x0085
    TELEMETRY = 0x0006
    QUALITY = 0x0007
    PATH_ITEM = 0x0201
    ZONE_ITEM = 0x0202
    USER_PAYLOAD = 0x0280


class TimestampKind(enum.Enum):
    LOCAL_MS = "local_ms"
    LOCAL_TICKS_64 = "local_1/64s"
    UNIX_MS = "unix_ms"


class PositionFlags(enum.IntFlag):
    """Flags byte of the position codes (reference §5.1)."""

    COORDS_UNAVAILABLE = 0x01
    TIMESTAMP_MS = 0x02
    BUTTON_1 = 0x04
    UPLOAD_READY = 0x08
    DOWNLOAD_REQUEST = 0x10
    BUTTON_2 = 0x20
    RELAYED = 0x40
    OUT_OF_GEOFENCE = 0x80


class PathMovement(enum.IntEnum):
    FORWARD = 0
    BACKWARD = 1
    ROTATE_RIGHT = 2
    ROTATE_LEFT = 3
    PAUSE = 4
    REPEAT = 5
    MOVE_TO_POINT = 6
    SET_SPEED = 7


ORIENT_MASK = 0x0FFF
ORIENT_CENTRE_OF_PAIR = 0x1000
ORIENT_NOT_APPLICABLE = 0x2000


class _Timestamped:
    """Conversions shared by frames with a device timestamp."""

    __slots__ = ()
    timestamp_raw: int

    @property
    def timestamp_kind(self) -> TimestampKind:
        return TimestampKind.UNIX_MS if self.code & 0x80 else TimestampKind.LOCAL_MS  # type: ignore[attr-defined]

    @property
    def timestamp_ms(self) -> float:
        """The timestamp in milliseconds of the device's clock (local or Unix)."""
        if self.timestamp_kind is TimestampKind.LOCAL_TICKS_64:
            return self.timestamp_raw * 1000.0 / 64.0
        return float(self.timestamp_raw)

    @property
    def device_time_s(self) -> float:
        """The timestamp in seconds of the device's clock (local since wake-up, or Unix)."""
        return self.timestamp_ms / 1000.0


def _maker(cls: type) -> Any:
    """A constructor for decoded frames that takes *every* field positionally.

    A frozen dataclass's ``__init__`` sets each field through ``object.__setattr__``, which was
    most of the parser's per-frame cost. This one fills the instance dict directly (generated
    like dataclasses generates ``__init__``): about 3× faster, and the object is equal to, and
    as frozen as, one built by ``__init__``.
    """
    names = [f.name for f in fields(cls)]
    body = "".join(f"    _d_[{n!r}] = {n}\n" for n in names)
    src = f"def make({', '.join(names)}):\n    _o_ = _new_(_cls_)\n    _d_ = _o_.__dict__\n" \
          f"{body}    return _o_\n"
    namespace: dict[str, Any] = {"_new_": object.__new__, "_cls_": cls}
    exec(src, namespace)
    return namespace["make"]


# --- position ---------------------------------------------------------------------------------

_POS_CM = struct.Struct("<IhhhBBHH")
_POS_MM = struct.Struct("<IiiiBBHH")
_POS_RT = struct.Struct("<qiiiBBHH")
_SPEED = struct.Struct("<hhh")
SPEED_ITEM_ID = 1


@dataclass(frozen=True)
class HedgehogPosition(_Timestamped):
    """0x0001 (cm, u32 local time), 0x0011 (mm, u32 local time), 0x0081 (mm, i64 Unix ms).

    Sent on every location update, also on a failed one (then ``position_valid`` is False and
    x/y/z must not be used). ``latency_ms`` is the time from ultrasound emission to sending
    (FW 5.88+, else 0). ``vx_m_s``… come from the optional 0x0081 speed item (None without it);
    ``extension`` keeps any 0x0081 tail the codec does not know, so encoding is exact.
    """

    code: int
    timestamp_raw: int
    x_m: float
    y_m: float
    z_m: float
    flags: int
    address: int
    orientation: int = ORIENT_NOT_APPLICABLE
    latency_ms: int = 0
    vx_m_s: float | None = None
    vy_m_s: float | None = None
    vz_m_s: float | None = None
    extension: bytes = b""

    @property
    def timestamp_kind(self) -> TimestampKind:
        if self.code == Code.POSITION_RT:
            return TimestampKind.UNIX_MS
        return TimestampKind.LOCAL_MS if self.flags & 0x02 else TimestampKind.LOCAL_TICKS_64

    @property
    def position_valid(self) -> bool:
        """Flags bit 0 clear: the coordinates are a real fix."""
        return not self.flags & PositionFlags.COORDS_UNAVAILABLE

    @property
    def relayed(self) -> bool:
        """Flags bit 6: the fix is for another hedgehog (relayed through this one or a modem)."""
        return bool(self.flags & PositionFlags.RELAYED)

    @property
    def heading_rad(self) -> float | None:
        """Orientation of a hedgehog pair in the XY plane, as the device reports it, or None.

        None when bit 13 says "not applicable", and also for an all-zero word, which is what
        firmware without the field (and unpaired beacons of old firmware) sends.
        """
        word = self.orientation
        if word & ORIENT_NOT_APPLICABLE or word == 0:
            return None
        return math.radians((word & ORIENT_MASK) / 10.0)

    @property
    def centre_of_pair(self) -> bool:
        return bool(self.orientation & ORIENT_CENTRE_OF_PAIR)

    def payload(self) -> bytes:
        try:
            if self.code == Code.POSITION_CM:
                if self.vx_m_s is not None or self.extension:
                    raise FrameError("only 0x0081 carries a speed item or an extension")
                return _POS_CM.pack(self.timestamp_raw, round(self.x_m * 100),
                                    round(self.y_m * 100), round(self.z_m * 100), self.flags,
                                    self.address, self.orientation, self.latency_ms)
            s = _POS_MM if self.code == Code.POSITION_MM else _POS_RT
            if self.code not in (Code.POSITION_MM, Code.POSITION_RT):
                raise FrameError(f"not a position code: 0x{self.code:04x}")
            body = s.pack(self.timestamp_raw, round(self.x_m * 1000), round(self.y_m * 1000),
                          round(self.z_m * 1000), self.flags, self.address, self.orientation,
                          self.latency_ms)
            if self.code == Code.POSITION_MM:
                if self.vx_m_s is not None or self.extension:
                    raise FrameError("only 0x0081 carries a speed item or an extension")
                return body
            if self.vx_m_s is not None:
                body += bytes([SPEED_ITEM_ID]) + _SPEED.pack(
                    round(self.vx_m_s * 1000), round((self.vy_m_s or 0.0) * 1000),
                    round((self.vz_m_s or 0.0) * 1000))
            return body + self.extension
        except struct.error as exc:
            raise FrameError(f"position 0x{self.code:04x}: {exc}") from exc


_new_position = _maker(HedgehogPosition)


def _dec_pos_cm(b: bytes | bytearray, o: int, n: int) -> HedgehogPosition:
    ts, x, y, z, fl, ad, orient, lat = _POS_CM.unpack_from(b, o)
    return _new_position(0x0001, ts, x / 100, y / 100, z / 100, fl, ad, orient, lat, None, None,
                         None, b"")


def _dec_pos_mm(b: bytes | bytearray, o: int, n: int) -> HedgehogPosition:
    ts, x, y, z, fl, ad, orient, lat = _POS_MM.unpack_from(b, o)
    return _new_position(0x0011, ts, x / 1000, y / 1000, z / 1000, fl, ad, orient, lat, None,
                         None, None, b"")


def _dec_pos_rt(b: bytes | bytearray, o: int, n: int) -> HedgehogPosition:
    ts, x, y, z, fl, ad, orient, lat = _POS_RT.unpack_from(b, o)
    vx = vy = vz = None
    pos, end = o + 26, o + n
    if pos + 7 <= end and b[pos] == SPEED_ITEM_ID:
        vxi, vyi, vzi = _SPEED.unpack_from(b, pos + 1)
        vx, vy, vz = vxi / 1000, vyi / 1000, vzi / 1000
        pos += 7
    return _new_position(0x0081, ts, x / 1000, y / 1000, z / 1000, fl, ad, orient, lat,
                         vx, vy, vz, bytes(b[pos:end]))


# --- stationary beacons -----------------------------------------------------------------------

_BEACON_CM = struct.Struct("<BhhhB")
_BEACON_MM = struct.Struct("<BiiiB")


@dataclass(frozen=True)
class StationaryBeacon:
    address: int
    x_m: float
    y_m: float
    z_m: float
    flags: int = 0

    @property
    def location_valid(self) -> bool:
        """0x0012 record flags bit 0 clear (the 0x0002 record's byte is reserved, always 0)."""
        return not self.flags & 0x01


@dataclass(frozen=True)
class BeaconPositions:
    """0x0002 (cm) / 0x0012 (mm): the frozen map of stationary beacons, repeated every 10 s."""

    code: int
    beacons: tuple[StationaryBeacon, ...]

    def payload(self) -> bytes:
        if self.code not in (Code.BEACONS_CM, Code.BEACONS_MM):
            raise FrameError(f"not a beacon-list code: 0x{self.code:04x}")
        scale, s = (100, _BEACON_CM) if self.code == Code.BEACONS_CM else (1000, _BEACON_MM)
        if len(self.beacons) * s.size + 1 > MAX_PAYLOAD:
            raise FrameError(f"too many beacons for one frame: {len(self.beacons)}")
        try:
            return bytes([len(self.beacons)]) + b"".join(
                s.pack(bc.address, round(bc.x_m * scale), round(bc.y_m * scale),
                       round(bc.z_m * scale), bc.flags) for bc in self.beacons)
        except struct.error as exc:
            raise FrameError(f"beacons 0x{self.code:04x}: {exc}") from exc


def _dec_beacons(code: int) -> Any:
    scale, s = (100, _BEACON_CM) if code == Code.BEACONS_CM else (1000, _BEACON_MM)

    def dec(b: bytes | bytearray, o: int, n: int) -> BeaconPositions:
        count = b[o]
        if 1 + count * s.size != n:
            raise FrameError(f"0x{code:04x}: {count} beacons do not fill {n} payload bytes")
        out = []
        for i in range(count):
            ad, x, y, z, fl = s.unpack_from(b, o + 1 + i * s.size)
            out.append(StationaryBeacon(ad, x / scale, y / scale, z / scale, fl))
        return BeaconPositions(code, tuple(out))

    return dec


# --- raw IMU ----------------------------------------------------------------------------------

_RAW_IMU = struct.Struct("<9hB5xIB3x")
_RAW_IMU_RT = struct.Struct("<9hB5xqB3x")


@dataclass(frozen=True)
class RawImu(_Timestamped):
    """0x0003 (u32 local ms) / 0x0083 (Unix ms): accelerometer, gyroscope, compass at ~100 Hz.

    ``flags``: bit 0 accelerometer, bit 1 gyroscope, bit 2 compass not available.
    """

    code: int
    acc_x_m_s2: float
    acc_y_m_s2: float
    acc_z_m_s2: float
    gyro_x_rad_s: float
    gyro_y_rad_s: float
    gyro_z_rad_s: float
    compass_x_gauss: float
    compass_y_gauss: float
    compass_z_gauss: float
    address: int
    timestamp_raw: int
    flags: int = 0

    @property
    def acc_valid(self) -> bool:
        return not self.flags & 0x01

    @property
    def gyro_valid(self) -> bool:
        return not self.flags & 0x02

    @property
    def compass_valid(self) -> bool:
        return not self.flags & 0x04

    def payload(self) -> bytes:
        if self.code not in (Code.RAW_IMU, Code.RAW_IMU_RT):
            raise FrameError(f"not a raw-IMU code: 0x{self.code:04x}")
        s = _RAW_IMU if self.code == Code.RAW_IMU else _RAW_IMU_RT
        a, g = ACC_M_S2_PER_LSB, GYRO_RAD_S_PER_LSB
        try:
            return s.pack(
                round(self.acc_x_m_s2 / a), round(self.acc_y_m_s2 / a), round(self.acc_z_m_s2 / a),
                round(self.gyro_x_rad_s / g), round(self.gyro_y_rad_s / g),
                round(self.gyro_z_rad_s / g),
                round(self.compass_x_gauss / COMPASS_XY_GAUSS_PER_LSB),
                round(self.compass_y_gauss / COMPASS_XY_GAUSS_PER_LSB),
                round(self.compass_z_gauss / COMPASS_Z_GAUSS_PER_LSB),
                self.address, self.timestamp_raw, self.flags)
        except struct.error as exc:
            raise FrameError(f"raw IMU 0x{self.code:04x}: {exc}") from exc


def _dec_raw_imu(code: int) -> Any:
    s = _RAW_IMU if code == Code.RAW_IMU else _RAW_IMU_RT
    new = _maker(RawImu)
    a, g, cxy, cz = ACC_M_S2_PER_LSB, GYRO_RAD_S_PER_LSB, COMPASS_XY_GAUSS_PER_LSB, \
        COMPASS_Z_GAUSS_PER_LSB

    def dec(b: bytes | bytearray, o: int, n: int) -> RawImu:
        ax, ay, az, gx, gy, gz, mx, my, mz, ad, ts, fl = s.unpack_from(b, o)
        return new(code, ax * a, ay * a, az * a, gx * g, gy * g, gz * g, mx * cxy, my * cxy,
                      mz * cz, ad, ts, fl)

    return dec


# --- raw distances ----------------------------------------------------------------------------

_DIST = struct.Struct("<BBIBBIBBIBBIBIHB")
_DIST_RT = struct.Struct("<BBIBBIBBIBBIBqHB")


@dataclass(frozen=True)
class Distance:
    """One of the four distance slots; ``beacon_address`` 0 means the slot is empty."""

    beacon_address: int
    distance_m: float
    flags: int = 0

    @property
    def valid(self) -> bool:
        return self.beacon_address != 0 and not self.flags & 0x01


@dataclass(frozen=True)
class RawDistances(_Timestamped):
    """0x0004 (u32 local ms) / 0x0084 (Unix ms): hedgehog-to-beacon distances of one update."""

    code: int
    address: int
    distances: tuple[Distance, Distance, Distance, Distance]
    timestamp_raw: int
    latency_ms: int = 0

    def payload(self) -> bytes:
        if self.code not in (Code.DISTANCES, Code.DISTANCES_RT):
            raise FrameError(f"not a distances code: 0x{self.code:04x}")
        if len(self.distances) != 4:
            raise FrameError(f"distances: exactly 4 slots, got {len(self.distances)}")
        s = _DIST if self.code == Code.DISTANCES else _DIST_RT
        items: list[int] = []
        for d in self.distances:
            items += (d.beacon_address, round(d.distance_m * 1000), d.flags)
        try:
            return s.pack(self.address, *items, self.timestamp_raw, self.latency_ms, 0)
        except struct.error as exc:
            raise FrameError(f"distances 0x{self.code:04x}: {exc}") from exc


def _dec_distances(code: int) -> Any:
    s = _DIST if code == Code.DISTANCES else _DIST_RT
    new, new_slot = _maker(RawDistances), _maker(Distance)

    def dec(b: bytes | bytearray, o: int, n: int) -> RawDistances:
        v = s.unpack_from(b, o)
        slots = tuple(new_slot(v[i], v[i + 1] / 1000, v[i + 2]) for i in (1, 4, 7, 10))
        return new(code, v[0], slots, v[13], v[14])

    return dec


# --- fused IMU --------------------------------------------------------------------------------

_FUSED = struct.Struct("<3i4h3h3hBxIB3x")
_FUSED_RT = struct.Struct("<3i4h3h3hBxqB3x")


@dataclass(frozen=True)
class FusedImu(_Timestamped):
    """0x0005 (u32 local ms) / 0x0085 (Unix ms): the beacon's own fusion of IMU and position.

    Quaternion components are unit-normalised (the wire carries them × 10000). ``flags``: bit 0
    location, bit 1 quaternion, bit 2 velocity, bit 3 acceleration not available.
    """

    code: int
    x_m: float
    y_m: float
    z_m: float
    qw: float
    qx: float
    qy: float
    qz: float
    vx_m_s: float
    vy_m_s: float
    vz_m_s: float
    ax_m_s2: float
    ay_m_s2: float
    az_m_s2: float
    address: int
    timestamp_raw: int
    flags: int = 0

    @property
    def yaw_rad(self) -> float:
        """Rotation about z of the quaternion (ZYX convention), in (−π, π]."""
        w, x, y, z = self.qw, self.qx, self.qy, self.qz
        return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))

    @property
    def position_valid(self) -> bool:
        return not self.flags & 0x01

    @property
    def quaternion_valid(self) -> bool:
        return not self.flags & 0x02

    @property
    def velocity_valid(self) -> bool:
        return not self.flags & 0x04

    @property
    def acceleration_valid(self) -> bool:
        return not self.flags & 0x08

    def payload(self) -> bytes:
        if self.code not in (Code.FUSED_IMU, Code.FUSED_IMU_RT):
            raise FrameError(f"not a fused-IMU code: 0x{self.code:04x}")
        s = _FUSED if self.code == Code.FUSED_IMU else _FUSED_RT
        q = QUAT_SCALE
        try:
            return s.pack(
                round(self.x_m * 1000), round(self.y_m * 1000), round(self.z_m * 1000),
                round(self.qw * q), round(self.qx * q), round(self.qy * q), round(self.qz * q),
                round(self.vx_m_s * 1000), round(self.vy_m_s * 1000), round(self.vz_m_s * 1000),
                round(self.ax_m_s2 * 1000), round(self.ay_m_s2 * 1000),
                round(self.az_m_s2 * 1000), self.address, self.timestamp_raw, self.flags)
        except struct.error as exc:
            raise FrameError(f"fused IMU 0x{self.code:04x}: {exc}") from exc


def _dec_fused(code: int) -> Any:
    s = _FUSED if code == Code.FUSED_IMU else _FUSED_RT
    new = _maker(FusedImu)

    def dec(b: bytes | bytearray, o: int, n: int) -> FusedImu:
        x, y, z, qw, qx, qy, qz, vx, vy, vz, ax, ay, az, ad, ts, fl = s.unpack_from(b, o)
        return new(code, x / 1000, y / 1000, z / 1000, qw / 10000, qx / 10000, qy / 10000,
                        qz / 10000, vx / 1000, vy / 1000, vz / 1000, ax / 1000, ay / 1000,
                        az / 1000, ad, ts, fl)

    return dec


# --- telemetry, quality -----------------------------------------------------------------------

_TELEMETRY = struct.Struct("<HbB12x")
_QUALITY = struct.Struct("<BBB13x")


@dataclass(frozen=True)
class Telemetry:
    """0x0006: battery voltage and radio signal strength of a beacon."""

    battery_v: float
    rssi_dbm: int
    address: int
    code: int = Code.TELEMETRY

    def payload(self) -> bytes:
        try:
            return _TELEMETRY.pack(round(self.battery_v * 1000), self.rssi_dbm, self.address)
        except struct.error as exc:
            raise FrameError(f"telemetry: {exc}") from exc


@dataclass(frozen=True)
class Quality:
    """0x0007: positioning quality (%) and geofencing alarm (0 none, else the zone index)."""

    address: int
    quality_pct: int
    geofence_zone: int = 0
    code: int = Code.QUALITY

    def payload(self) -> bytes:
        try:
            return _QUALITY.pack(self.address, self.quality_pct, self.geofence_zone)
        except struct.error as exc:
            raise FrameError(f"quality: {exc}") from exc


# --- 0x4A write-to-user-device packets --------------------------------------------------------

_PATH = struct.Struct("<BBBhhh3x")
_ZONE = struct.Struct("<BBBBB8i")
_USER_TS = struct.Struct("<q")


@dataclass(frozen=True)
class PathItem:
    """0x4A/0x0201: one movement-path item uploaded from the Dashboard (the host ACKs each).

    The parameters' unit depends on ``movement`` (:class:`PathMovement`): distance cm, angle
    degrees, pause ms, target X/Y/Z cm, speed %; so they stay raw integers.
    """

    movement: int
    item_index: int
    item_count: int
    param1: int
    param2: int = 0
    param3: int = 0
    code: int = Code.PATH_ITEM
    packet_type: ClassVar[int] = TYPE_WRITE

    def payload(self) -> bytes:
        try:
            return _PATH.pack(self.movement, self.item_index, self.item_count, self.param1,
                              self.param2, self.param3)
        except struct.error as exc:
            raise FrameError(f"path item: {exc}") from exc


@dataclass(frozen=True)
class ZoneItem:
    """0x4A/0x0202: a chunk of up to four points of one geofencing polygon (always 4 slots)."""

    zone_index: int
    point_count: int
    first_point_index: int
    flags: int
    zone_count: int
    points: tuple[tuple[float, float], ...]
    code: int = Code.ZONE_ITEM
    packet_type: ClassVar[int] = TYPE_WRITE

    def payload(self) -> bytes:
        if len(self.points) != 4:
            raise FrameError(f"zone item: exactly 4 point slots, got {len(self.points)}")
        coords = [round(c * 1000) for p in self.points for c in p]
        try:
            return _ZONE.pack(self.zone_index, self.point_count, self.first_point_index,
                              self.flags, self.zone_count, *coords)
        except struct.error as exc:
            raise FrameError(f"zone item: {exc}") from exc


@dataclass(frozen=True)
class UserPayload(_Timestamped):
    """0x4A/0x0280: generic user data relayed by the system, stamped with Unix ms."""

    timestamp_raw: int
    data: bytes
    code: int = Code.USER_PAYLOAD
    packet_type: ClassVar[int] = TYPE_WRITE

    @property
    def timestamp_kind(self) -> TimestampKind:
        return TimestampKind.UNIX_MS

    def payload(self) -> bytes:
        if len(self.data) > MAX_PAYLOAD - 8:
            raise FrameError(f"user payload: at most {MAX_PAYLOAD - 8} bytes")
        return _USER_TS.pack(self.timestamp_raw) + bytes(self.data)


@dataclass(frozen=True)
class UnknownFrame:
    """A CRC-valid frame whose (type, code) the codec does not know: reported, not dropped."""

    packet_type: int
    code: int
    data: bytes

    def payload(self) -> bytes:
        return bytes(self.data)


Frame = (HedgehogPosition | BeaconPositions | RawImu | RawDistances | FusedImu | Telemetry
         | Quality | PathItem | ZoneItem | UserPayload | UnknownFrame)


def _dec_zone(b: bytes | bytearray, o: int, n: int) -> ZoneItem:
    zi, pc, fp, fl, zc, *c = _ZONE.unpack_from(b, o)
    pts = tuple((c[i] / 1000, c[i + 1] / 1000) for i in range(0, 8, 2))
    return ZoneItem(zi, pc, fp, fl, zc, pts)


def _dec_user(b: bytes | bytearray, o: int, n: int) -> UserPayload:
    return UserPayload(_USER_TS.unpack_from(b, o)[0], bytes(b[o + 8:o + n]))


@dataclass(frozen=True)
class CodeSpec:
    """What the parser checks in a header before waiting for the payload."""

    packet_type: int
    code: int
    lengths: frozenset[int]
    decode: Any


def _range(minimum: int, step: int) -> frozenset[int]:
    return frozenset(range(minimum, MAX_PAYLOAD + 1, step))


_SPECS = [
    CodeSpec(TYPE_STREAM, Code.POSITION_CM, frozenset({16}), _dec_pos_cm),
    CodeSpec(TYPE_STREAM, Code.POSITION_MM, frozenset({22}), _dec_pos_mm),
    CodeSpec(TYPE_STREAM, Code.POSITION_RT, _range(26, 1), _dec_pos_rt),
    CodeSpec(TYPE_STREAM, Code.BEACONS_CM, _range(1, 8), _dec_beacons(Code.BEACONS_CM)),
    CodeSpec(TYPE_STREAM, Code.BEACONS_MM, _range(1, 14), _dec_beacons(Code.BEACONS_MM)),
    CodeSpec(TYPE_STREAM, Code.RAW_IMU, frozenset({32}), _dec_raw_imu(Code.RAW_IMU)),
    CodeSpec(TYPE_STREAM, Code.RAW_IMU_RT, frozenset({36}), _dec_raw_imu(Code.RAW_IMU_RT)),
    CodeSpec(TYPE_STREAM, Code.DISTANCES, frozenset({32}), _dec_distances(Code.DISTANCES)),
    CodeSpec(TYPE_STREAM, Code.DISTANCES_RT, frozenset({36}), _dec_distances(Code.DISTANCES_RT)),
    CodeSpec(TYPE_STREAM, Code.FUSED_IMU, frozenset({42}), _dec_fused(Code.FUSED_IMU)),
    CodeSpec(TYPE_STREAM, Code.FUSED_IMU_RT, frozenset({46}), _dec_fused(Code.FUSED_IMU_RT)),
    CodeSpec(TYPE_STREAM, Code.TELEMETRY, frozenset({16}),
             lambda b, o, n: Telemetry(*_tele(b, o))),
    CodeSpec(TYPE_STREAM, Code.QUALITY, frozenset({16}),
             lambda b, o, n: Quality(*_QUALITY.unpack_from(b, o))),
    CodeSpec(TYPE_WRITE, Code.PATH_ITEM, frozenset({12}),
             lambda b, o, n: PathItem(*_PATH.unpack_from(b, o))),
    CodeSpec(TYPE_WRITE, Code.ZONE_ITEM, frozenset({37}), _dec_zone),
    CodeSpec(TYPE_WRITE, Code.USER_PAYLOAD, _range(8, 1), _dec_user),
]


def _tele(b: bytes | bytearray, o: int) -> tuple[float, int, int]:
    mv, rssi, ad = _TELEMETRY.unpack_from(b, o)
    return mv / 1000, rssi, ad


SPECS: dict[int, CodeSpec] = {(s.packet_type << 16) | s.code: s for s in _SPECS}
"""Keyed by ``packet_type << 16 | code``."""

DEVICE_PACKET_TYPES = frozenset({TYPE_STREAM, TYPE_WRITE})


def packet_type_of(frame: Frame) -> int:
    """0x4A for the written items (and an unknown frame's own type), else the stream's 0x47."""
    if isinstance(frame, PathItem | ZoneItem | UserPayload | UnknownFrame):
        return frame.packet_type
    return TYPE_STREAM


def decode_payload(packet_type: int, code: int, payload: bytes | bytearray, offset: int = 0,
                   length: int | None = None) -> Frame:
    """The typed frame for one payload whose CRC was already checked.

    Raises :class:`FrameError` when a known code's payload length or content is inconsistent.
    """
    n = len(payload) - offset if length is None else length
    spec = SPECS.get((packet_type << 16) | code)
    if spec is None:
        return UnknownFrame(packet_type, code, bytes(payload[offset:offset + n]))
    if n not in spec.lengths:
        raise FrameError(f"0x{packet_type:02x}/0x{code:04x}: bad payload length {n}")
    return spec.decode(payload, offset, n)


def encode_frame(packet_type: int, code: int, payload: bytes) -> bytes:
    """A complete device-to-host frame: header, payload and CRC."""
    if len(payload) > MAX_PAYLOAD:
        raise FrameError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    return append_crc(bytes((DEST_HOST, packet_type, code & 0xFF, code >> 8, len(payload)))
                      + payload)


def encode(frame: Frame) -> bytes:
    """The exact wire bytes of any frame (the inverse of the parser)."""
    return encode_frame(packet_type_of(frame), frame.code, frame.payload())


def encode_write_ack(hedgehog_address: int, code: int) -> bytes:
    """Host→device success reply to a 0x4A packet (6 bytes, no length byte)."""
    return append_crc(bytes((hedgehog_address, TYPE_WRITE, code & 0xFF, code >> 8)))


def as_dict(frame: Frame) -> dict[str, Any]:
    """A JSON-ready view: ``code``, ``type``, every field (units in names) and derived values."""
    out: dict[str, Any] = {
        "code": f"0x{frame.code:04x}",
        "type": type(frame).__name__,
        "packet_type": f"0x{packet_type_of(frame):02x}",
    }
    for f in fields(frame):
        if f.name not in ("code", "packet_type"):
            out[f.name] = _jsonable(getattr(frame, f.name))
    for prop in ("timestamp_kind", "device_time_s", "position_valid", "heading_rad", "yaw_rad"):
        if hasattr(frame, prop):
            out[prop] = _jsonable(getattr(frame, prop))
    return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, enum.Enum):
        return v.value
    if isinstance(v, bytes | bytearray):
        return v.hex()
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    if hasattr(v, "__dataclass_fields__"):
        return {f.name: _jsonable(getattr(v, f.name)) for f in fields(v)}
    return v
