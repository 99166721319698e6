"""End to end in a real browser: headless Chromium (Debian's package) driven by Playwright.

The simulated robot is the real system minus the hardware: :class:`raptor.sim.world.SimWorld`
(two RoboClaws and a hedgehog on ptys over one plant) runs in this process so that the test can
look at the simulated controllers; ``raptor router``, ``raptor planner serve``, ``raptor run``
(the runtime, with the ``raptor sim`` configuration for that world) and ``raptor console`` run
as their own processes, connected as ``raptor demo`` connects them. The page must show the pose
moving and the covered area growing, its E-STOP button must stop the simulated motors, a lost
console must grey the page out until it is back (the page reconnects by itself), and its
planning panel must get a Pareto front from the planner service, show a clicked design and
upload it. Screenshots go to ``out/artifacts/``. (Playwright evaluates its predicates with
``eval``, which the page's Content-Security-Policy forbids, so the test's browser context
bypasses CSP; the header itself is checked in test_server.py.)

Run with ``pytest -m browser`` (``tools/ci-browser.sh`` installs what it needs).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.browser, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = Path(os.environ.get("RAPTOR_ARTIFACTS", ROOT / "out" / "artifacts"))
CHROMIUM = os.environ.get("RAPTOR_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
ROBOT = "raptor-sim"
BED = (4.0, 2.0)


def _need_browser() -> None:
    """Skip without Chromium or Playwright — but fail in CI (``RAPTOR_BROWSER_REQUIRED``)."""
    missing = None
    if not Path(CHROMIUM).exists():
        missing = f"{CHROMIUM} missing (tools/ci-browser.sh installs Debian's chromium)"
    else:
        try:
            import playwright.async_api  # noqa: F401
        except ImportError:
            missing = "playwright missing (pip install '.[browser]')"
    if missing and os.environ.get("RAPTOR_BROWSER_REQUIRED"):
        pytest.fail(missing)
    if missing:
        pytest.skip(missing)


#: the ceiling the robot runs on: the 4 × 2 m outline with a hole in it, an obstacle and two
#: rods, all beyond the rows (y ≤ 0.9 m) so that the simulated body never meets them
CEILING = {"schema": "raptor.bed/1", "units": "m", "name": "browser-4x2",
           "outline": {"type": "Polygon", "coordinates": [
               [[0, 0], [4, 0], [4, 2], [0, 2], [0, 0]],
               [[3.5, 1.5], [3.8, 1.5], [3.8, 1.8], [3.5, 1.8], [3.5, 1.5]]]},
           "features": [
               {"type": "Feature", "properties": {"kind": "obstacle"}, "geometry": {
                   "type": "Polygon",
                   "coordinates": [[[1.8, 1.5], [2.2, 1.5], [2.2, 1.9], [1.8, 1.9], [1.8, 1.5]]]}},
               {"type": "Feature", "properties": {"kind": "rod", "radius_m": 0.005},
                "geometry": {"type": "Point", "coordinates": [1.0, 1.7]}},
               {"type": "Feature", "properties": {"kind": "rod", "radius_m": 0.005},
                "geometry": {"type": "Point", "coordinates": [3.0, 1.7]}}]}
#: page points (bed frame, m) and what the bed view must show there
HOLE_AT, OBSTACLE_AT, ROD_AT = (3.65, 1.65), (2.0, 1.7), (1.0, 1.7)


def _plan(bed) -> dict:
    """A bed plan for ``bed``: the planner's camera and mount with two rows of one cell that
    keep the body inside the bed (the paper zig-zag starts on the wall, where the simulated
    body would not fit)."""
    from raptor.footprint.service import plan_request

    doc = plan_request({"bed": {"length_m": BED[0], "width_m": BED[1]}, "model": "paper",
                        "pop": 12, "gens": 3, "seed": 1})
    doc.update(start={"x_m": 0.4, "y_m": 0.4, "yaw_rad": 0.0}, motions=[
        {"kind": "straight", "from_m": [0.4, 0.4], "to_m": [3.4, 0.4], "row": 0, "cell": 0},
        {"kind": "rotate", "at_m": [3.4, 0.4], "heading_rad": 1.5708, "cell": 0},
        {"kind": "straight", "from_m": [3.4, 0.4], "to_m": [3.4, 0.9], "row": None, "cell": 0},
        {"kind": "rotate", "at_m": [3.4, 0.9], "heading_rad": 3.1416, "cell": 0},
        {"kind": "straight", "from_m": [3.4, 0.9], "to_m": [0.4, 0.9], "row": 1, "cell": 0}])
    doc["bed"].update(name=bed.name, hash=bed.hash)
    doc["bed_file"] = bed.to_json()
    doc["cells"] = [{"index": 0, "polygon": [[0.2, 0.2], [3.6, 0.2], [3.6, 1.1], [0.2, 1.1],
                                             [0.2, 0.2]]}]
    return doc


#: the colour of the bed view's pixel at a bed point (the page's own transform, fitCanvas)
PIXEL_AT = """([x, y]) => {
  const c = document.getElementById('bed'), s = c.width / (4 + 0.3);
  const px = Math.round(0.15 * s + x * s), py = Math.round(c.height - 0.15 * s - y * s);
  return Array.from(c.getContext('2d').getImageData(px, py, 1, 1).data.slice(0, 3));
}"""


def _ctl(endpoint: str, *args: str, timeout_s: float = 3.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "raptor", "ctl", "--connect", endpoint,
                           "--timeout", str(timeout_s), "--robot", ROBOT, *args],
                          capture_output=True, text=True, timeout=timeout_s + 30, cwd=ROOT)


async def _until(cond, timeout_s: float, what: str, period_s: float = 0.1):
    async with asyncio.timeout(timeout_s):
        while not (value := await cond()):
            await asyncio.sleep(period_s)
    return value


async def test_console_page_follows_the_simulated_robot_and_its_estop_stops_it(tmp_path):
    _need_browser()
    from playwright.async_api import async_playwright

    from raptor.bed import load_bed
    from raptor.sim.config import dumps_toml, runtime_config
    from raptor.sim.procs import ProcessGroup, free_port
    from raptor.sim.world import SimWorld, WorldConfig

    bed_path = tmp_path / "ceiling.json"
    bed_path.write_text(json.dumps(CEILING))
    plan = _plan(load_bed(bed_path))
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(json.dumps(plan))
    s = plan["start"]
    world_cfg = WorldConfig(bed_length_m=BED[0], bed_width_m=BED[1], bed_file=str(bed_path),
                            start=(s["x_m"], s["y_m"], s["yaw_rad"]))
    world = SimWorld(world_cfg, tmp_path / "dev", tmp_path / "truth.jsonl")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = tmp_path / "raptor.toml"
    config.write_text(dumps_toml(runtime_config(world_cfg, world.device_paths,
                                                tmp_path / "state", robot_name=ROBOT,
                                                connect=(endpoint,))))
    await world.open()
    world_task = asyncio.create_task(world.run())
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    procs = ProcessGroup(tmp_path / "logs", env={"PYTHONPATH": str(ROOT)})
    try:
        procs.start("router", "router", "--listen", endpoint)
        procs.start("planner", "planner", "serve", "--connect", endpoint, "--workers", "1")
        procs.start("run", "run", "--config", str(config), "--speed", "1")
        port = free_port()
        console = procs.start("console", "console", "--connect", endpoint, "--port",
                              str(port), "--plan", str(plan_path), stdout_pipe=True)
        url = (await asyncio.to_thread(procs.wait_line, console, "console", 30.0))["console"]

        async def robot_answers() -> bool:
            procs.check_alive()
            return (await asyncio.to_thread(_ctl, endpoint, "status")).returncode == 0

        await _until(robot_answers, 60.0, "the runtime answering status", 0.3)
        upload = await asyncio.to_thread(_ctl, endpoint, "upload", str(plan_path))
        assert upload.returncode == 0, upload.stderr

        async with async_playwright() as pw:
            context = await pw.chromium.launch_persistent_context(
                str(tmp_path / "chromium-profile"), executable_path=CHROMIUM,
                args=CHROMIUM_ARGS, headless=True, bypass_csp=True,
                viewport={"width": 1280, "height": 900})
            try:
                page = context.pages[0] if context.pages else await context.new_page()
                await page.goto(url)
                await page.wait_for_function(
                    f"document.getElementById('presence').textContent === '{ROBOT} online'",
                    timeout=20_000)
                assert not await page.locator("body.lost").count()

                async def started() -> bool:
                    await page.wait_for_selector("button[data-verb=start]:not([disabled])",
                                                 timeout=30_000)
                    await page.evaluate("document.getElementById('reply').textContent = ''")
                    await page.click("button[data-verb=start]")
                    await page.wait_for_function(
                        "/start(: ok| refused)/.test(document.getElementById('reply')"
                        ".textContent)", timeout=10_000)
                    return "start: ok" in await page.text_content("#reply")

                await _until(started, 30.0, "start accepted (first pose)", 0.5)
                pose = "window.raptor.lastPose"
                await page.wait_for_function(f"{pose} !== null", timeout=10_000)
                first = await page.evaluate(pose)
                cov0 = await page.evaluate("window.raptor.coveredFraction")
                await page.wait_for_function(
                    f"Math.hypot({pose}.x_m - {first['x_m']}, {pose}.y_m - {first['y_m']})"
                    " > 0.15", timeout=30_000)
                await page.wait_for_function(
                    f"window.raptor.coveredFraction > {cov0 or 0} + 0.01", timeout=30_000)
                await asyncio.sleep(5.5)  # a full window of the page's rate meter
                rate = await page.evaluate("window.raptor.rate")
                poses = await page.evaluate("window.raptor.poses")
                cov1 = await page.evaluate("window.raptor.coveredFraction")
                shown = await page.text_content("#covered")
                assert shown.endswith("%") and float(shown[:-1]) > 0
                # the bed plan's ceiling: outline and hole, obstacle, rods, the cell being driven
                drawn = await page.evaluate("window.raptor.bed")
                assert drawn == {"name": "browser-4x2", "outline": 5, "holes": 1, "rods": 2,
                                 "openings": 0, "obstacles": 1, "keepouts": 0, "cells": 1,
                                 "currentCell": 0}, drawn
                hole = await page.evaluate(PIXEL_AT, list(HOLE_AT))
                obstacle = await page.evaluate(PIXEL_AT, list(OBSTACLE_AT))
                rod = await page.evaluate(PIXEL_AT, list(ROD_AT))
                assert hole == [201, 204, 209], hole   # no panel: the outside's grey
                assert obstacle[0] > obstacle[2] + 40 and max(obstacle) < 190, obstacle  # brown
                assert max(rod) < 60, rod              # a dark dot
                assert await page.text_content("#ceiling-name") == "browser-4x2"
                assert await page.locator(".ceiling-only").first.is_visible()
                await page.screenshot(path=str(ARTIFACTS / "console-e2e.png"))
                (ARTIFACTS / "console-e2e.json").write_text(json.dumps(
                    {"pose_rate_per_s": rate, "poses": poses, "covered_fraction": cov1,
                     "first_pose": first}, indent=1))
                print(f"\npage update rate {rate:.2f} pose/s ({poses} poses), "
                      f"covered {100 * cov1:.1f} %")
                assert 5.0 <= rate <= 15.0, rate  # the runtime publishes at 10 Hz
                assert any(abs(m.commanded_qpps) > 0 for sim in (world.front, world.back)
                           for m in sim.motors) or world.plant.omega_rad_s != 0 \
                    or world.plant.v_m_s != 0, "the robot was moving before the E-STOP"

                motors = [m for sim in (world.front, world.back) for m in sim.motors]
                loop = asyncio.get_running_loop()
                clicked = loop.time()
                await page.click("#estop")
                await _until(lambda: _async(all(m.commanded_qpps == 0 for m in motors)),
                             1.0, "zero speed commanded to the simulated RoboClaws", 0.002)
                cut_s = loop.time() - clicked
                await page.wait_for_function(
                    "document.getElementById('reply').textContent.includes('estop: ok')",
                    timeout=5_000)
                await _until(lambda: _async(all(abs(m.speed_qpps) < 1 for m in motors)),
                             3.0, "the simulated motors at rest")
                print(f"E-STOP click to zero speed on the simulated RoboClaws {cut_s * 1e3:.0f} ms")
                await page.wait_for_function(
                    "document.getElementById('state').textContent === 'estop'", timeout=5_000)
                figures = json.loads((ARTIFACTS / "console-e2e.json").read_text())
                figures["estop_click_to_zero_command_s"] = cut_s
                (ARTIFACTS / "console-e2e.json").write_text(json.dumps(figures, indent=1))
                await page.screenshot(path=str(ARTIFACTS / "console-e2e-estop.png"))
                await page.set_viewport_size({"width": 390, "height": 844})
                await page.screenshot(path=str(ARTIFACTS / "console-e2e-phone.png"),
                                      full_page=False)
                assert await page.locator("#estop").is_visible()

                await page.set_viewport_size({"width": 1280, "height": 900})
                await page.select_option("select[name=model]", "paper")
                await page.fill("input[name=pop]", "12")
                await page.fill("input[name=gens]", "4")
                await page.click("#plan-form button[type=submit]")
                await page.wait_for_function(
                    "document.querySelectorAll('#front circle').length >= 2", timeout=60_000)
                assert "designs on the front" in await page.text_content("#plan-status")
                other = page.locator("#front circle:not(.sel)").first
                index = await other.get_attribute("data-index")
                await other.click()
                await page.wait_for_function(
                    f"document.getElementById('design-info').textContent"
                    f".startsWith('design {index}:')", timeout=15_000)
                assert "predicted true coverage" in await page.text_content("#design-info")
                await page.click("#upload")
                # the planning panel plans the bounding rectangle; this robot's bed is the
                # ceiling, whose outline the paper zig-zag's start is too close to: the upload
                # goes to the robot and comes back refused, naming the bed
                await page.wait_for_function(
                    "document.getElementById('plan-status').textContent.includes('plan "
                    "refused')", timeout=10_000)
                assert "does not fit bed 'browser-4x2'" in await page.text_content(
                    "#plan-status")
                await page.locator("#plan-panel").screenshot(
                    path=str(ARTIFACTS / "console-e2e-planning.png"))

                procs.stop("console")
                await page.wait_for_function(
                    "document.body.classList.contains('lost')", timeout=5_000)
                assert "link lost since" in await page.text_content("#banner")
                console = procs.start("console", "console", "--connect", endpoint, "--port",
                                      str(port), "--plan", str(plan_path), stdout_pipe=True)
                await asyncio.to_thread(procs.wait_line, console, "console", 30.0)
                await page.wait_for_function(
                    "!document.body.classList.contains('lost') && "
                    f"document.getElementById('presence').textContent === '{ROBOT} online'",
                    timeout=20_000)
                assert await page.text_content("#state") == "estop"
            finally:
                await context.close()
    finally:
        procs.stop_all()
        world_task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await world_task
        for name in ("router", "planner", "run", "console"):
            log = tmp_path / "logs" / f"{name}.log"
            if log.exists():
                shutil.copy(log, ARTIFACTS / f"console-e2e-{name}.log")


async def _async(value):
    return value
