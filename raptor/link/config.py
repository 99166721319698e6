"""The one place that builds a ``zenoh.Config`` for Raptor.

Every session Raptor opens — robot, planner service, ``raptor ctl``, ``raptor router``, tests and
benchmarks — gets its configuration from :func:`zenoh_config`, so none of them can fall back on
Zenoh's defaults (multicast scouting on UDP 224.0.0.224:7446, listening on every interface). The
rules applied to every config:

* the endpoints are explicit: ``listen`` and ``connect`` are always written, an empty list meaning
  "none" (a default peer would listen on ``tcp/[::]:0``);
* multicast and gossip scouting are off;
* the link lease is set here, because the lease that decides how fast *others* notice this node
  has gone silent is the one this node announces (stack notes §1.5);
* authentication (user/password), TLS (optionally mutual) and an access-control list are added
  when configured.

:class:`ZenohSettings` is Zenoh-level and complete; :func:`settings_from_link_config` adapts the
``[link]`` table (:class:`raptor.config.LinkConfig`: the runtime's, or a laptop tool's) to it.
"""

from __future__ import annotations

import enum
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from raptor.config import LinkAuth, LinkConfig, LinkTls
from raptor.errors import ConfigError

if TYPE_CHECKING:
    import zenoh

_ENDPOINT = re.compile(
    r"^(tcp|tls|udp|quic)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9][A-Za-z0-9.\-]*):(\d{1,5})$")

#: Message types an access-control rule can name (Zenoh 1.x).
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")


class Mode(enum.StrEnum):
    PEER = "peer"
    CLIENT = "client"
    ROUTER = "router"


@dataclass(frozen=True)
class Auth:
    """User/password authentication.

    A connecting node sets ``user`` and ``password``; a listening node (robot, router) sets
    ``dictionary_file``: one ``user:password`` per line. A node may do both (a robot that listens
    for laptops and connects to a router).
    """

    user: str | None = None
    password: str | None = None
    dictionary_file: str | None = None

    def __post_init__(self) -> None:
        if (self.user is None) != (self.password is None):
            raise ValueError("auth: user and password go together")
        if self.user is None and self.dictionary_file is None:
            raise ValueError("auth: give user and password, or a dictionary file, or both")


@dataclass(frozen=True)
class Tls:
    """TLS on ``tls/`` endpoints. ``mutual``: every side presents a certificate signed by ``ca``.

    The same certificate and key serve for listening and for connecting; its common name is the
    identity access control matches (``cert_common_names``).
    """

    ca: str
    cert: str | None = None
    key: str | None = None
    mutual: bool = False
    verify_name: bool = True

    def __post_init__(self) -> None:
        if (self.cert is None) != (self.key is None):
            raise ValueError("tls: cert and key go together")
        if self.mutual and self.cert is None:
            raise ValueError("tls: mutual TLS needs a certificate and key")


@dataclass(frozen=True)
class Acl:
    """Who may do what under the key prefix, enforced by the node holding this config.

    Identities are user names (``auth``) or certificate common names (mutual TLS). Everything
    not allowed here is denied (``default_permission: deny``), unknown identities included.

    * ``operators`` may do everything: command robots, ask the planner, watch.
    * ``viewers`` may watch: subscribe, list liveliness tokens, hold an operator token
      (``<robot>/operator/*``), query ``<robot>/cmd/status`` and the planner (``plan`` and
      ``replan``) — and receive
      what they asked for. They cannot publish, declare queryables or command.
    * ``robots`` — each name is also the robot's key name — may do everything under their own
      ``<prefix>/<name>/**`` (publish, serve cmd/*, hold ``alive``) and watch like a viewer
      (which includes asking the planner). A robot cannot command another robot.
    * ``planners`` may serve ``<prefix>/planner/**`` and watch.
    """

    operators: tuple[str, ...]
    viewers: tuple[str, ...] = ()
    robots: tuple[str, ...] = ()
    planners: tuple[str, ...] = ()


@dataclass(frozen=True)
class ZenohSettings:
    mode: Mode
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    lease_ms: int = 2000
    keep_alive: int = 4
    auth: Auth | None = None
    tls: Tls | None = None
    acl: Acl | None = None
    prefix: str = "raptor"
    #: Needed to read back an ephemeral (``:0``) listening port, see :func:`listening_locators`.
    adminspace: bool = False
    #: How long a ``DROP`` publication waits for room in a full queue before it is dropped
    #: (Zenoh's default: 1000 µs). The robot link lowers it so the control loop never waits.
    drop_wait_us: int | None = None
    extra: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        for name in ("listen", "connect"):
            for ep in getattr(self, name):
                check_endpoint(ep, name)
        if self.mode is Mode.CLIENT and not self.connect:
            raise ValueError("connect: a client needs at least one endpoint to connect to")
        if self.mode is Mode.ROUTER and not self.listen:
            raise ValueError("listen: a router needs an endpoint to listen on")
        if not 100 <= self.lease_ms <= 600_000:
            raise ValueError(f"lease_ms: must be in [100, 600000], got {self.lease_ms}")
        if not 1 <= self.keep_alive <= 100:
            raise ValueError(f"keep_alive: must be in [1, 100], got {self.keep_alive}")


def check_endpoint(endpoint: str, name: str = "endpoint") -> str:
    """Raise ValueError unless ``endpoint`` looks like ``tcp/127.0.0.1:7447`` (port ≤ 65535)."""
    m = _ENDPOINT.match(endpoint) if isinstance(endpoint, str) else None
    if m is None or int(m.group(3)) > 65535:
        raise ValueError(f"{name}: {endpoint!r} is not an endpoint like 'tcp/127.0.0.1:7447' "
                         "(tcp, tls, udp or quic; port 0..65535)")
    return endpoint


def acl_document(acl: Acl, prefix: str) -> dict[str, Any]:
    """The ``access_control`` section for ``acl`` (see :class:`Acl` for the roles).

    ``ingress`` rules govern what an identity sends, ``egress`` rules what it is sent: a viewer
    may receive publications and replies (egress) but not publish (ingress).
    """
    def rule(rid: str, flows: list[str], messages: list[str], keys: list[str]) -> dict[str, Any]:
        return {"id": rid, "permission": "allow", "flows": flows, "messages": messages,
                "key_exprs": keys}

    both = ["ingress", "egress"]
    rules = [
        rule("operate", both, list(ALL_MESSAGES), [f"{prefix}/**"]),
        rule("watch-in", ["ingress"], ["declare_subscriber", "declare_liveliness_subscriber",
                                       "liveliness_query"], [f"{prefix}/**"]),
        rule("watch-query", ["ingress"], ["query"],
             [f"{prefix}/*/cmd/status", f"{prefix}/*/cmd/get-plan", f"{prefix}/planner/plan",
              f"{prefix}/planner/replan"]),
        rule("watch-token", ["ingress"], ["liveliness_token"], [f"{prefix}/*/operator/*"]),
        rule("watch-out", ["egress"], ["put", "delete", "reply", "liveliness_token",
                                       "declare_subscriber", "declare_queryable",
                                       "declare_liveliness_subscriber"], [f"{prefix}/**"]),
        rule("planner", both, list(ALL_MESSAGES), [f"{prefix}/planner/**"]),
    ]
    watch = ["watch-in", "watch-query", "watch-token", "watch-out"]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def grant(group: str, names: tuple[str, ...], group_rules: list[str]) -> None:
        if names:
            ids = [f"{group}-users", f"{group}-certs"]
            subjects.extend([{"id": ids[0], "usernames": list(names)},
                             {"id": ids[1], "cert_common_names": list(names)}])
            policies.append({"rules": group_rules, "subjects": ids})

    grant("operators", acl.operators, ["operate"])
    grant("viewers", acl.viewers, watch)
    grant("planners", acl.planners, ["planner", *watch])
    for name in acl.robots:
        rules.append(rule(f"robot-{name}", both, list(ALL_MESSAGES), [f"{prefix}/{name}/**"]))
        grant(f"robot-{name}", (name,), [f"robot-{name}", *watch])
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def zenoh_config(s: ZenohSettings) -> zenoh.Config:
    """Build the session config for ``s``; never Zenoh's defaults (see the module docstring)."""
    import zenoh

    entries: dict[str, Any] = {
        "mode": s.mode.value,
        "listen/endpoints": list(s.listen),
        "connect/endpoints": list(s.connect),
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
        "transport/link/tx/lease": s.lease_ms,
        "transport/link/tx/keep_alive": s.keep_alive,
        "adminspace/enabled": s.adminspace,
    }
    if s.drop_wait_us is not None:
        entries["transport/link/tx/queue/congestion_control/drop/wait_before_drop"] = \
            s.drop_wait_us
    if s.auth is not None:
        for key in ("user", "password", "dictionary_file"):
            if (value := getattr(s.auth, key)) is not None:
                entries[f"transport/auth/usrpwd/{key}"] = value
    if s.tls is not None:
        tls = "transport/link/tls"
        entries[f"{tls}/root_ca_certificate"] = s.tls.ca
        entries[f"{tls}/verify_name_on_connect"] = s.tls.verify_name
        entries[f"{tls}/enable_mtls"] = s.tls.mutual
        if s.tls.cert is not None:
            entries[f"{tls}/listen_certificate"] = s.tls.cert
            entries[f"{tls}/listen_private_key"] = s.tls.key
            entries[f"{tls}/connect_certificate"] = s.tls.cert
            entries[f"{tls}/connect_private_key"] = s.tls.key
    if s.acl is not None:
        entries["access_control"] = acl_document(s.acl, s.prefix)
    entries.update(s.extra)
    cfg = zenoh.Config()
    for key, value in entries.items():
        cfg.insert_json5(key, json.dumps(value))
    return cfg


def open_session(s: ZenohSettings) -> zenoh.Session:
    """Open a session; a refused or unreachable connection becomes a :class:`LinkUnreachable`."""
    import zenoh

    from raptor.link.errors import LinkUnreachable

    try:
        return zenoh.open(zenoh_config(s))
    except zenoh.ZError as exc:
        raise LinkUnreachable(session_error_text(s, str(exc))) from exc


def session_error_text(s: ZenohSettings, zenoh_error: str) -> str:
    """One line for a session that did not open: the endpoints tried and Zenoh's reason, without
    its Rust source location (``… at /root/.cargo/…/orchestrator.rs:447.``)."""
    reason = re.sub(r"\s+at \S+\.rs:\d+\.?", "", zenoh_error.strip()).rstrip("!. ")
    if reason.startswith("Unable to connect to any of"):
        reason = "nothing accepted the connection (not running, wrong address or port, or " \
                 "refused by its authentication or TLS)"
    elif "Address already in use" in reason:
        reason = "address already in use (another process listens there)"
    if s.connect:
        return f"cannot connect to {', '.join(s.connect)}: {reason}"
    if s.listen:
        return f"cannot listen on {', '.join(s.listen)}: {reason}"
    return f"cannot open a Zenoh session: {reason}"


async def open_session_async(s: ZenohSettings) -> zenoh.Session:
    """:func:`open_session` off the event loop (a peer waits ≈ 0.5 s for absent endpoints).

    Cancelled while opening, the session is closed as soon as it exists: a session left open
    keeps the process from exiting.
    """
    import asyncio

    fut = asyncio.get_running_loop().run_in_executor(None, open_session, s)
    try:
        return await asyncio.shield(fut)
    except asyncio.CancelledError:
        fut.add_done_callback(lambda f: f.cancelled() or f.exception() or f.result().close())
        raise


def listening_locators(session: zenoh.Session, timeout_s: float = 2.0) -> list[str]:
    """The locators this session really listens on (resolves ``:0`` ports); needs adminspace."""
    zid = str(session.zid())
    for reply in session.get(f"@/{zid}/**", timeout=timeout_s):
        if reply.ok is None:
            continue
        key = str(reply.ok.key_expr)
        if key.rsplit("/", 1)[-1] in ("peer", "router", "client"):
            return list(json.loads(reply.ok.payload.to_bytes()).get("locators", []))
    return []


def _read_secret(path: str, key: str, source: str) -> str:
    try:
        return Path(path).read_text().strip()
    except OSError as exc:
        raise ConfigError(source, key, f"cannot read {path}: {exc.strerror}") from exc


def _existing(path: str, key: str, source: str) -> str:
    if not Path(path).is_file():
        raise ConfigError(source, key, f"{path}: no such file")
    return path


def settings_from_link_config(cfg: LinkConfig, source: str = "[link]",
                              adminspace: bool = False, *, mode: Mode | None = None,
                              lease_ms: int = 2000) -> ZenohSettings:
    """Adapt a ``[link]`` table (:class:`raptor.config.LinkConfig`, the one model of it: the
    runtime's, and the laptop tools' with ``mode`` — a router too — and ``lease_ms``).

    Reads ``auth.password_file``; an ``auth.dictionary_file`` (users allowed to connect to this
    node) is used when the config carries one. A non-empty ``operators`` switches access control
    on (with ``viewers``, ``robots`` and ``planners``). Errors name ``source`` and the key.
    """
    auth = tls = acl = None
    if (a := cfg.auth) is not None:
        password = user = None
        if a.password_file:
            password = _read_secret(a.password_file, "link.auth.password_file", source)
            user = a.user
            if not user:
                raise ConfigError(source, "link.auth.user", "needed with password_file")
        dictionary = a.dictionary_file
        if dictionary:
            _existing(dictionary, "link.auth.dictionary_file", source)
        try:
            auth = Auth(user=user, password=password, dictionary_file=dictionary or None)
        except ValueError as exc:
            raise ConfigError(source, "link.auth", str(exc)) from exc
    if (t := cfg.tls) is not None:
        try:
            tls = Tls(ca=_existing(t.ca_path, "link.tls.ca_path", source),
                      cert=t.cert_path and _existing(t.cert_path, "link.tls.cert_path", source),
                      key=t.key_path and _existing(t.key_path, "link.tls.key_path", source),
                      mutual=bool(t.mutual))
        except ValueError as exc:
            raise ConfigError(source, "link.tls", str(exc).split(": ", 1)[-1]) from exc
    if cfg.operators:
        acl = Acl(operators=cfg.operators, viewers=cfg.viewers, robots=cfg.robots,
                  planners=cfg.planners)
    try:
        return ZenohSettings(mode=mode or Mode(cfg.mode.value), listen=cfg.listen,
                             connect=cfg.connect, lease_ms=lease_ms, auth=auth, tls=tls,
                             acl=acl, prefix=cfg.prefix, adminspace=adminspace)
    except ValueError as exc:
        key = str(exc).split(":", 1)[0]
        raise ConfigError(source, f"link.{key}", str(exc).split(": ", 1)[-1]) from exc


def load_tool_settings(path: str, mode: Mode, listen: tuple[str, ...] = (),
                       connect: tuple[str, ...] = ()) -> tuple[ZenohSettings, str]:
    """Settings and prefix for a laptop tool (ctl, planner, router) from a TOML ``[link]`` table.

    The table has the runtime's ``[link]`` shape (``listen``, ``connect``, ``prefix``,
    ``operators``, ``viewers``, ``[link.auth]``, ``[link.tls]``) plus ``lease_ms`` and
    ``auth.dictionary_file``; it is read with the checked-TOML reader (:mod:`raptor.tomlcheck`:
    unknown keys and wrong types are errors naming the key). Relative file names are relative
    to the config file. Endpoints given on the command line replace the file's.
    """
    from raptor.tomlcheck import Table, read_toml

    base = Path(path).parent
    link = Table(path, "", read_toml(path)).table("link")
    auth_t, tls_t = link.table("auth", required=False), link.table("tls", required=False)

    file_mode = link.choice("mode", Mode, mode)
    lease_ms = link.integer("lease_ms", 2000, lo=1, hi=3_600_000)

    def rel(p: str) -> str:
        return str(base / p) if not Path(p).is_absolute() else p

    def rel_or_none(p: str | None) -> str | None:
        return None if p is None else rel(p)

    auth = tls = None
    if auth_t is not None:
        auth = LinkAuth(user=auth_t.optional_string("user"),
                        password_file=rel_or_none(auth_t.optional_string("password_file")),
                        dictionary_file=rel_or_none(auth_t.optional_string("dictionary_file")))
        auth_t.finish()
    if tls_t is not None:
        tls = LinkTls(ca_path=rel(tls_t.string("ca_path")),
                      cert_path=rel_or_none(tls_t.optional_string("cert_path")),
                      key_path=rel_or_none(tls_t.optional_string("key_path")),
                      mutual=tls_t.boolean("mutual", False))
        tls_t.finish()
    file_listen, file_connect = link.strings("listen", ()), link.strings("connect", ())
    cfg = LinkConfig(  # a tool has no robot name
        robot_name="", listen=tuple(listen) or file_listen,
        connect=tuple(connect) or file_connect, prefix=link.string("prefix", "raptor"),
        auth=auth, tls=tls,
        operators=link.strings("operators", ()), viewers=link.strings("viewers", ()),
        robots=link.strings("robots", ()), planners=link.strings("planners", ()))
    link.finish()
    return settings_from_link_config(cfg, path, mode=file_mode, lease_ms=lease_ms), cfg.prefix
