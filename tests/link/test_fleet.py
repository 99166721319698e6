"""A fleet on one router: two robots (own processes), a planner, an operator.

Each robot is addressed by name and commands to one never reach the other; a robot asks the
planner for its plan through the router. The secured variant runs the router with mutual TLS and
the access-control list (robots may serve only their own keys).
"""

from __future__ import annotations

import asyncio
import contextlib

import pytest

from raptor.cli import main
from raptor.link import codec
from raptor.link.client import ask
from raptor.link.config import Mode, Tls, ZenohSettings, open_session
from raptor.link.errors import LinkUnreachable
from raptor.link.keys import RobotKeys, planner_plan
from raptor.link.planner_service import PlannerService
from tests.link.pki import make_ca, make_leaf
from tests.link.procs import robot_process, router_process

R1, R2 = RobotKeys("r1"), RobotKeys("r2")


@contextlib.asynccontextmanager
async def planner(settings: ZenohSettings):
    svc = PlannerService(settings, workers=1, plan_fn="tests.link.fake_planner:plan_request")
    task = asyncio.create_task(svc.run())
    try:
        await asyncio.wait_for(svc.ready.wait(), 30)
        yield svc
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def wait_for_robots(session, n: int) -> None:
    for _ in range(200):
        tokens = await asyncio.to_thread(
            lambda: [r for r in session.liveliness().get("raptor/*/alive", timeout=1) if r.ok])
        if len(tokens) >= n:
            return
        await asyncio.sleep(0.05)
    raise AssertionError("robots did not come up")


async def exercise_fleet(op_session, op_ctl_argv: list[str]) -> None:
    await wait_for_robots(op_session, 3)          # r1, r2 and the planner
    r1 = await ask(op_session, R1.cmd("start"), codec.encode_request(
        "start", {"plan_request": {"length_m": 2.5}}), 20)
    assert r1["state"] == "running"
    assert (await ask(op_session, R2.cmd("status"), b"", 5))["state"] == "idle"
    await ask(op_session, R2.cmd("estop"), b"", 5)
    s1 = await ask(op_session, R1.cmd("status"), b"", 5)
    s2 = await ask(op_session, R2.cmd("status"), b"", 5)
    assert (s1["state"], s1["commands"]) == ("running", 2)     # start, status
    assert (s2["state"], s2["commands"]) == ("estop", 3)       # status, estop, status
    code = await asyncio.to_thread(main, [*op_ctl_argv, "--robot", "r1", "pause"])
    assert code == 0
    assert (await ask(op_session, R2.cmd("status"), b"", 5))["state"] == "estop"
    # the laptop pushes a plan: planner -> ctl -> robot r2
    code = await asyncio.to_thread(main, [*op_ctl_argv, "--robot", "r2", "plan", "--upload"])
    assert code == 0
    assert (await ask(op_session, R2.cmd("status"), b"", 5))["commands"] == 6


async def test_fleet_on_one_router():
    with (router_process() as (_, router),
          robot_process("r1", {"mode": "client", "connect": [router]}),
          robot_process("r2", {"mode": "client", "connect": [router]})):
        async with planner(ZenohSettings(mode=Mode.CLIENT, connect=(router,))):
            session = await asyncio.to_thread(
                open_session, ZenohSettings(mode=Mode.CLIENT, connect=(router,)))
            try:
                await exercise_fleet(session, ["ctl", "--connect", router])
            finally:
                session.close()


async def test_secured_fleet_mtls_and_acl(tmp_path):
    make_ca(tmp_path, "ca")
    for cn in ("router", "r1", "r2", "planner", "operator", "viewer"):
        make_leaf(tmp_path, "ca", cn)
    (tmp_path / "router.toml").write_text(
        '[link]\nlisten = ["tls/127.0.0.1:0"]\noperators = ["operator"]\nviewers = ["viewer"]\n'
        'robots = ["r1", "r2"]\nplanners = ["planner"]\n'
        '[link.tls]\nca_path = "ca.pem"\ncert_path = "router.pem"\nkey_path = "router.key"\n'
        'mutual = true\n')

    def tls(cn: str) -> dict:
        return {"ca": str(tmp_path / "ca.pem"), "cert": str(tmp_path / f"{cn}.pem"),
                "key": str(tmp_path / f"{cn}.key"), "mutual": True}

    def client(cn: str, router: str) -> ZenohSettings:
        return ZenohSettings(mode=Mode.CLIENT, connect=(router,), tls=Tls(**tls(cn)))

    with router_process("--config", str(tmp_path / "router.toml")) as (_, router):
        assert router.startswith("tls/")
        with (robot_process("r1", {"mode": "client", "connect": [router], "tls": tls("r1")}),
              robot_process("r2", {"mode": "client", "connect": [router], "tls": tls("r2")})):
            async with planner(client("planner", router)):
                (tmp_path / "op.toml").write_text(
                    f'[link]\nconnect = ["{router}"]\n[link.tls]\nca_path = "ca.pem"\n'
                    'cert_path = "operator.pem"\nkey_path = "operator.key"\nmutual = true\n')
                op = await asyncio.to_thread(open_session, client("operator", router))
                viewer = await asyncio.to_thread(open_session, client("viewer", router))
                # a robot identity cannot command its neighbour
                rogue = await asyncio.to_thread(open_session, client("r1", router))
                try:
                    await exercise_fleet(op, ["ctl", "--config", str(tmp_path / "op.toml")])
                    assert (await ask(viewer, R1.cmd("status"), b"", 5))["state"] == "paused"
                    for session in (viewer, rogue):
                        with pytest.raises(LinkUnreachable):
                            await ask(session, R2.cmd("stop"), b"", 1)
                    assert (await ask(op, R2.cmd("status"), b"", 5))["state"] == "estop"
                    plan = await ask(viewer, planner_plan(), codec.encode({}), 10)
                    assert plan["motions"]
                finally:
                    for s in (op, viewer, rogue):
                        s.close()
        with pytest.raises(LinkUnreachable):
            await asyncio.to_thread(open_session, ZenohSettings(mode=Mode.CLIENT,
                                                                connect=(router,)))


def test_router_usage_error(capsys):
    assert main(["router", "--listen", "tcp/127.0.0.1"]) == 2
    assert "--listen" in capsys.readouterr().err




@pytest.mark.slow
def test_planner_cli_with_the_real_planner_through_a_router(tmp_path, capsys):
    """``raptor planner serve`` and ``raptor ctl plan`` as a user runs them."""
    from tests.link.procs import started

    with (router_process() as (_, router),
          started(["-m", "raptor", "planner", "serve", "--connect", router, "--workers", "1"],
                  timeout_s=60) as (_, line)):
        assert line.startswith("raptor planner: serving raptor/planner/plan via")
        out = tmp_path / "plan.json"
        assert main(["ctl", "--connect", router, "--timeout", "120", "plan", "--bed", "3x2",
                     "--model", "paper", "--pop", "12", "--gens", "3", "--out", str(out)]) == 0
        from raptor.plan import load_plan
        assert load_plan(out).bed_length_m == 3.0
        assert main(["ctl", "--connect", router, "--timeout", "60", "plan", "--pop", "0"]) == 1
        assert "planner refused: bad-request: pop" in capsys.readouterr().err
