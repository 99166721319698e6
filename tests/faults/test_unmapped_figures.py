"""The unmapped-obstacle figures: what a mark makes unseeable, latency and pushes."""

from __future__ import annotations

import json

from raptor.bed import rectangle
from raptor.mission.obstacles import ObstacleStore
from tools.faults.unmapped_figures import contacts_and_latency, longest_push_s, unseeable_cells

CAMERA = {"height_m": 0.2251, "fov_rad": 0.92412}


def _working(tmp_path):
    bed = rectangle(3.0, 1.8)
    store = ObstacleStore(tmp_path, bed, fsync=False)
    store.add(1.5, 0.9, 0.3, 0.0, "travel", "test", (1.3, 0.9, 0.0))
    return bed, store.working_bed()


def test_a_camera_under_the_body_cannot_see_into_a_mark(tmp_path) -> None:
    bed, working = _working(tmp_path)
    up = {"camera": CAMERA, "design": {"x_m": 0.0, "y_m": 0.0, "alpha_rad": 0.0,
                                       "beta_rad": 0.0}}
    _, lost, cell_m2 = unseeable_cells(up, bed, working)
    # the mark's 0.09 m² and a ring the body cannot stand over, nothing far from it
    assert 0.09 < lost * cell_m2 < 0.4
    assert unseeable_cells(up, bed, bed)[1] == 0          # no mark, nothing lost


def test_a_camera_looking_sideways_sees_into_the_mark_from_beside_it(tmp_path) -> None:
    bed, working = _working(tmp_path)
    side = {"camera": CAMERA, "design": {"x_m": -0.149, "y_m": -0.1, "alpha_rad": 0.85,
                                         "beta_rad": 0.687}}
    assert unseeable_cells(side, bed, working)[1] == 0


def test_latency_contacts_and_the_longest_push(tmp_path) -> None:
    states = [(0.0, "row", ""), (10.3, "backing", "blocked"), (11.0, "paused", ""),
              (12.0, "row", ""), (30.0, "done", "")]
    events = [{"event": "collision", "t_s": 10.0, "feature": 2, "unmapped": True},
              {"event": "collision", "t_s": 20.0, "feature": 1}]          # a mapped part
    contacts, latency, backoffs = contacts_and_latency(states, events, n_mapped=2)
    assert contacts == {0: 1} and latency == {0: 0.3} and backoffs == 1
    truth = tmp_path / "truth.jsonl"
    lines = [{"t_s": round(0.02 * k, 2), "contact": 10.0 <= 0.02 * k <= 10.5} for k in range(600)]
    truth.write_text("\n".join(json.dumps(d) for d in lines))
    # in contact 10.0–10.5 s, backing from 10.3 s: pushed 10.0–10.28 s
    assert abs(longest_push_s(truth, states) - 0.28) < 0.021
