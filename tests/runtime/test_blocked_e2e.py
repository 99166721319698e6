"""A robot meets an unmapped box on its row: the real runtime on null modems (virtual time)
against the simulated world.

It detects the contact within 0.5 s, stops pushing, backs off a few centimetres, marks a
keep-out there (journalled: a restart keeps it) and waits for an operator; driven into the same
place again it faults instead of pushing."""

from __future__ import annotations

import asyncio
import json

import pytest

from raptor.clock import run as run_on_clock
from raptor.mission.journal import Journal
from raptor.runtime.api import NullSink
from raptor.runtime.core import ControlCore
from tests.mission.util import two_row_plan
from tests.runtime.harness import VIRTUAL, Scenario, make_config, wait_until, world_config
from tests.sim.unmapped_util import box, write_unmapped

#: the margin on the 0.5 s limit: one control tick (the detector runs in the tick)
TICK_S = 0.02


def test_unmapped_box_on_a_row_is_detected_marked_backed_off_and_kept(tmp_path):
    unmapped = write_unmapped(tmp_path / "unmapped.json", box(1.0, 0.1, 1.3, 0.5))
    sc = Scenario(tmp_path, line="nullmodem", plan=two_row_plan(),
                  overrides={"blocked": {"replan": "none", "backoff_m": 0.05}},
                  world=world_config(unmapped_file=str(unmapped)))
    seen: dict[str, object] = {}
    published: list[dict] = []

    class Sink(NullSink):
        def publish_obstacle(self, obstacle: dict) -> None:
            published.append(obstacle)

    sc.runtime.publisher.sink = Sink()

    async def script(sc: Scenario):
        loop = asyncio.get_running_loop()
        await sc.ready()
        await sc.command("start")
        await wait_until(lambda: sc.world.plant.collisions > 0, 40.0, "contact")
        seen["contact_s"] = loop.time()
        await wait_until(lambda: sc.runtime.core.blocked.detections > 0, 5.0, "a detection")
        seen["x_at_detection"] = sc.world.plant.x_m
        await wait_until(lambda: sc.state == "paused", 10.0, "paused after backing off")
        seen["x_paused"] = sc.world.plant.x_m
        seen["states"] = [tr.state.value for tr in sc.runtime.mission.transitions]
        seen["reason"] = sc.runtime.mission.reason
        seen["status"] = await sc.command("status")
        await sc.command("resume")      # the operator insists: it drives into it again
        await wait_until(lambda: sc.state == "fault", 20.0, "a fault: blocked again")
        seen["fault"] = sc.runtime.mission.reason
        seen["collisions"] = sc.world.plant.collisions

    code, _ = run_on_clock(sc.run(script), VIRTUAL)
    assert code == 0
    ev = sc.runtime.core.blocked.events
    latency_s = ev[0].detection.t_s - float(seen["contact_s"])
    assert latency_s <= 0.5 + TICK_S, latency_s
    assert ev[0].action == "backed-off" and ev[0].obstacle is not None
    assert ev[0].detection.contact_m[0] == pytest.approx(1.0, abs=0.05)
    # backed off along the way it came, a few centimetres
    assert 0.02 < float(seen["x_at_detection"]) - float(seen["x_paused"]) < 0.1
    states = seen["states"]
    assert states[-2:] == ["backing", "paused"], states
    assert "keep-out 0" in str(seen["reason"]) and "operator" in str(seen["reason"])
    health = seen["status"]["health"]
    assert health["blocked"]["detections"] == 1
    assert health["blocked"]["obstacles"][0]["index"] == 0
    # the second time in the same place: a fault, not a push
    assert "blocked again" in str(seen["fault"]) and len(ev) == 2 and ev[1].action == "fault"
    assert int(seen["collisions"]) <= 2
    # published once per detection, with where
    assert [p["action"] for p in published] == ["backed-off", "fault"]
    assert published[0]["obstacle"]["index"] == 0 and published[0]["detections"] == 1
    assert published[0]["contact_m"] == pytest.approx([1.0, 0.3], abs=0.06)
    # journalled: a new core (a restart) has the obstacle in its working bed
    doc = json.loads((tmp_path / "state" / "obstacles.json").read_text())
    assert len(doc["obstacles"]) == 1
    core = ControlCore(make_config(tmp_path, tmp_path / "dev"),
                       Journal(tmp_path / "state" / "journal.json", fsync=False))
    assert [o.index for o in core.blocked.store.obstacles] == [0]
    names = [f.name for f in core.blocked.bed.features]
    assert names == ["found-0"]
