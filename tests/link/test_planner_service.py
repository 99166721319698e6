"""The planner service over a real Zenoh session: progress, plans, errors, concurrency."""

from __future__ import annotations

import asyncio
import contextlib
import importlib.util
import json
import os
import signal
import subprocess
import time

import pytest

from raptor.cli import main
from raptor.link import codec
from raptor.link.client import ask
from raptor.link.config import listening_locators, open_session
from raptor.link.errors import RemoteError
from raptor.link.keys import planner_plan
from raptor.link.planner_service import PlannerService
from raptor.plan import plan_from_json
from tests.link.conftest import client_settings, robot_settings

FAKE = "tests.link.fake_planner:plan_request"


@contextlib.asynccontextmanager
async def service(plan_fn: str = FAKE, workers: int = 2):
    svc = PlannerService(robot_settings(), "raptor", workers=workers, plan_fn=plan_fn)
    task = asyncio.create_task(svc.run())
    try:
        async with asyncio.timeout(30):
            await svc.ready.wait()
        locator = (await asyncio.to_thread(listening_locators, svc.session))[0]
        session = await asyncio.to_thread(open_session, client_settings(locator))
        try:
            yield svc, session, locator
        finally:
            session.close()
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def test_plan_with_progress_and_errors():
    async with service() as (_, session, _loc):
        progress: list[float] = []
        plan = await ask(session, planner_plan(), codec.encode({"work_s": 1.0}), 20,
                         progress.append)
        assert plan_from_json(plan).n_rows == 1
        assert progress and progress == sorted(progress) and progress[-1] <= 1.0
        with pytest.raises(RemoteError) as info:
            await ask(session, planner_plan(), codec.encode({"pop": 0}), 20)
        assert (info.value.code, info.value.reason) == ("bad-request",
                                                         "pop: unknown request field")
        with pytest.raises(RemoteError) as info:
            await ask(session, planner_plan(), b"{oops", 20)
        assert info.value.code == "bad-request"


async def test_requests_run_side_by_side():
    async with service(workers=2) as (_, session, _loc):
        plans = await asyncio.gather(*(ask(session, planner_plan(),
                                           codec.encode({"work_s": 1.5}), 30)
                                       for _ in range(2)))
    a, b = (p["served"] for p in plans)
    assert a["pid"] != b["pid"]
    assert a["t0"] < b["t1"] and b["t0"] < a["t1"]       # their working intervals overlap


def test_ctl_plan_writes_the_plan(tmp_path, capsys):
    async def go():
        async with service() as (_, _session, locator):
            req = tmp_path / "req.json"
            req.write_text(json.dumps({"length_m": 2.0}))
            out = tmp_path / "plan.json"
            code = await asyncio.to_thread(main, ["ctl", "--connect", locator, "plan",
                                                  "--request", str(req), "--out", str(out)])
            return code, out
    code, out = asyncio.run(go())
    assert code == 0
    assert plan_from_json(json.loads(out.read_text())).path_length_m == pytest.approx(2.0)
    assert "plan: 1 motions, path" in capsys.readouterr().out


def test_ctl_plan_without_a_planner_is_unreachable(capsys):
    from tests.link.procs import robot_process
    with robot_process("r1", {"mode": "peer", "listen": ["tcp/127.0.0.1:0"],
                              "adminspace": True}) as (_, locator):
        assert main(["ctl", "--connect", locator, "--timeout", "0.5", "plan"]) == 3
        assert "no planner answered on raptor/planner/plan" in capsys.readouterr().err
        assert main(["ctl", "--connect", locator, "plan"]) == 3  # at once, not after 600 s
        err = capsys.readouterr().err
        assert "no planner answered on raptor/planner/plan (is" in err and "600" not in err


@pytest.mark.skipif(importlib.util.find_spec("raptor.footprint.service") is None,
                    reason="the planner (raptor.footprint.service) is not merged into this branch")
async def test_real_planner_answers_a_plan_query():
    async with service("raptor.footprint.service:plan_request", workers=1) as (_, session, _l):
        request = {"bed": {"length_m": 3.0, "width_m": 2.0}, "model": "paper",
                   "pop": 20, "gens": 5, "seed": 1}
        progress: list[float] = []
        plan = await ask(session, planner_plan(), codec.encode(request), 120, progress.append)
        assert plan_from_json(plan).bed_length_m == 3.0
        with pytest.raises(RemoteError) as info:
            await ask(session, planner_plan(), codec.encode({"pop": 0}), 60)
        assert info.value.code == "bad-request" and "pop" in info.value.reason
        from raptor.bed import load_bed
        doc = load_bed("b1-rods-4x2").to_json()
        doc["features"][1]["properties"]["radius_m"] = -0.01
        with pytest.raises(RemoteError) as info:
            await ask(session, planner_plan(), codec.encode({"bed_file": doc}), 60)
        assert info.value.code == "bad-request"
        assert info.value.reason == "bed_file: feature 1 (rod): negative radius_m -0.01"
        empty = load_bed("b0-paper-4x2").to_json()
        plan = await ask(session, planner_plan(),
                         codec.encode({"bed_file": empty, "pop": 8, "gens": 2}), 120)
        assert plan["bed"]["name"] == "b0-paper-4x2" and plan["bed_file"] == empty
        assert plan["model"] == "ceiling"                    # the default planner
        assert (plan["bed"]["length_m"], plan["bed"]["width_m"]) == (4.0, 2.0)


async def test_too_many_pending_requests_are_refused_as_busy():
    svc = PlannerService(robot_settings(), workers=1, plan_fn=FAKE, max_pending=1)
    task = asyncio.create_task(svc.run())
    try:
        await asyncio.wait_for(svc.ready.wait(), 30)
        locator = (await asyncio.to_thread(listening_locators, svc.session))[0]
        session = await asyncio.to_thread(open_session, client_settings(locator))
        try:
            first = asyncio.ensure_future(ask(session, planner_plan(),
                                              codec.encode({"work_s": 1.0}), 20))
            await asyncio.sleep(0.3)
            with pytest.raises(RemoteError) as info:
                await ask(session, planner_plan(), codec.encode({}), 20)
            assert info.value.code == "busy"
            assert (await first)["motions"]
        finally:
            session.close()
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


@pytest.mark.parametrize(("sig", "to_group", "code"), [
    (signal.SIGINT, True, 130), (signal.SIGTERM, False, 143)])
def test_serve_stops_on_the_first_signal_mid_plan_and_leaves_nothing(tmp_path, sig, to_group,
                                                                     code):
    """A true-model plan under way (a service worker and its own 2-process pool): the first
    Ctrl-C (to the group, as a terminal sends it) or SIGTERM (to the service) ends everything
    within 2 s, exit 128 + signal, one line, no traceback, no process left."""
    from tests.footprint.proctree import alive, descendants, signal_and_wait, wait_for_descendants
    from tests.link.procs import PY, ROOT, _first_line, router_process

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    request = tmp_path / "req.json"
    request.write_text(json.dumps({"model": "true", "pop": 40, "gens": 500, "workers": 2}))
    with router_process() as (_router, endpoint):
        serve = subprocess.Popen([PY, "-m", "raptor", "planner", "serve", "--connect", endpoint,
                                  "--workers", "1"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True, start_new_session=True)
        ctl = None
        try:
            assert _first_line(serve, 60).startswith("raptor planner: serving")
            ctl = subprocess.Popen([PY, "-m", "raptor", "ctl", "--connect", endpoint, "plan",
                                    "--request", str(request)], cwd=ROOT, env=env,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            # the service worker, its plan's fork server and 2 pool processes
            kids = wait_for_descendants(serve.pid, 4, 60)
            time.sleep(1.0)
            kids = descendants(serve.pid)
            assert len(kids) >= 4, kids
            _, err, took = signal_and_wait(serve, sig, to_group)
        finally:
            for p in (serve, ctl):
                if p is not None and p.poll() is None:
                    p.kill()
                    p.wait()
    assert serve.returncode == code, err
    assert took < 2.0, took
    assert "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith(
        f"raptor planner: stopped ({signal.Signals(sig).name}); 0 requests served, "
        f"1 abandoned unanswered")
    time.sleep(0.3)
    assert alive(kids) == []


async def test_serve_with_dask_evaluates_there_and_refuses_a_request_naming_one():
    pytest.importorskip("distributed")
    from raptor.footprint.workers import loopback_cluster

    request = {"model": "true", "bed": {"length_m": 3.0, "width_m": 2.0}, "pop": 12,
               "gens": 2, "seed": 3}
    with loopback_cluster(1) as address:
        svc = PlannerService(robot_settings(), "raptor", workers=1,
                             plan_fn="raptor.footprint.service:plan_request", dask=address)
        task = asyncio.create_task(svc.run())
        try:
            await asyncio.wait_for(svc.ready.wait(), 30)
            locator = (await asyncio.to_thread(listening_locators, svc.session))[0]
            session = await asyncio.to_thread(open_session, client_settings(locator))
            try:
                plan = await ask(session, planner_plan(), codec.encode(request), 120)
                with pytest.raises(RemoteError) as info:
                    await ask(session, planner_plan(),
                              codec.encode({**request, "dask": "tcp://10.0.0.1:8786"}), 30)
            finally:
                session.close()
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        from distributed import Client
        with Client(address) as client:
            prefixes = client.run_on_scheduler(lambda dask_scheduler: list(
                dask_scheduler.task_prefixes))
    assert "eval_chunk" in prefixes                    # the population went to the cluster
    assert info.value.code == "bad-request" and info.value.reason.startswith("dask: set by")
    from raptor.footprint.service import plan_request
    local = await asyncio.to_thread(plan_request, {**request, "workers": 1})
    assert plan["front"] == local["front"]


def test_serve_refuses_an_unreachable_dask_in_one_line(capsys):
    assert main(["planner", "serve", "--dask", "tcp://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("raptor planner: error: --dask: cannot reach")
