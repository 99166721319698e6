"""Authentication, TLS and access control: who can watch, who can command.

The robot runs in its own process with a user dictionary or mutual TLS and an access-control
list (operators may command, viewers may only watch); ``raptor ctl`` connects with each kind
of identity.
"""

from __future__ import annotations

import json

import pytest

from raptor.cli import main
from tests.link.mini_runtime import small_plan
from tests.link.pki import make_ca, make_leaf
from tests.link.procs import robot_process

ACL = {"operators": ["op", "operator"], "viewers": ["viewer"]}


def write_config(path, locator: str, auth: dict | None = None, tls: dict | None = None) -> str:
    lines = ["[link]", f"connect = [{json.dumps(locator)}]"]
    for name, table in (("auth", auth), ("tls", tls)):
        if table:
            lines.append(f"[link.{name}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in table.items()]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def ctl(config: str, *argv: str) -> int:
    return main(["ctl", "--config", config, "--robot", "r1", "--timeout", "1", *argv])


@pytest.fixture(scope="module")
def usrpwd_robot(tmp_path_factory):
    d = tmp_path_factory.mktemp("usrpwd")
    (d / "users").write_text("op:op-secret\nviewer:viewer-secret\n")
    for user, pw in (("op", "op-secret"), ("viewer", "viewer-secret"), ("wrong", "guess")):
        (d / f"{user}.pw").write_text(pw + "\n")
    settings = {"mode": "peer", "listen": ["tcp/127.0.0.1:0"], "adminspace": True,
                "auth": {"dictionary_file": str(d / "users")}, "acl": ACL}
    with robot_process("r1", settings) as (_, locator):
        yield d, locator


def usr(d, locator, user, pw_file=None) -> str:
    return write_config(d / f"{user}.toml", locator,
                        {"user": user if user != "wrong" else "op",
                         "password_file": pw_file or f"{user}.pw"})


def test_operator_can_command(usrpwd_robot, capsys, tmp_path):
    d, locator = usrpwd_robot
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(small_plan()))
    assert ctl(usr(d, locator, "op"), "start", "--plan", str(plan)) == 0
    assert ctl(usr(d, locator, "op"), "stop") == 0
    assert "ok -> idle" in capsys.readouterr().out


@pytest.mark.parametrize("who", ["wrong-password", "no-credentials"])
def test_wrong_or_missing_password_cannot_command(usrpwd_robot, capsys, who):
    d, locator = usrpwd_robot
    config = (usr(d, locator, "wrong") if who == "wrong-password"
              else write_config(d / "anon.toml", locator))
    assert ctl(config, "estop") == 3
    assert "not reachable" in capsys.readouterr().err
    assert ctl(usr(d, locator, "op"), "--json", "status") == 0
    assert json.loads(capsys.readouterr().out)["state"] != "estop"


def test_viewer_can_watch_but_not_command(usrpwd_robot, capsys):
    d, locator = usrpwd_robot
    viewer = usr(d, locator, "viewer")
    assert ctl(viewer, "status") == 0
    assert "state   idle" in capsys.readouterr().out
    assert ctl(viewer, "--json", "watch", "--count", "4", "--duration", "10") == 0
    kinds = {json.loads(x).get("kind") for x in capsys.readouterr().out.splitlines()}
    assert "pose" in kinds
    for verb in ("estop", "pause", "stop"):
        assert ctl(viewer, verb) == 4
        assert "is online but did not answer" in capsys.readouterr().err
    assert ctl(usr(d, locator, "op"), "--json", "status") == 0
    assert json.loads(capsys.readouterr().out)["state"] == "idle"


@pytest.fixture(scope="module")
def tls_robot(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    make_ca(d, "ca")
    make_ca(d, "rogue-ca")
    cert, key = make_leaf(d, "ca", "r1")
    for cn in ("operator", "viewer"):
        make_leaf(d, "ca", cn)
    make_leaf(d, "rogue-ca", "intruder")
    settings = {"mode": "peer", "listen": ["tls/127.0.0.1:0"], "adminspace": True,
                "tls": {"ca": str(d / "ca.pem"), "cert": str(cert), "key": str(key),
                        "mutual": True}, "acl": ACL}
    with robot_process("r1", settings) as (_, locator):
        assert locator.startswith("tls/127.0.0.1:")
        yield d, locator


def tls_config(d, locator, cn: str | None, ca: str = "ca.pem", endpoint: str | None = None):
    tls = {"ca_path": ca}
    if cn:
        tls |= {"cert_path": f"{cn}.pem", "key_path": f"{cn}.key", "mutual": True}
    return write_config(d / f"{cn or 'none'}.toml", endpoint or locator, tls=tls)


def test_mtls_operator_can_command(tls_robot, capsys):
    d, locator = tls_robot
    assert ctl(tls_config(d, locator, "operator"), "estop") == 0
    assert ctl(tls_config(d, locator, "operator"), "stop") == 0
    assert "ok -> idle" in capsys.readouterr().out


@pytest.mark.parametrize("who", ["no-certificate", "rogue-ca", "plain-tcp"])
def test_without_the_right_certificate_cannot_command(tls_robot, capsys, who):
    d, locator = tls_robot
    config = {"no-certificate": lambda: tls_config(d, locator, None),
              "rogue-ca": lambda: tls_config(d, locator, "intruder"),
              "plain-tcp": lambda: write_config(d / "tcp.toml",
                                                locator.replace("tls/", "tcp/"))}[who]()
    assert ctl(config, "estop") == 3
    assert "not reachable" in capsys.readouterr().err


def test_mtls_viewer_can_watch_but_not_command(tls_robot, capsys):
    d, locator = tls_robot
    viewer = tls_config(d, locator, "viewer")
    assert ctl(viewer, "status") == 0
    assert ctl(viewer, "estop") == 4
    capsys.readouterr()
    assert ctl(tls_config(d, locator, "operator"), "--json", "status") == 0
    assert json.loads(capsys.readouterr().out)["state"] == "idle"
