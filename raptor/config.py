"""The runtime configuration: a TOML file turned into frozen dataclasses, every key checked.

``load_config(path)`` reads the file (``systemd/raptor.toml`` is the documented example) and
returns a :class:`Config` or raises :class:`raptor.errors.ConfigError` naming the file, the
dotted key and what is allowed. Unknown keys are errors too (a misspelt key silently falling
back to its default is how robots drive into walls). ``check_devices=True`` also requires
every configured device path to exist as a character device.

The ``[estimator]`` table is read against the estimator's own frozen ``EkfConfig``: its keys
are that dataclass's fields, typed as annotated, and the dataclass's own checks become config
errors for the ``estimator`` key.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
import os
import stat
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from raptor.errors import ConfigError
from raptor.tomlcheck import Table, build_dataclass, read_toml

if TYPE_CHECKING:  # imported when read (the estimator pulls in numpy and filterpy)
    from raptor.estimation.config import EkfConfig

if TYPE_CHECKING:
    from raptor.bed import Bed
    from raptor.energy_model import EnergyModel
    from raptor.mission.blocked import BlockedConfig

BAUD_RATES = (2400, 9600, 19200, 38400, 57600, 115200, 230400, 460800)


class Side(enum.StrEnum):
    LEFT = "left"
    RIGHT = "right"


class Axle(enum.StrEnum):
    FRONT = "front"
    BACK = "back"


@dataclass(frozen=True)
class MotorConfig:
    """One RoboClaw channel: which side of the robot it drives and the sign that makes
    positive QPPS (and rising encoder counts) mean forward."""

    side: Side
    sign: int


@dataclass(frozen=True)
class RoboclawConfig:
    name: str
    axle: Axle
    path: str
    baudrate: int
    address: int
    serial_timeout_s: float
    reply_margin_s: float
    retries: int
    m1: MotorConfig
    m2: MotorConfig


@dataclass(frozen=True)
class HedgehogConfig:
    path: str
    baudrate: int
    latency_s: float  # the device's own measurement-to-send delay its timestamps do not show


@dataclass(frozen=True)
class DevicesConfig:
    roboclaw_front: RoboclawConfig
    roboclaw_back: RoboclawConfig
    hedgehog: HedgehogConfig

    @property
    def roboclaws(self) -> tuple[RoboclawConfig, RoboclawConfig]:
        return (self.roboclaw_front, self.roboclaw_back)


@dataclass(frozen=True)
class GeometryConfig:
    wheel_diameter_m: float
    track_m: float
    encoder_counts_per_rev: float
    body_length_m: float
    body_width_m: float

    @property
    def counts_per_m(self) -> float:
        return self.encoder_counts_per_rev / (math.pi * self.wheel_diameter_m)


@dataclass(frozen=True)
class LimitsConfig:
    max_speed_m_s: float
    max_accel_m_s2: float
    max_omega_rad_s: float
    max_alpha_rad_s2: float
    max_wheel_speed_m_s: float
    battery_cutoff_v: float
    battery_cutoff_delay_s: float
    max_overrun_s: float
    device_timeout_s: float


@dataclass(frozen=True)
class ControlConfig:
    rate_hz: float
    row_speed_m_s: float
    transition_speed_m_s: float
    min_speed_m_s: float
    heading_gain: float
    cross_track_gain: float
    cross_track_softening_m_s: float
    turn_gain: float
    turn_min_omega_rad_s: float
    heading_tolerance_rad: float
    align_tolerance_rad: float
    position_tolerance_m: float
    status_period_s: float


@dataclass(frozen=True)
class MissionConfig:
    bed_length_m: float
    bed_width_m: float
    bed_margin_m: float
    state_dir: str
    plan_path: str
    auto_resume: bool
    resume_after_restart: bool
    beacon_timeout_s: float
    initial_yaw_rad: float
    journal_period_s: float
    bed_file: str = ""                # raptor.bed/1 file or shipped bed name; "" = rectangle
    battery_margin: float = 0.25      # a plan's predicted energy × (1 + margin) must be left
    battery_cutoff_soc: float = 0.10  # below this state of charge: end the row and stop


@dataclass(frozen=True)
class CaptureConfig:
    enabled: bool
    directory: str
    max_file_mb: float
    max_file_s: float
    retention_mb: float


class LinkLossPolicy(enum.StrEnum):
    CONTINUE = "continue"
    PAUSE = "pause"


class ZenohMode(enum.StrEnum):
    PEER = "peer"
    CLIENT = "client"


@dataclass(frozen=True)
class LinkTls:
    """TLS for the Zenoh link; ``mutual`` asks peers for a certificate signed by ``ca_path``."""

    ca_path: str
    cert_path: str | None  # a laptop tool may connect with the CA only (the runtime needs all)
    key_path: str | None
    mutual: bool = False


@dataclass(frozen=True)
class LinkAuth:
    """User/password authentication. Connecting: ``user`` and ``password_file`` (a file holding
    only the password, mode 0600). Listening: ``dictionary_file`` (one ``user:password`` per
    line) names who may connect. A node may do both."""

    user: str | None = None
    password_file: str | None = None
    dictionary_file: str | None = None


@dataclass(frozen=True)
class LinkConfig:
    """The ``[link]`` section of the runtime config, the one model of it (the robot link,
    :mod:`raptor.link.config` adapts it to Zenoh).

    ``listen`` / ``connect`` are Zenoh endpoints (``tcp/127.0.0.1:7447``, ``tls/…``);
    multicast and gossip scouting are always off. ``operators`` / ``viewers`` are the
    identities (user names or certificate common names) allowed to command / only to watch;
    empty ``operators`` means every authenticated peer may command (only sensible on loopback).
    ``robots`` / ``planners``: identities that may serve their own robot keys / the planner
    (for a robot that other robots or a planner service connect to directly).
    """

    robot_name: str
    enabled: bool = True
    prefix: str = "raptor"
    mode: ZenohMode = ZenohMode.PEER
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    pose_rate_hz: float = 10.0
    state_rate_hz: float = 1.0
    telemetry_rate_hz: float = 1.0
    on_link_loss: LinkLossPolicy = LinkLossPolicy.CONTINUE
    auth: LinkAuth | None = None
    tls: LinkTls | None = None
    operators: tuple[str, ...] = ()
    viewers: tuple[str, ...] = ()
    robots: tuple[str, ...] = ()
    planners: tuple[str, ...] = ()


@dataclass(frozen=True)
class Config:
    path: str
    robot_name: str
    devices: DevicesConfig
    geometry: GeometryConfig
    limits: LimitsConfig
    control: ControlConfig
    mission: MissionConfig
    estimator: EkfConfig
    link: LinkConfig
    capture: CaptureConfig
    energy: EnergyModel = dataclasses.field(default_factory=lambda: _energy(None))
    blocked: BlockedConfig = dataclasses.field(default_factory=lambda: _blocked(None))

    @functools.cached_property
    def bed(self) -> Bed:
        """The robot's bed: ``mission.bed_file`` (a path relative to the config file, or a
        shipped bed's name), else the ``bed_length_m`` × ``bed_width_m`` rectangle. Parsed once
        (:func:`parse_config` asks for it, so a bad file is a config error at start-up, never
        a parse of a big bed on the control loop); not a field, so the capture's config
        header and ``dataclasses.replace`` are as before."""
        return _robot_bed(self.path, self.mission)


def _motor(t: Table) -> MotorConfig:
    side = t.choice("side", Side)
    sign = t.integer("sign", lo=-1, hi=1)
    if sign == 0:
        raise t.error("sign", "must be 1 or -1, got 0")
    t.finish()
    return MotorConfig(side, sign)


def _roboclaw(t: Table, name: str, axle: Axle, default_path: str) -> RoboclawConfig:
    path = t.string("path", default_path)
    baudrate = t.integer("baudrate", 38400, lo=2400, hi=460800)
    if baudrate not in BAUD_RATES:
        raise t.error("baudrate", f"must be one of {', '.join(map(str, BAUD_RATES))}, "
                                  f"got {baudrate}")
    cfg = RoboclawConfig(
        name=name, axle=axle, path=path, baudrate=baudrate,
        address=t.integer("address", 0x80, lo=0x80, hi=0x87),
        serial_timeout_s=t.number("serial_timeout_s", 0.5, lo=0.1, hi=25.5),
        reply_margin_s=t.number("reply_margin_s", 0.015, lo=0.001, hi=1.0),
        retries=t.integer("retries", 2, lo=0, hi=5),
        m1=_motor(t.table("m1")), m2=_motor(t.table("m2")),
    )
    t.finish()
    if cfg.m1.side is cfg.m2.side:
        raise t.error("m2.side", f"m1 and m2 both drive the {cfg.m1.side.value} side; one "
                                 "channel must drive each side")
    return cfg


def _devices(t: Table) -> DevicesConfig:
    hh = t.table("hedgehog")
    hedgehog = HedgehogConfig(path=hh.string("path", "/dev/raptor/hedgehog"),
                              baudrate=hh.integer("baudrate", 115200, lo=2400, hi=460800),
                              latency_s=hh.number("latency_s", 0.06, lo=0.0, hi=2.0))
    hh.finish()
    cfg = DevicesConfig(
        roboclaw_front=_roboclaw(t.table("roboclaw_front"), "roboclaw_front", Axle.FRONT,
                                 "/dev/raptor/roboclaw-front"),
        roboclaw_back=_roboclaw(t.table("roboclaw_back"), "roboclaw_back", Axle.BACK,
                                "/dev/raptor/roboclaw-back"),
        hedgehog=hedgehog,
    )
    t.finish()
    if os.path.realpath(cfg.roboclaw_front.path) == os.path.realpath(cfg.roboclaw_back.path):
        raise t.error("roboclaw_back.path", "is the same device as roboclaw_front.path")
    return cfg


def _geometry(t: Table) -> GeometryConfig:
    cfg = GeometryConfig(
        wheel_diameter_m=t.number("wheel_diameter_m", lo=0.01, hi=1.0),
        track_m=t.number("track_m", lo=0.05, hi=2.0),
        encoder_counts_per_rev=t.number("encoder_counts_per_rev", lo=1.0, hi=1e7),
        body_length_m=t.number("body_length_m", 0.39, lo=0.05, hi=5.0),
        body_width_m=t.number("body_width_m", 0.35, lo=0.05, hi=5.0),
    )
    t.finish()
    return cfg


def _limits(t: Table) -> LimitsConfig:
    cfg = LimitsConfig(
        max_speed_m_s=t.number("max_speed_m_s", 0.3, lo=0.0, hi=5.0, lo_open=True),
        max_accel_m_s2=t.number("max_accel_m_s2", 0.5, lo=0.0, hi=20.0, lo_open=True),
        max_omega_rad_s=t.number("max_omega_rad_s", 1.0, lo=0.0, hi=20.0, lo_open=True),
        max_alpha_rad_s2=t.number("max_alpha_rad_s2", 3.0, lo=0.0, hi=100.0, lo_open=True),
        max_wheel_speed_m_s=t.number("max_wheel_speed_m_s", 0.5, lo=0.0, hi=5.0, lo_open=True),
        battery_cutoff_v=t.number("battery_cutoff_v", 10.5, lo=0.0, hi=60.0),
        battery_cutoff_delay_s=t.number("battery_cutoff_delay_s", 2.0, lo=0.0, hi=60.0),
        max_overrun_s=t.number("max_overrun_s", 0.2, lo=0.0, hi=10.0, lo_open=True),
        device_timeout_s=t.number("device_timeout_s", 0.25, lo=0.0, hi=10.0, lo_open=True),
    )
    t.finish()
    return cfg


def _control(t: Table, limits: LimitsConfig) -> ControlConfig:
    cfg = ControlConfig(
        rate_hz=t.number("rate_hz", 50.0, lo=1.0, hi=500.0),
        row_speed_m_s=t.number("row_speed_m_s", 0.2, lo=0.0, hi=5.0, lo_open=True),
        transition_speed_m_s=t.number("transition_speed_m_s", 0.2, lo=0.0, hi=5.0,
                                      lo_open=True),
        min_speed_m_s=t.number("min_speed_m_s", 0.03, lo=0.0, hi=1.0, lo_open=True),
        heading_gain=t.number("heading_gain", 2.0, lo=0.0, hi=100.0),
        cross_track_gain=t.number("cross_track_gain", 1.5, lo=0.0, hi=100.0),
        cross_track_softening_m_s=t.number("cross_track_softening_m_s", 0.05, lo=0.0,
                                           hi=10.0, lo_open=True),
        turn_gain=t.number("turn_gain", 2.5, lo=0.0, hi=100.0, lo_open=True),
        turn_min_omega_rad_s=t.number("turn_min_omega_rad_s", 0.1, lo=0.0, hi=10.0),
        heading_tolerance_rad=t.number("heading_tolerance_rad", 0.02, lo=0.0, hi=0.5,
                                       lo_open=True),
        align_tolerance_rad=t.number("align_tolerance_rad", 0.1, lo=0.0, hi=1.0,
                                     lo_open=True),
        position_tolerance_m=t.number("position_tolerance_m", 0.05, lo=0.0, hi=1.0,
                                      lo_open=True),
        status_period_s=t.number("status_period_s", 1.0, lo=0.05, hi=60.0),
    )
    t.finish()
    for name in ("row_speed_m_s", "transition_speed_m_s", "min_speed_m_s"):
        if getattr(cfg, name) > limits.max_speed_m_s:
            raise t.error(name, f"must not exceed limits.max_speed_m_s "
                                f"({limits.max_speed_m_s:g}), got {getattr(cfg, name):g}")
    return cfg


def _mission(t: Table) -> MissionConfig:
    cfg = MissionConfig(
        bed_length_m=t.number("bed_length_m", lo=0.0, hi=100.0, lo_open=True),
        bed_width_m=t.number("bed_width_m", lo=0.0, hi=100.0, lo_open=True),
        bed_margin_m=t.number("bed_margin_m", 0.05, lo=0.0, hi=10.0),
        state_dir=t.string("state_dir", "/var/lib/raptor"),
        plan_path=t.string("plan_path", "", nonempty=False),
        auto_resume=t.boolean("auto_resume", True),
        resume_after_restart=t.boolean("resume_after_restart", True),
        beacon_timeout_s=t.number("beacon_timeout_s", 2.0, lo=0.0, hi=600.0, lo_open=True),
        initial_yaw_rad=t.number("initial_yaw_rad", 0.0, lo=-math.pi, hi=math.pi),
        journal_period_s=t.number("journal_period_s", 0.25, lo=0.05, hi=60.0),
        bed_file=t.string("bed_file", "", nonempty=False),
        battery_margin=t.number("battery_margin", 0.25, lo=0.0, hi=10.0),
        battery_cutoff_soc=t.number("battery_cutoff_soc", 0.10, lo=0.0, hi=0.9),
    )
    t.finish()
    return cfg


def _robot_bed(path: str, m: MissionConfig) -> Bed:
    """See :attr:`Config.bed`; a bad bed is a one-line ConfigError naming the key."""
    from raptor.bed import BedError, load_bed, rectangle

    if not m.bed_file:
        return rectangle(m.bed_length_m, m.bed_width_m)
    where = m.bed_file
    if "/" in where or where.endswith(".json"):
        where = os.path.join(os.path.dirname(os.path.abspath(path)), where)
    try:
        return load_bed(where)
    except BedError as exc:
        raise ConfigError(path, "mission.bed_file", " ".join(str(exc).split())) from exc


def _link(t: Table | None, robot_name: str) -> LinkConfig:
    if t is None:
        return LinkConfig(robot_name=robot_name, enabled=False)
    auth = tls = None
    if (a := t.table("auth", required=False)) is not None:
        auth = LinkAuth(user=a.string("user", None) if "user" in a.doc else None,
                        password_file=a.string("password_file") if "password_file" in a.doc
                        else None,
                        dictionary_file=a.string("dictionary_file")
                        if "dictionary_file" in a.doc else None)
        a.used.update(("user", "password_file", "dictionary_file"))
        a.finish()
        if (auth.user is None) != (auth.password_file is None):
            raise a.error("password_file" if auth.user else "user",
                          "user and password_file go together (to connect with a password)")
        if auth.user is None and auth.dictionary_file is None:
            raise a.error("dictionary_file", "give user + password_file (to connect) and/or "
                                             "dictionary_file (to accept connections)")
    if (s := t.table("tls", required=False)) is not None:
        tls = LinkTls(ca_path=s.string("ca_path"), cert_path=s.string("cert_path"),
                      key_path=s.string("key_path"), mutual=s.boolean("mutual", False))
        s.finish()
    cfg = LinkConfig(
        robot_name=robot_name,
        enabled=t.boolean("enabled", True),
        prefix=t.string("prefix", "raptor"),
        mode=t.choice("mode", ZenohMode, ZenohMode.PEER),
        listen=t.strings("listen", ["tcp/127.0.0.1:7447"]),
        connect=t.strings("connect", []),
        pose_rate_hz=t.number("pose_rate_hz", 10.0, lo=0.0, hi=50.0, lo_open=True),
        state_rate_hz=t.number("state_rate_hz", 1.0, lo=0.0, hi=50.0, lo_open=True),
        telemetry_rate_hz=t.number("telemetry_rate_hz", 1.0, lo=0.0, hi=50.0, lo_open=True),
        on_link_loss=t.choice("on_link_loss", LinkLossPolicy, LinkLossPolicy.CONTINUE),
        auth=auth, tls=tls,
        operators=t.strings("operators", []),
        viewers=t.strings("viewers", []),
        robots=t.strings("robots", []),
        planners=t.strings("planners", []),
    )
    t.finish()
    for name in ("listen", "connect"):
        for endpoint in getattr(cfg, name):
            proto, _, addr = endpoint.partition("/")
            if proto not in ("tcp", "udp", "tls", "quic", "unixsock-stream") or not addr:
                raise t.error(name, f"{endpoint!r} is not a Zenoh endpoint like "
                                    "'tcp/127.0.0.1:7447'")
    if cfg.enabled and cfg.mode is ZenohMode.CLIENT and not cfg.connect:
        raise t.error("connect", "client mode needs at least one endpoint to connect to")
    return cfg


def _capture(t: Table) -> CaptureConfig:
    cfg = CaptureConfig(
        enabled=t.boolean("enabled", True),
        directory=t.string("directory", "/var/lib/raptor/captures"),
        max_file_mb=t.number("max_file_mb", 64.0, lo=0.1, hi=1e5),
        max_file_s=t.number("max_file_s", 3600.0, lo=1.0, hi=1e6),
        retention_mb=t.number("retention_mb", 1024.0, lo=1.0, hi=1e7),
    )
    t.finish()
    return cfg


def _ekf_config_class() -> type:
    from raptor.estimation import EkfConfig

    return EkfConfig


#: EkfConfig fields that follow from [geometry] (one source of truth for the wheels)
_DERIVED_FROM_GEOMETRY = {"metres_per_count": "wheel_diameter_m and encoder_counts_per_rev",
                          "track_width_m": "track_m"}


def _estimator(t: Table, cls: type, geometry: GeometryConfig) -> Any:
    """The estimator's config: its own keys from ``[estimator]`` (through its
    ``from_mapping`` when it has one), its wheel geometry from ``[geometry]``."""
    for name, source in _DERIVED_FROM_GEOMETRY.items():
        if name in t.doc:
            raise t.error(name, f"follows from geometry.{source}; set it there")
    if hasattr(cls, "from_mapping"):
        cfg = cls.from_mapping(t.doc, t.path, prefix=t.where)
        t.used.update(t.doc)
    else:
        cfg = build_dataclass(t, cls)
    names = {f.name for f in dataclasses.fields(cls)}
    derived = {"metres_per_count": 1.0 / geometry.counts_per_m, "track_width_m": geometry.track_m}
    try:
        return dataclasses.replace(cfg, **{k: v for k, v in derived.items() if k in names})
    except ConfigError as exc:
        raise ConfigError(t.path, f"geometry (as estimator.{exc.key})",
                          str(exc).split(": ", 2)[-1]) from None
    except (ValueError, TypeError) as exc:
        raise ConfigError(t.path, "geometry", str(exc)) from exc


def _energy(t: Table | None) -> EnergyModel:
    """``[energy]``: the parameters of :class:`raptor.energy.EnergyModel` (each optional; the
    defaults are assumptions until fitted on the robot)."""
    from raptor.energy_model import EnergyModel
    return build_dataclass(t, EnergyModel) if t is not None else EnergyModel()


def _blocked(t: Table | None) -> BlockedConfig:
    """``[blocked]``: :class:`raptor.mission.blocked.BlockedConfig` (each key optional)."""
    from raptor.mission.blocked import BlockedConfig
    return build_dataclass(t, BlockedConfig) if t is not None else BlockedConfig()


def _check_device(path: str, key: str, device_path: str) -> None:
    try:
        st = os.stat(device_path)
    except OSError as exc:
        raise ConfigError(path, key, f"no such device {device_path!r} ({exc.strerror})") \
            from exc
    if not stat.S_ISCHR(st.st_mode):
        raise ConfigError(path, key, f"{device_path!r} is not a character device")


_TABLES = ("robot", "devices", "geometry", "limits", "control", "mission", "estimator", "link",
           "capture", "energy", "blocked")


def parse_config(doc: dict[str, Any], path: str = "<config>",
                 ekf_config_class: type | None = None) -> Config:
    """Validate a decoded TOML document; see :func:`load_config`."""
    root = Table(path, "", doc).only(*_TABLES)
    robot = root.table("robot")
    robot_name = robot.string("name")
    if not all(c.isalnum() or c in "-_" for c in robot_name):
        raise robot.error("name", f"may contain only letters, digits, '-' and '_', "
                                  f"got {robot_name!r}")
    robot.finish()
    limits = _limits(root.table("limits"))
    geometry = _geometry(root.table("geometry"))
    cfg_estimator = root.table("estimator", required=False) or Table(path, "estimator", {})
    cfg = Config(
        path=path,
        robot_name=robot_name,
        devices=_devices(root.table("devices")),
        geometry=geometry,
        limits=limits,
        control=_control(root.table("control"), limits),
        mission=_mission(root.table("mission")),
        estimator=_estimator(cfg_estimator, ekf_config_class or _ekf_config_class(), geometry),
        link=_link(root.table("link", required=False), robot_name),
        capture=_capture(root.table("capture", required=False) or Table(path, "capture", {})),
        energy=_energy(root.table("energy", required=False)),
        blocked=_blocked(root.table("blocked", required=False)),
    )
    root.finish()
    _check_beacon_history(cfg)
    _ = cfg.bed  # parsed now: a bad bed_file fails the config, not a command or a tick
    return cfg


def _check_beacon_history(cfg: Config) -> None:
    """A fix reaches the estimator ``latency_s`` after it was taken, plus up to one control
    period until the tick that feeds it; the estimator places it only within ``history_s``."""
    from raptor.estimation.config import EkfConfig

    if not isinstance(cfg.estimator, EkfConfig):  # another estimator: its own rules
        return
    latency_s, history_s = cfg.devices.hedgehog.latency_s, cfg.estimator.history_s
    period_s = 1.0 / cfg.control.rate_hz
    if latency_s + period_s > history_s:
        raise ConfigError(cfg.path, "devices.hedgehog.latency_s", (
            f"{latency_s:g} s plus one control period ({period_s:g} s) exceeds "
            f"estimator.history_s ({history_s:g} s): every beacon fix would reach the "
            "estimator older than its history and be refused as out of order; raise "
            f"estimator.history_s to at least {latency_s + period_s:g} s or check the latency"))


def load_config(path: str | os.PathLike[str], *, check_devices: bool = False,
                ekf_config_class: type | None = None) -> Config:
    """Read and validate a runtime config file; raise ConfigError naming file and key."""
    path = str(path)
    doc = read_toml(path)
    cfg = parse_config(doc, path, ekf_config_class)
    if check_devices:
        for rc in cfg.devices.roboclaws:
            _check_device(path, f"devices.{rc.name}.path", rc.path)
        _check_device(path, "devices.hedgehog.path", cfg.devices.hedgehog.path)
    return cfg
