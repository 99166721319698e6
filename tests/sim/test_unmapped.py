"""Unmapped obstacles and steps: in the world, not in the bed the robot gets."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from raptor.bed import BedError
from raptor.sim.world import SimWorld, WorldConfig
from tests.sim.unmapped_util import (
    box,
    command,
    currents,
    encoder_m,
    rod,
    run,
    write_unmapped,
)


def _world(tmp_path: Path, *features, start=(0.4, 0.5, 0.0)) -> SimWorld:
    f = write_unmapped(tmp_path / "unmapped.json", *features)
    cfg = WorldConfig(bed_length_m=3.0, bed_width_m=1.0, start=start, unmapped_file=str(f))
    return SimWorld(cfg, tmp_path / "dev")


def test_unmapped_box_blocks_the_body_and_is_not_in_the_mapped_bed(tmp_path: Path) -> None:
    w = _world(tmp_path, box(1.0, 0.3, 1.3, 0.7), rod(2.5, 0.5))
    assert len(w.mapped_bed.features) == 0 and len(w.bed.features) == 2
    command(w, 0.15, 0.0)
    run(w, 1.0)
    free_a = max(currents(w))
    run(w, 4.0)
    assert w.plant.x_m == pytest.approx(1.0 - 0.195, abs=0.01)   # front face at the box
    assert encoder_m(w) > 0.7                                     # the wheels kept turning
    assert min(currents(w)) > 4 * free_a and min(currents(w)) > 1.0
    events = [e for e in w._pending if e["event"] == "collision"]
    assert events and events[0]["unmapped"] is True and events[0]["kind"] == "obstacle"


def test_step_spins_the_wheels_and_nothing_moves(tmp_path: Path) -> None:
    w = _world(tmp_path, box(1.0, 0.0, 1.03, 1.0, kind="step"))
    command(w, 0.15, 0.0)
    run(w, 6.0)
    # the front wheels (0.12 m ahead of the centre) stop at the edge; the body overhangs it
    assert w.plant.x_m == pytest.approx(1.0 - 0.12, abs=0.005)
    assert w.plant.v_m_s == 0.0
    before = encoder_m(w)
    run(w, 1.0)
    assert encoder_m(w) - before == pytest.approx(0.15, rel=0.1)   # spinning at full speed
    assert min(currents(w)) > 1.0
    ev = [e for e in w._pending if e["event"] == "collision"]
    assert ev[0]["kind"] == "step" and ev[0]["feature"] == 0 and ev[0]["unmapped"]
    command(w, -0.1, 0.0)   # backing off the edge is free
    run(w, 1.0)
    assert w.plant.x_m < 0.85


def test_turning_against_a_rod_stops_the_rotation(tmp_path: Path) -> None:
    w = _world(tmp_path, rod(0.61, 0.4, 0.01), start=(0.4, 0.5, 0.0))
    command(w, 0.0, 0.8)
    run(w, 1.0)
    assert abs(w.plant.yaw_rad) < math.radians(30)
    assert w.plant.collisions >= 1


@pytest.mark.parametrize(("feature", "message"), [
    (box(2.9, 0.3, 3.3, 0.7), "unmapped feature 0 (obstacle): lies outside the outline"),
    (box(2.9, 0.3, 3.3, 0.7, kind="step"), "unmapped feature 0 (step): lies outside"),
    ({"type": "Feature", "properties": {"kind": "crate"}, "geometry": None},
     "unknown kind 'crate'"),
])
def test_bad_unmapped_features_are_named(tmp_path: Path, feature, message) -> None:
    with pytest.raises(BedError, match=message.replace("(", r"\(").replace(")", r"\)")):
        _world(tmp_path, feature)


def test_sim_cli_refuses_a_bad_unmapped_file_in_one_line(tmp_path: Path, capsys) -> None:
    from raptor.cli import main

    bad = tmp_path / "u.json"
    bad.write_text("{")
    assert main(["sim", "--unmapped", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "u.json: not a JSON document" in err[0]
