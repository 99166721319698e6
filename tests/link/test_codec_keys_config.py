"""Pure parts: key names, payload codec, Zenoh config building."""

from __future__ import annotations

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from raptor.errors import ConfigError
from raptor.link import codec
from raptor.link.config import (
    Acl,
    Auth,
    Mode,
    Tls,
    ZenohSettings,
    acl_document,
    settings_from_link_config,
    zenoh_config,
)
from raptor.link.errors import (
    CodecError,
    MalformedJson,
    MissingField,
    RemoteError,
    SchemaMismatch,
    UnknownField,
    WrongType,
)
from raptor.link.keys import RobotKeys, all_alive, planner_plan
from raptor.runtime.api import LinkAuth, LinkConfig, LinkTls

# ---- keys -----------------------------------------------------------------------------------


def test_keys_of_a_robot():
    k = RobotKeys("r1", "site/raptor")
    assert (k.pose, k.state, k.health, k.telemetry) == (
        "site/raptor/r1/pose", "site/raptor/r1/state", "site/raptor/r1/health",
        "site/raptor/r1/telemetry")
    assert k.cmd("set-pose") == "site/raptor/r1/cmd/set-pose"
    assert k.alive == "site/raptor/r1/alive"
    assert k.verb_of("site/raptor/r1/cmd/estop") == "estop"
    assert k.verb_of("site/raptor/r2/cmd/estop") is None
    assert planner_plan("raptor") == "raptor/planner/plan"
    assert all_alive() == "raptor/*/alive"


@pytest.mark.parametrize("name", ["", "*", "r1/x", "**", "r 1", "r$1", "planner", "-r"])
def test_robot_names_cannot_smuggle_wildcards(name):
    with pytest.raises(ValueError):
        RobotKeys(name)


def test_unknown_verb_key_is_refused():
    with pytest.raises(ValueError, match="not one of"):
        RobotKeys("r1").cmd("dance")


# ---- codec ----------------------------------------------------------------------------------

def test_message_round_trip():
    data = codec.encode_message("pose", "r1", 7, {"x_m": 1.5, "kind": "overridden"})
    m = codec.decode_message(data, "pose")
    assert (m.kind, m.robot, m.seq, m.fields) == ("pose", "r1", 7, {"x_m": 1.5})


def test_message_of_other_kind_is_refused():
    with pytest.raises(WrongType):
        codec.decode_message(codec.encode_message("state", "r1", 0, {}), "pose")


@pytest.mark.parametrize(("raw", "error"), [
    (b"", MalformedJson), (b"{", MalformedJson), (b"null", MalformedJson),
    (b'{"ok": true}', SchemaMismatch),
    (b'{"schema": "raptor.link/1", "ok": true}', MissingField),
    (b'{"schema": "raptor.link/1", "ok": true, "result": {}, "x": 1}', UnknownField),
    (b'{"schema": "raptor.link/1", "ok": 1, "result": {}}', WrongType),
    (b'{"schema": "raptor.link/1", "ok": false, "error": {"code": 1, "reason": "r"}}',
     WrongType),
])
def test_bad_replies(raw, error):
    with pytest.raises(error):
        codec.decode_reply(raw)


def test_reply_kinds():
    assert codec.decode_reply(codec.encode_ok({"state": "idle"})).result == {"state": "idle"}
    assert codec.decode_reply(codec.encode_progress(1.7)).progress == 1.0
    with pytest.raises(RemoteError) as info:
        codec.decode_reply(codec.encode_error("invalid-state", "not now"))
    assert (info.value.code, info.value.reason) == ("invalid-state", "not now")


def test_request_encoding_is_checked_before_sending():
    with pytest.raises(UnknownField, match=r"pause\.speed"):
        codec.encode_request("pause", {"speed": 1})
    with pytest.raises(WrongType):
        codec.encode_request("start", {"resume": "yes"})
    with pytest.raises(WrongType, match="at most 200"):
        codec.encode_request("estop", {"reason": "x" * 201})


def test_every_verb_accepts_its_documented_arguments():
    examples = {"status": {}, "plan": {"plan": {}}, "start": {"plan_id": "abc", "resume": False},
                "pause": {"reason": "r"}, "resume": {}, "stop": {}, "estop": {"reason": "r"},
                "set-pose": {"x_m": 1, "y_m": 2.5, "yaw_rad": -3},
                "get-plan": {"plan_id": "0123456789abcdef"}}
    assert set(examples) == set(codec.COMMAND_ARGS)
    for verb, args in examples.items():
        assert codec.decode_request(verb, codec.encode_request(verb, args)) == args


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner,
                                                                max_size=4),
    max_leaves=8)


@given(verb=st.sampled_from(sorted(codec.COMMAND_ARGS)),
       data=st.binary(max_size=64) | json_values.map(lambda v: json.dumps(v).encode())
       | st.dictionaries(st.sampled_from(["schema", "x_m", "y_m", "yaw_rad", "plan", "reason",
                                          "plan_id", "resume", "extra"]), json_values)
       .map(lambda d: json.dumps({"schema": "raptor.link/1", **d}).encode()))
def test_any_payload_gives_arguments_or_a_codec_error(verb, data):
    try:
        args = codec.decode_request(verb, data)
    except CodecError as exc:
        assert exc.code == "bad-request" and exc.reason
    else:
        assert set(args) <= set(codec.COMMAND_ARGS[verb])


# ---- config ---------------------------------------------------------------------------------

def test_config_lists_endpoints_and_turns_scouting_off():
    cfg = zenoh_config(ZenohSettings(mode=Mode.PEER, listen=("tcp/127.0.0.1:7447",)))
    doc = json.loads(str(cfg))
    assert doc["mode"] == "peer"
    assert doc["listen"]["endpoints"] == ["tcp/127.0.0.1:7447"]
    assert doc["connect"]["endpoints"] == []
    assert doc["scouting"]["multicast"]["enabled"] is False
    assert doc["scouting"]["gossip"]["enabled"] is False
    assert doc["transport"]["link"]["tx"]["lease"] == 2000


def test_security_options_reach_the_zenoh_config():
    cfg = zenoh_config(ZenohSettings(
        mode=Mode.CLIENT, connect=("tls/localhost:7447",),
        auth=Auth(user="op", password="pw"), tls=Tls(ca="ca.pem", cert="c.pem", key="k.pem",
                                                     mutual=True),
        acl=Acl(operators=("op",), viewers=("viewer",))))
    doc = json.loads(str(cfg))
    assert doc["transport"]["auth"]["usrpwd"]["user"] == "op"
    tls = doc["transport"]["link"]["tls"]
    assert tls["enable_mtls"] is True and tls["connect_certificate"] == "c.pem"
    assert doc["access_control"]["enabled"] is True
    assert doc["access_control"]["default_permission"] == "deny"


def test_acl_roles():
    doc = acl_document(Acl(operators=("op",), viewers=("v",), robots=("r1",),
                           planners=("lap",)), "raptor")
    rules = {r["id"]: r for r in doc["rules"]}
    policies = {tuple(p["subjects"]): p["rules"] for p in doc["policies"]}
    assert policies[("operators-users", "operators-certs")] == ["operate"]
    viewer = policies[("viewers-users", "viewers-certs")]
    ingress = {m for r in viewer for m in rules[r]["messages"]
               if "ingress" in rules[r]["flows"]}
    assert "put" not in ingress and "declare_queryable" not in ingress
    assert rules["watch-query"]["key_exprs"] == ["raptor/*/cmd/status", "raptor/*/cmd/get-plan",
                                                "raptor/planner/plan", "raptor/planner/replan"]
    assert rules["robot-r1"]["key_exprs"] == ["raptor/r1/**"]
    assert "robot-r1" in policies[("robot-r1-users", "robot-r1-certs")]
    assert doc["default_permission"] == "deny"


@pytest.mark.parametrize(("kw", "fragment"), [
    ({"mode": Mode.CLIENT}, "connect"),
    ({"mode": Mode.ROUTER}, "listen"),
    ({"mode": Mode.PEER, "listen": ("tcp/0.0.0.0",)}, "not an endpoint"),
    ({"mode": Mode.PEER, "listen": ("tcp/127.0.0.1:70000",)}, "not an endpoint"),
    ({"mode": Mode.PEER, "connect": ("http://x:1",)}, "not an endpoint"),
    ({"mode": Mode.PEER, "lease_ms": 10}, "lease_ms"),
])
def test_bad_settings(kw, fragment):
    with pytest.raises(ValueError, match=fragment):
        ZenohSettings(**kw)


def _link_cfg(**kw):
    return LinkConfig(robot_name="r1", **kw)


def test_runtime_link_config_is_adapted(tmp_path):
    pw = tmp_path / "pw"
    pw.write_text("secret\n")
    s = settings_from_link_config(_link_cfg(
        auth=LinkAuth(user="r1", password_file=str(pw)), operators=("op",)))
    assert s.auth == Auth(user="r1", password="secret")
    assert s.acl == Acl(operators=("op",), viewers=())


def test_runtime_link_config_errors_name_file_and_key(tmp_path):
    with pytest.raises(ConfigError, match=r"raptor\.toml: link\.auth\.password_file"):
        settings_from_link_config(_link_cfg(auth=LinkAuth(
            user="r1", password_file=str(tmp_path / "missing"))), "raptor.toml")
    with pytest.raises(ConfigError, match=r"link\.tls\.ca_path"):
        settings_from_link_config(_link_cfg(tls=LinkTls(
            ca_path=str(tmp_path / "ca"), cert_path="c", key_path="k", mutual=True)),
            "raptor.toml")
    with pytest.raises(ConfigError, match=r"link\.listen"):
        settings_from_link_config(_link_cfg(listen=("tcp/any",)), "raptor.toml")


# ---- laptop tool config files --------------------------------------------------------------

@pytest.mark.parametrize(("text", "key"), [
    ("[other]\n", "link"),
    ("[link]\nconect = []\n", "link.conect"),
    ("[link]\nconnect = \"tcp/127.0.0.1:7447\"\n", "link.connect"),
    ("[link]\nmode = \"robot\"\n", "link.mode"),
    ("[link]\nconnect = [\"tcp/127.0.0.1:7447\"]\n[link.tls]\ncert_path = \"c\"\n",
     "link.tls.ca_path"),
    ("[link]\nconnect = [\"tcp/127.0.0.1:7447\"]\n[link.auth]\nuser = \"op\"\n"
     "password_file = \"missing.pw\"\n", "link.auth.password_file"),
    ("[link\n", "(file)"),
])
def test_tool_config_errors_name_file_and_key(tmp_path, text, key):
    from raptor.link.config import load_tool_settings
    path = tmp_path / "laptop.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_tool_settings(str(path), Mode.CLIENT)
    assert (info.value.path, info.value.key) == (str(path), key)


def test_tool_config_resolves_paths_next_to_the_file(tmp_path):
    from raptor.link.config import load_tool_settings
    (tmp_path / "op.pw").write_text("pw\n")
    (tmp_path / "ca.pem").write_text("x")
    path = tmp_path / "laptop.toml"
    path.write_text('[link]\nconnect = ["tls/127.0.0.1:7447"]\nprefix = "site"\n'
                    'operators = ["op"]\nrobots = ["r1"]\n[link.auth]\nuser = "op"\n'
                    'password_file = "op.pw"\n[link.tls]\nca_path = "ca.pem"\n')
    s, prefix = load_tool_settings(str(path), Mode.CLIENT)
    assert prefix == "site" and s.mode is Mode.CLIENT
    assert s.auth == Auth(user="op", password="pw")
    assert s.tls == Tls(ca=str(tmp_path / "ca.pem"))
    assert s.acl == Acl(operators=("op",), robots=("r1",))


def test_status_rendering():
    from raptor.link.watch import render_status
    text = render_status("r1", {
        "state": "row", "reason": "", "plan_id": "ab12", "motion_index": 3, "n_motions": 9,
        "row": 1, "n_rows": 4, "rows_completed": [0],
        "pose": {"x_m": 1.5, "y_m": 0.25, "yaw_rad": 3.14159, "v_m_s": 0.2,
                 "position_sigma_m": float("nan"), "health": "ok"},
        "health": {"estimator": {"health": "degraded"}, "devices": {
            "front": {"connected": True}, "hedgehog": {"connected": False}},
            "holds": ["beacon"], "fault": None}})
    assert "row  plan ab12  motion 3/9  row 1/4  1 rows done" in text
    assert "x 1.500 m  y 0.250 m  yaw 180.0°" in text and "σ -" in text
    assert "estimator degraded  devices front ok, hedgehog DOWN  holds beacon" in text


def test_planner_serve_usage_error(capsys):
    from raptor.cli import main
    assert main(["planner", "serve", "--workers", "0"]) == 2
    assert "--workers: must be in [1, 64]" in capsys.readouterr().err


def test_a_simulated_robot_that_only_connects_is_a_client_as_docs_link_md_says():
    from pathlib import Path

    from raptor.sim.config import runtime_config
    from raptor.sim.world import WorldConfig

    paths = {n: f"/dev/{n}" for n in ("roboclaw-front", "roboclaw-back", "hedgehog")}
    doc = runtime_config(WorldConfig(), paths, Path("state"), connect=("tcp/127.0.0.1:7447",))
    assert doc["link"]["mode"] == "client"
    doc = runtime_config(WorldConfig(), paths, Path("state"), listen=("tcp/127.0.0.1:7447",))
    assert doc["link"]["mode"] == "peer"


def test_a_session_error_is_one_line_without_rust_paths():
    from raptor.link.config import Mode, ZenohSettings, session_error_text

    s = ZenohSettings(mode=Mode.CLIENT, connect=("tcp/127.0.0.1:9",))
    raw = ("Unable to connect to any of [Single(tcp/127.0.0.1:9)]!  at /root/.cargo/git/"
           "checkouts/zenoh-9c599d5ef3e0480e/cc83980/zenoh/src/net/runtime/orchestrator.rs:447.")
    assert session_error_text(s, raw) == (
        "cannot connect to tcp/127.0.0.1:9: nothing accepted the connection (not running, "
        "wrong address or port, or refused by its authentication or TLS)")
    listen = ZenohSettings(mode=Mode.PEER, listen=("tcp/127.0.0.1:5",))
    raw = ("Can not create a new TCP listener bound to tcp/127.0.0.1:5: [127.0.0.1:5: Address "
           "already in use (os error 98) at /root/.cargo/x/tcp.rs:61.]")
    assert session_error_text(listen, raw) == (
        "cannot listen on tcp/127.0.0.1:5: address already in use (another process listens "
        "there)")
