"""`raptor console` usage errors: one line naming the option, exit code 2, nothing served."""

from __future__ import annotations

import argparse

import pytest

from raptor.cli import main
from raptor.console import server


@pytest.mark.parametrize(("argv", "option"), [
    (["--port", "70000"], "--port"),
    (["--coverage-resolution", "0"], "--coverage-resolution"),
    (["--bind", "not-an-address"], "--bind"),
    (["--bind", "0.0.0.0"], "--bind"),  # beyond loopback without Zenoh authentication
    (["--connect", "tcp/127.0.0.1"], "--connect"),
    (["--prefix", "a/*"], "--prefix"),
])
def test_usage_errors_name_the_option(argv, option, capsys):
    assert main(["console", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and option in err and "Traceback" not in err


def test_a_short_or_missing_token_file_is_refused(tmp_path, capsys):
    short = tmp_path / "token"
    short.write_text("abc\n")
    assert main(["console", "--token-file", str(short)]) == 2
    assert "at least 16" in capsys.readouterr().err
    assert main(["console", "--token-file", str(tmp_path / "nope")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_a_token_only_beyond_loopback(tmp_path):
    args = argparse.Namespace(token_file=None, bind="127.0.0.1")
    assert server._token(args) is None
    args.bind = "0.0.0.0"
    t1, t2 = server._token(args), server._token(args)
    assert t1 != t2 and len(t1) >= 24
    good = tmp_path / "token"
    good.write_text("0123456789abcdefXYZ\n")
    args.token_file = str(good)
    assert server._token(args) == "0123456789abcdefXYZ"


def test_a_plan_file_that_is_not_a_plan_is_refused_before_serving(tmp_path, capsys):
    notjson = tmp_path / "notjson.txt"
    notjson.write_text("hello, I am not a plan\n")
    assert main(["console", "--plan", str(notjson)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--plan" in err and "notjson.txt is not JSON" in err
    other = tmp_path / "other.json"
    other.write_text('{"schema": "something else"}')
    assert main(["console", "--plan", str(other)]) == 2
    assert "other.json is not a plan" in capsys.readouterr().err
    assert server._check_plan_files([str(tmp_path / "later.json")]) == [
        str(tmp_path / "later.json")]  # not there yet: read when it appears
