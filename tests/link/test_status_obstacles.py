"""``raptor ctl status`` lists the keep-outs a blocked robot marked and what replans gave up."""

from __future__ import annotations

from raptor.link.watch import render_status


def test_status_lists_the_obstacles_and_the_area_given_up() -> None:
    health = {"blocked": {
        "detections": 1, "events": [],
        "obstacles": [{"index": 0, "x_m": 1.5, "y_m": 0.34, "size_m": 0.3, "t_s": 12.0,
                       "motion": "travel", "evidence": "e", "pose": [1.3, 0.35, 0.0]}],
        "replans": [{"given_up_m2": 0.81}], "given_up_row_m": 1.48, "given_up_m2": 0.81}}
    text = render_status("r1", {"state": "row", "health": health})
    assert "obstacle 0: 0.3 m keep-out at (1.50, 0.34) m (travel, t 12.0 s)" in text
    assert "blocked 1 detection(s), 1 replan(s), given up 1.48 m of rows, 0.81 m²" in text
    quiet = render_status("r1", {"state": "row", "health": {"blocked": {
        "detections": 0, "events": [], "obstacles": []}}})
    assert "blocked" not in quiet.split("state")[0] and "obstacle" not in quiet
