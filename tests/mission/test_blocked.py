"""The blocked detector against the simulator: blocked, stuck and turning into a rod fire within
0.5 s of first contact; ordinary driving with turn slip, a beacon outage and T-bar webs never."""

from __future__ import annotations

import pytest

from raptor.errors import ConfigError
from raptor.mission.blocked import BlockedConfig, Motion
from raptor.tomlcheck import Table, build_dataclass
from tests.sim.unmapped_util import box
from tools.blocked_scenarios import BLOCKING, SCENARIOS, free_run, lawnmower, run, straight


@pytest.mark.parametrize("name", BLOCKING)
def test_blocking_is_detected_within_half_a_second_of_contact(name: str) -> None:
    o = SCENARIOS[name](0)
    assert o.first_contact_s is not None, "the scenario must touch something"
    assert len(o.detections) == 1
    assert o.latency_s is not None and 0 < o.latency_s <= 0.5, o.latency_s
    d = o.detections[0]
    assert d.motion is (Motion.TURN if name == "turn-into-rod" else Motion.TRAVEL)


@pytest.mark.parametrize("name", ["ordinary-lawnmower", "ordinary-outage", "ordinary-webs",
                                  "ordinary-outliers"])
def test_ordinary_driving_never_fires(name: str) -> None:
    o = SCENARIOS[name](1)
    assert o.collisions == 0
    assert o.detections == (), o.detections[0].evidence


def test_the_contact_point_is_the_front_of_the_body_where_it_pushed() -> None:
    o = SCENARIOS["blocked-box"](0)
    d = o.detections[0]
    assert d.direction == 1
    assert d.contact_m[0] == pytest.approx(1.2, abs=0.03)   # the box's face
    assert d.contact_m[1] == pytest.approx(0.5, abs=0.03)


def test_backing_into_a_box_is_seen_too() -> None:
    o = run("reverse", straight(-0.2), 6.0, start=(1.6, 0.5, 0.0),
            features=(box(0.9, 0.3, 1.2, 0.7),))
    # 0.505 s at the defaults on 2026-12-17 (docs/runtime.md): just over the forward cases'
    # 0.5 s; plans never reverse at 0.2 m/s (the back-off is 5 cm at 0.05 m/s, time-bounded)
    assert o.latency_s is not None and o.latency_s <= 0.55
    assert o.detections[0].direction == -1
    assert o.detections[0].contact_m[0] == pytest.approx(1.2, abs=0.03)


def test_disabled_detects_nothing() -> None:
    o = run("off", straight(0.2), 5.0, features=(box(1.2, 0.3, 1.5, 0.7),),
            cfg=BlockedConfig(enabled=False))
    assert o.first_contact_s is not None and o.detections == ()


def test_a_lower_threshold_is_faster_a_higher_slower() -> None:
    fast = run("fast", straight(0.2), 5.0, features=(box(1.2, 0.3, 1.5, 0.7),),
               cfg=BlockedConfig(beacon_llr_threshold=8.0, beacon_llr_threshold_pushing=8.0))
    slow = run("slow", straight(0.2), 5.0, features=(box(1.2, 0.3, 1.5, 0.7),),
               cfg=BlockedConfig(beacon_llr_threshold=30.0, beacon_llr_threshold_pushing=30.0))
    assert fast.latency_s is not None and slow.latency_s is not None
    assert fast.latency_s < slow.latency_s


@pytest.mark.parametrize("currents", [True, False])
def test_blocking_is_seen_with_the_beacon_alone_and_with_the_currents(currents: bool) -> None:
    o = run("box", straight(0.2), 8.0, features=(box(1.2, 0.3, 1.5, 0.7),), currents=currents)
    assert o.latency_s is not None and 0 < o.latency_s <= 0.5


def test_a_long_free_run_never_fires_on_the_beacon_alone() -> None:
    # 1000 s of 4 m rows and 180° turns on open floor, the beacon alone (no currents): the
    # CUSUM of lags fired at 969 s on this seed (a B3 demo did on open floor after 737 s)
    assert free_run(1000.0, 10) == ()


def test_free_currents_veto_a_beacon_run_that_looks_like_a_hold() -> None:
    # the same free run with the beacon's threshold low enough that noise alone fires it: the
    # currents of a free body (a fraction of an ampere) do not confirm; a held one's do
    low = BlockedConfig(beacon_llr_threshold=5.0)
    assert len(free_run(200.0, 0, low)) > 0
    assert free_run(200.0, 0, low, currents_a=0.07) == ()
    assert len(free_run(200.0, 0, low, currents_a=3.1)) > 0


def test_lawnmower_turns_are_real_turns() -> None:
    # the ordinary case does turn (else "no false detection in turns" would be empty)
    assert lawnmower(20.5) == (0.0, pytest.approx(1.0))


@pytest.mark.parametrize(("doc", "message"), [
    ({"beacon_llr_threshold": 0}, "blocked: beacon_llr_threshold must be > 0"),
    ({"current_gate_a": -1}, "current_gate_a must be >= 0"),
    ({"current_gate_max_yaw_rate_rad_s": 0}, "current_gate_max_yaw_rate_rad_s must be > 0"),
    ({"backoff_m": 0.5}, "backoff_m must be in"),
    ({"rotation_missing_fraction": 1.0}, "rotation_missing_fraction"),
    ({"keepout": 0.3}, "keepout"),
])
def test_config_is_checked(doc, message) -> None:
    with pytest.raises(ConfigError, match=message):
        build_dataclass(Table("r.toml", "blocked", doc), BlockedConfig)


def test_the_runtime_config_reads_a_blocked_table() -> None:
    import tomllib

    from raptor.config import parse_config
    from tests.mission.util import EXAMPLE, NoEkf

    doc = tomllib.loads(EXAMPLE.read_text())
    doc["estimator"] = {}
    assert parse_config(doc, "r.toml", NoEkf).blocked == BlockedConfig()
    doc["blocked"] = {"keepout_m": 0.4, "backoff_m": 0.03}
    cfg = parse_config(doc, "r.toml", NoEkf).blocked
    assert (cfg.keepout_m, cfg.backoff_m) == (0.4, 0.03)
    doc["blocked"] = {"keepout_size_m": 0.4}
    with pytest.raises(ConfigError, match=r"blocked\.keepout_size_m"):
        parse_config(doc, "r.toml", NoEkf)
