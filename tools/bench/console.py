"""Console update rate: pose messages per second from a robot's link to a page's WebSocket.

A real robot link (:class:`raptor.link.robot.ZenohRobotLink`) publishes poses at a set rate
over loopback Zenoh; ``raptor console``'s hub and web server (in this process, the real aiohttp
server on a loopback port) paint the live coverage of a plan with a camera and forward each
pose to an aiohttp WebSocket client standing in for the page. Measured: poses reaching the
client per second against poses published (the baseline, same run), and the publish-to-page
latency (one loop clock for both ends). The browser's own figure is in the browser test
(``out/artifacts/console-e2e.json``): at the runtime's 10 Hz every pose reaches the page.

``python -m tools.bench.console [--quick]``
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import statistics
import sys

from tools.bench import Result

RATES_HZ = (10.0, 50.0, 200.0, 1000.0)


def _plan() -> dict:
    return {"schema": "raptor.plan/1", "bed": {"length_m": 4.0, "width_m": 2.0},
            "start": {"x_m": 0.5, "y_m": 1.0, "yaw_rad": 0.0},
            "motions": [{"kind": "straight", "from_m": [0.5, 1.0], "to_m": [3.5, 1.0],
                         "row": 0}],
            "camera": {"height_m": 0.2251, "fov_rad": 0.92412},
            "design": {"x_m": 0.0, "y_m": -0.0999, "alpha_rad": 0.3, "beta_rad": 0.5}}


async def _measure(rate_hz: float, duration_s: float) -> tuple[float, float, float, float]:
    """(published/s, received/s, latency p50 s, latency p99 s) at ``rate_hz``."""
    import aiohttp
    from aiohttp import web

    from raptor.console.hub import Hub, PlanLibrary
    from raptor.console.server import Console
    from raptor.link.config import Mode, ZenohSettings, listening_locators
    from raptor.link.keys import RobotKeys
    from raptor.link.robot import ZenohRobotLink
    from tests.link.mini_runtime import MiniRuntime

    loop = asyncio.get_running_loop()
    link = ZenohRobotLink(RobotKeys("bench"), ZenohSettings(
        mode=Mode.PEER, listen=("tcp/127.0.0.1:0",), adminspace=True))
    robot_task = asyncio.create_task(link.run(MiniRuntime(link)))
    await link.ready.wait()
    locator = (await asyncio.to_thread(listening_locators, link.session))[0]
    hub = Hub(ZenohSettings(mode=Mode.CLIENT, connect=(locator,)), "raptor", PlanLibrary())
    pid = hub.plans.add(_plan())
    console = Console(hub)
    hub_task = asyncio.create_task(hub.run())
    runner = web.AppRunner(console.app(), access_log=None)
    await runner.setup()
    site = web.TCPSite(runner, "127.0.0.1", 0)
    await site.start()
    port = runner.addresses[0][1]
    latencies: list[float] = []
    received = 0
    try:
        await hub.ready.wait()
        async with aiohttp.ClientSession() as http, \
                http.ws_connect(f"http://127.0.0.1:{port}/ws") as ws:
            await ws.send_str(json.dumps({"type": "select", "robot": "bench"}))
            await asyncio.sleep(0.5)
            link.publish_state({"state": "row", "reason": "", "plan_id": pid})

            async def reader() -> None:
                nonlocal received
                async for msg in ws:
                    doc = json.loads(msg.data)
                    if doc.get("type") == "pose":
                        received += 1
                        latencies.append(loop.time() - doc["pose"]["t_s"])

            task = asyncio.create_task(reader())
            await asyncio.sleep(0.3)
            published, t0 = 0, loop.time()
            while (t := loop.time()) - t0 < duration_s:
                x = 0.5 + 3.0 * ((t - t0) / duration_s)
                link.publish_pose({"t_s": t, "x_m": x, "y_m": 1.0, "yaw_rad": 0.0,
                                   "health": "ok"})
                published += 1
                await asyncio.sleep(max(0.0, t0 + published / rate_hz - loop.time()))
            await asyncio.sleep(0.5)
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
    finally:
        await runner.cleanup()
        for t in (hub_task, robot_task):
            t.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await t
    lat = sorted(latencies) or [float("nan")]
    p99 = lat[min(len(lat) - 1, int(0.99 * len(lat)))]
    return published / duration_s, received / duration_s, statistics.median(lat), p99


def run(quick: bool) -> list[Result]:
    duration_s = 2.0 if quick else 5.0
    out: list[Result] = []
    for rate in RATES_HZ[:2] if quick else RATES_HZ:
        pub, got, p50, p99 = asyncio.run(_measure(rate, duration_s))
        out.append(Result("console", f"poses to the page at {rate:g} Hz", got, "msg/s",
                          "published", pub, target="all of them", ok=got >= 0.98 * pub))
        out.append(Result("console", f"publish-to-page latency p50 at {rate:g} Hz", p50 * 1e3,
                          "ms"))
        out.append(Result("console", f"publish-to-page latency p99 at {rate:g} Hz", p99 * 1e3,
                          "ms", target="< 100 ms", ok=p99 < 0.1))
    return out


if __name__ == "__main__":
    for r in run("--quick" in sys.argv):
        base = f"  (baseline {r.baseline} {r.baseline_value:.1f})" if r.baseline else ""
        print(f"{r.metric:<44} {r.value:9.2f} {r.unit}{base}")
