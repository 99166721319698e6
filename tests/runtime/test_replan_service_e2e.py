"""The replan after a back-off on the planner service, off the tick: the real runtime on null
modems against the simulated world (the box on row 0 of ``test_blocked_replan_e2e``), its
Zenoh link joined to a real router and the real planner service (``raptor planner serve``).

* the service path: the robot asks ``planner/replan``, the planner answers with the rest of
  the plan around the keep-out — the part of row 0 beyond the box included — the mission ends
  ``done`` and the body never enters the keep-out;
* no planner running: the robot replans locally at once and finishes;
* the tick is never blocked by a replan: with a replan that takes 0.5 s (a big bed's cost),
  on the real clock, the ticks meanwhile stay short and keep coming.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from shapely.geometry import box as shapely_box

from raptor.cli import main
from raptor.clock import ClockSpec
from raptor.clock import run as run_on_clock
from raptor.geofence import body_at
from raptor.link.config import Mode, ZenohSettings
from raptor.link.keys import RobotKeys
from raptor.link.robot import ZenohRobotLink
from raptor.mission import replan_local
from raptor.plan import Pose2D, Straight, plan_from_json, plan_hash
from raptor.sim.config import dumps_toml
from raptor.sim.procs import ProcessGroup, free_port
from raptor.sim.world import WorldConfig
from tests.mission.util import REPLAN_BED as BED
from tests.mission.util import REPLAN_YS as YS
from tests.mission.util import three_rows
from tests.runtime.harness import VIRTUAL, Scenario, config_doc, wait_until
from tests.sim.unmapped_util import box, write_unmapped

pytestmark = pytest.mark.slow
BOX = (1.5, 0.2, 1.8, 0.5)


@contextlib.contextmanager
def services(tmp_path: Path, planner: bool) -> Iterator[str]:
    """A Zenoh router and (``planner``) the real planner service, as processes."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with ProcessGroup(tmp_path / "logs") as procs:
        router = procs.start("router", "router", "--listen", endpoint, stdout_pipe=True)
        procs.wait_line(router, "router: listening", 30.0)
        if planner:
            svc = procs.start("planner", "planner", "serve", "--connect", endpoint,
                              "--workers", "1", stdout_pipe=True)
            procs.wait_line(svc, "planner: serving", 120.0)
        yield endpoint


def overrides(blocked: dict[str, Any] | None = None,
              more: dict[str, dict[str, Any]] | None = None) -> dict[str, dict[str, Any]]:
    return {"mission": {"bed_length_m": BED[0], "bed_width_m": BED[1]},
            "blocked": blocked or {}, **(more or {})}


def scenario(tmp_path: Path, link: ZenohRobotLink | None,
             blocked: dict[str, Any] | None = None,
             more: dict[str, dict[str, Any]] | None = None, capture: bool = False) -> Scenario:
    unmapped = write_unmapped(tmp_path / "unmapped.json", box(*BOX))
    return Scenario(tmp_path, plan=three_rows(), line="nullmodem", link=link,
                    overrides=overrides(blocked, more), capture=capture,
                    world=WorldConfig(bed_length_m=BED[0], bed_width_m=BED[1],
                                      start=(0.35, YS[0], 0.0), unmapped_file=str(unmapped)))


def config_file(tmp_path: Path, sc: Scenario, doc_overrides: dict[str, dict[str, Any]]) -> Path:
    """The scenario's runtime config as a file (a replay runs with it: the harness's config
    has no file text in the capture)."""
    doc = config_doc(tmp_path, sc.device_dir, widen=False)
    for section, values in doc_overrides.items():
        doc.setdefault(section, {}).update(values)
    path = tmp_path / "recorded.toml"
    path.write_text(dumps_toml(doc))
    return path


def drive_to_the_end(sc: Scenario, link: ZenohRobotLink | None) -> dict[str, Any]:
    """Start, follow the mission to its end; the body against the keep-outs once replanned
    (every 5 ms of loop time), the plant's poses after the replan."""
    seen: dict[str, Any] = {"in_keepout": [], "after": []}

    async def watch() -> None:
        marks: list = []
        while True:
            p = sc.world.plant
            if sc.runtime.core.blocked.replans:
                if not marks:
                    marks.extend(m for ob in sc.runtime.core.blocked.store.obstacles
                                 if (m := ob.footprint(shapely_box(0.0, 0.0, *BED))))
                if any(body_at(Pose2D(p.x_m, p.y_m, p.yaw_rad)).intersects(m) for m in marks):
                    seen["in_keepout"].append((round(p.x_m, 3), round(p.y_m, 3)))
                seen["after"].append((p.x_m, p.y_m))
            await asyncio.sleep(0.005)

    async def script(sc: Scenario) -> None:
        await sc.ready(30.0)
        if link is not None:
            await wait_until(lambda: link.ready.is_set(), 30.0, "the link")
        async with asyncio.TaskGroup() as tg:
            watcher = tg.create_task(watch())
            # off the tick grid: a command at a tick's very time on the virtual clock ran
            # after that tick here and would run before it in a replay
            await asyncio.sleep(0.007)
            await sc.command("start")
            await wait_until(lambda: sc.state in ("done", "fault") or (
                sc.state == "paused" and "operator" in sc.runtime.mission.reason), 200.0, "done")
            seen["status"] = await sc.command("status")
            watcher.cancel()

    code, _ = run_on_clock(sc.run(script), VIRTUAL)
    assert code == 0
    return seen


def robot_link(endpoint: str) -> ZenohRobotLink:
    return ZenohRobotLink(RobotKeys("r1"), ZenohSettings(mode=Mode.CLIENT, connect=(endpoint,)))


def test_the_planner_service_replans_the_rest_around_the_box(tmp_path, capsys):
    record = {"capture": {"enabled": True, "directory": str(tmp_path / "captures")}}
    with services(tmp_path, planner=True) as endpoint:
        link = robot_link(endpoint)
        sc = scenario(tmp_path, link, more=record, capture=True)
        seen = drive_to_the_end(sc, link)
    mission, b = sc.runtime.mission, sc.runtime.core.blocked
    assert mission.state.value == "done", mission.reason
    assert b.detections == 1 and len(b.replans) == 1
    r = b.replans[0]
    assert r.source == "service", r.reason
    assert "by the planner service" in r.reason
    assert seen["in_keepout"] == []
    # the planner's plan returns to row 0 beyond the box: nothing of it is given up in full,
    # and the robot drove there (x beyond the box's far side, on row 0's line)
    assert r.given_up_rows == ()
    new = plan_from_json(json.loads((tmp_path / "state" / "plan.json").read_text()))
    assert plan_hash(new) == mission.plan_id
    beyond = [m for m in new.motions if isinstance(m, Straight) and m.row == 0]
    assert len(beyond) == 1 and beyond[0].from_m[0] > BOX[2] and beyond[0].to_m[0] > 2.5
    assert any(x > BOX[2] + 0.3 and abs(y - YS[0]) < 0.05 for x, y in seen["after"])
    assert {0, 1, 2} <= set(mission.rows_completed)
    assert seen["status"]["health"]["blocked"]["replans"][0]["source"] == "service"
    # the replay has no link and no planner: it hands the recorded result in at its tick and
    # reproduces every byte the robot sent
    (mcap,) = sorted((tmp_path / "captures").glob("*.mcap"))
    capsys.readouterr()
    code = main(["replay", str(mcap), "--json", "--config",
                 str(config_file(tmp_path, sc, overrides(more=record)))])
    replayed = json.loads(capsys.readouterr().out)
    assert replayed["divergence"] is None, replayed["divergence"]
    assert replayed["reproduced"] is True and code == 0
    assert replayed["mission_state"] == "done"


def test_without_a_planner_the_robot_replans_locally_and_finishes(tmp_path):
    with services(tmp_path, planner=False) as endpoint:
        link = robot_link(endpoint)
        sc = scenario(tmp_path, link, {"replan_timeout_s": 30.0})
        t0 = time.monotonic()
        seen = drive_to_the_end(sc, link)
        wall_s = time.monotonic() - t0
    mission, b = sc.runtime.mission, sc.runtime.core.blocked
    assert mission.state.value == "done", mission.reason
    r = b.replans[0]
    assert r.source == "local", r.reason
    assert "no planner answered on raptor/planner/replan" in r.reason
    # the local replan keeps row 0's far side too: no row is given up whole
    assert r.given_up_rows == () and r.given_up_m2 is not None and r.given_up_m2 > 0
    assert seen["in_keepout"] == []
    # nothing serves the key: the query ends at once, not after the 30 s timeout
    assert wall_s < 30.0 + 60.0


def test_a_slow_replan_never_blocks_the_tick(tmp_path, monkeypatch):
    """A replan of 0.5 s of wall time (a big bed's exact checks): the ticks around it stay
    short and keep coming, on the real clock (the thread takes real time). The loop's and the
    devices' margins are widened as for the other real-time runs on a shared host: a host
    hiccup must not fault the run before the replan (before this change, the replan's tick
    itself lasted the 0.5 s)."""
    real = replan_local.replan_rest
    calls: list[float] = []

    def slow(*args: Any, **kwargs: Any) -> Any:
        time.sleep(0.5)
        calls.append(time.monotonic())
        return real(*args, **kwargs)

    # run_replan imports it from there when a replan runs
    monkeypatch.setattr(replan_local, "replan_rest", slow)
    sc = scenario(tmp_path, None, {"replan": "local"},
                  {"limits": {"max_overrun_s": 1.0, "device_timeout_s": 0.5}})
    durations: list[tuple[float, float]] = []       # (loop time, wall duration of the tick)
    tick = sc.runtime.core.tick

    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        out = tick(*args, **kwargs)
        durations.append((args[0], time.perf_counter() - t0))
        return out

    sc.runtime.core.tick = timed  # type: ignore[method-assign]

    async def script(sc: Scenario) -> None:
        await sc.ready(30.0)
        await sc.command("start")
        await wait_until(lambda: bool(sc.runtime.core.blocked.replans) or sc.state == "fault",
                         60.0, "the replan")
        await asyncio.sleep(1.0)

    code, _ = run_on_clock(sc.run(script), ClockSpec.from_speed(1.0))
    assert code == 0
    b = sc.runtime.core.blocked
    assert len(calls) == 1 and b.replans, sc.runtime.mission.reason
    asked = b.replans[0].t_s        # the tick the result entered; it was asked ≥ 0.5 s before
    window = [d for t, d in durations if asked - 0.5 <= t <= asked + 0.5]
    logging.getLogger(__name__).info("ticks within 0.5 s of the replan: %d, longest %.1f ms",
                                     len(window), 1e3 * max(window))
    assert max(window) < 0.25, max(window)          # no tick waited for the replan
    assert len(window) >= 30, len(window)           # the loop kept ticking meanwhile
    assert b.replans[0].source == "local" and sc.runtime.mission.state.value != "fault"
