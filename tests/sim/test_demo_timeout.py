"""`raptor demo`'s mission timeout follows the plan unless ``--timeout`` says otherwise."""

import argparse
import subprocess
import sys

import pytest

from raptor.sim import demo


def args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    demo.add_arguments(p)
    ns = p.parse_args(list(argv))
    demo.check_args(ns)
    return ns


def test_the_default_follows_the_plans_predicted_time():
    b3 = {"predicted": {"time_s": 935.8}}      # B3's plan (docs/sim.md)
    assert demo.mission_timeout_s(args(), b3) == pytest.approx(demo.TIMEOUT_FACTOR * 935.8)
    assert demo.mission_timeout_s(args(), b3) > 1409.0   # what B3 took at x0.83 under load
    b1 = {"predicted": {"time_s": 99.1}}
    assert demo.mission_timeout_s(args(), b1) == demo.TIMEOUT_FLOOR_S
    assert demo.mission_timeout_s(args(), {}) == demo.TIMEOUT_FLOOR_S
    assert demo.mission_timeout_s(args(), {"predicted": {"time_s": None}}) == \
        demo.TIMEOUT_FLOOR_S


def test_an_explicit_timeout_wins():
    assert demo.mission_timeout_s(args("--timeout", "120"), {"predicted": {"time_s": 935.8}}) \
        == 120.0


@pytest.mark.parametrize("value", ["0", "-5", "inf", "nan"])
def test_a_bad_timeout_is_refused_before_planning(value):
    from raptor.errors import UsageError
    with pytest.raises(UsageError, match="--timeout"):
        args("--timeout", value)


def test_help_says_how_the_default_is_made():
    out = subprocess.run([sys.executable, "-m", "raptor", "demo", "--help"],
                         capture_output=True, text=True, timeout=60).stdout
    text = " ".join(out.split())
    assert "predicted mission time" in text and f"at least {demo.TIMEOUT_FLOOR_S:g} s" in text
