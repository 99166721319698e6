"""A robot meets an unmapped box on a planned row and finishes by itself: the real runtime on
null modems against the simulated world, ``[blocked] replan = "local"`` (the default).

It detects the box once, stops pushing within 0.5 s, backs off, marks a keep-out, replans the
rest around it (the replan passes the plan checks), never enters the keep-out and ends
``done``; the journal and ``plan.json`` follow the new plan; the status reports what was given
up."""

from __future__ import annotations

import asyncio
import json

import pytest
from shapely.geometry import box as shapely_box

from raptor.clock import run as run_on_clock
from raptor.geofence import body_at
from raptor.plan import Pose2D, Straight, plan_from_json, plan_hash
from raptor.runtime.api import NullSink
from raptor.runtime.telemetry import blocked_dict
from raptor.sim.world import WorldConfig
from tests.mission.util import REPLAN_BED, REPLAN_YS, three_rows
from tests.runtime.harness import VIRTUAL, Scenario, wait_until
from tests.sim.unmapped_util import box, write_unmapped

#: the margin on the 0.5 s limits: one control tick (the detector runs in the tick)
TICK_S = 0.02
BED, YS = REPLAN_BED, REPLAN_YS


def test_unmapped_box_on_a_row_is_replanned_around_and_the_mission_finishes(tmp_path):
    unmapped = write_unmapped(tmp_path / "unmapped.json", box(1.5, 0.2, 1.8, 0.5))
    sc = Scenario(tmp_path, plan=three_rows(), line="nullmodem",
                  overrides={"mission": {"bed_length_m": BED[0], "bed_width_m": BED[1]}},
                  world=WorldConfig(bed_length_m=BED[0], bed_width_m=BED[1],
                                    start=(0.35, YS[0], 0.0), unmapped_file=str(unmapped)))
    published: list[dict] = []

    class Sink(NullSink):
        def publish_obstacle(self, obstacle: dict) -> None:
            published.append(obstacle)

    sc.runtime.publisher.sink = Sink()
    seen: dict[str, object] = {"longest_push_s": 0.0, "in_keepout": []}

    async def watch(sc: Scenario) -> None:
        """Each 5 ms: the longest push (contact while driving), the first contact, and the
        body against the marked keep-outs once the replan drives."""
        loop = asyncio.get_running_loop()
        since: float | None = None
        marks: list = []
        while True:
            p = sc.world.plant
            now = loop.time()
            if p.in_contact and "contact_s" not in seen:
                seen["contact_s"] = now
            if p.in_contact and sc.state != "backing":   # zero, then away: not a push
                since = now if since is None else since
                seen["longest_push_s"] = max(float(seen["longest_push_s"]), now - since)
            else:
                since = None
            if sc.state == "paused" and blocked_dict(sc.runtime.core)["replanning"]:
                seen["paused_replanning"] = True   # the status says why it holds still
            if sc.runtime.core.blocked.replans:     # from the replan on (backing starts there)
                if not marks:
                    marks.extend(m for ob in sc.runtime.core.blocked.store.obstacles
                                 if (m := ob.footprint(shapely_box(0.0, 0.0, *BED))))
                body = body_at(Pose2D(p.x_m, p.y_m, p.yaw_rad))
                if any(body.intersects(m) for m in marks):
                    seen["in_keepout"].append((round(p.x_m, 3), round(p.y_m, 3)))
            await asyncio.sleep(0.005)

    async def script(sc: Scenario):
        await sc.ready()
        async with asyncio.TaskGroup() as tg:
            watcher = tg.create_task(watch(sc))
            await sc.command("start")
            await wait_until(lambda: sc.state in ("done", "fault") or (
                sc.state == "paused" and "operator" in sc.runtime.mission.reason), 120.0, "done")
            seen["true_pose"] = (sc.world.plant.x_m, sc.world.plant.y_m)
            seen["status"] = await sc.command("status")
            watcher.cancel()

    code, _ = run_on_clock(sc.run(script), VIRTUAL)
    assert code == 0
    mission = sc.runtime.mission
    assert mission.state.value == "done", (mission.reason, seen["true_pose"])
    b = sc.runtime.core.blocked
    assert b.detections == 1 and b.events[0].action == "backed-off"
    assert sc.world.plant.collisions == 1
    assert float(seen["longest_push_s"]) <= 0.5 + TICK_S, seen["longest_push_s"]
    assert seen["in_keepout"] == []
    latency_s = b.events[0].detection.t_s - float(seen["contact_s"])
    assert latency_s <= 0.5 + TICK_S, latency_s
    assert len(b.replans) == 1 and b.replans[0].resumes_at is not None
    r = b.replans[0]
    # row 0 lost the stretch to where the body can turn again past the box, not the row
    assert r.given_up_rows == () and r.given_up_m2 is not None and r.given_up_m2 > 0
    # row 0's far side (past the box), rows 1 and 2 driven; the new plan the current one, on
    # disk and in the journal
    assert {0, 1, 2} <= set(mission.rows_completed)
    far = [m for m in sc.runtime.core.plan.motions if isinstance(m, Straight) and m.row == 0]
    # (driven either way: the replan orders what is left, raptor.footprint.replan_order)
    assert len(far) == 1 and min(far[0].from_m[0], far[0].to_m[0]) > 1.8
    assert (2.65, 0.35) in (far[0].from_m, far[0].to_m)
    # the coverage so far a later replan request carries: row 0 up to where the robot stood
    (driven,) = sc.runtime.core.driven_before_replans
    assert driven[0] == (0.35, YS[0]) and 1.1 < driven[1][0] < 1.5
    stored = plan_from_json(json.loads((tmp_path / "state" / "plan.json").read_text()))
    assert plan_hash(stored) == mission.plan_id == plan_hash(sc.runtime.core.plan)
    journal = json.loads((tmp_path / "state" / "journal.json").read_text())
    assert journal["plan_id"] == mission.plan_id
    health = seen["status"]["health"]["blocked"]
    assert seen.get("paused_replanning") and health["replanning"] is False
    assert health["given_up_m2"] == pytest.approx(r.given_up_m2, abs=1e-3)
    assert [p["action"] for p in published] == ["backed-off", "replanned"]
    assert published[1]["replan"]["given_up_rows"] == list(r.given_up_rows)
