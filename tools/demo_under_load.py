"""`raptor demo` watched and under load, as a user would run it (issue 17 §1).

For each of ``--runs`` runs: ``raptor demo --out OUT/run-K [DEMO OPTIONS]``; as soon as it prints
its router, ``raptor console --connect ROUTER --plan OUT/run-K/plan.json`` and a page of it open
in headless Chromium (Playwright driving ``/usr/bin/chromium``, as the browser test does); all
the while ``--busy`` processes ``yes > /dev/null`` run beside them. Then it reports, per run and
in one line, the figure the docs quote: runs done of runs, the executed run's true coverage,
the wall time (planning included), the speed the lockstep clock reached, and how many poses
the page received. A run that does not end ``done`` is shown with the demo's own reason and
advice (``report.json``). Everything a run printed is in ``OUT/run-K.log``, the page as it
was last seen with its robot online in ``OUT/run-K.png``; the figures in ``OUT/summary.json``.

    python -m tools.demo_under_load --runs 10                      # the README's figure
    python -m tools.demo_under_load --runs 1 -- --bed 2x2 --gens 3  # a quick look

The first Ctrl-C stops the run under way and every process started here (exit 130).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import signal
import statistics
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

CHROMIUM = os.environ.get("RAPTOR_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
ROBOT = "raptor-sim"
STOP_GRACE_S = 5.0
#: how often the page is photographed while its robot is online (the last one is kept)
SHOT_PERIOD_S = 10.0


@dataclass(frozen=True)
class RunResult:
    run: int
    exit_code: int
    mission_state: str
    reason: str
    true_coverage_pct: float | None
    wall_s: float
    achieved_speed: float | None
    page_poses: int
    page_saw_robot: bool
    page_error: str
    advice: tuple[str, ...]

    @property
    def done(self) -> bool:
        return self.exit_code == 0 and self.mission_state == "done"


async def _stop(proc: asyncio.subprocess.Process, sig: signal.Signals) -> None:
    """``sig`` to the process's group, SIGKILL after :data:`STOP_GRACE_S`."""
    if proc.returncode is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, sig)
    try:
        await asyncio.wait_for(proc.wait(), STOP_GRACE_S)
    except TimeoutError:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        await proc.wait()


async def _raptor(*argv: str, log: Any) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable, "-m", "raptor", *argv, stdout=asyncio.subprocess.PIPE, stderr=log,
        start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})


async def one_run(k: int, out: Path, demo_args: list[str], browser: Any) -> RunResult:
    run_dir = out / f"run-{k}"
    t0 = time.monotonic()
    endpoint: asyncio.Future[str] = asyncio.get_running_loop().create_future()
    page_state: dict[str, Any] = {"poses": 0, "saw": False, "error": ""}
    with open(out / f"run-{k}.log", "w") as log, open(out / f"run-{k}-console.log", "w") as clog:
        demo = await _raptor("demo", "--out", str(run_dir), *demo_args, log=log)
        console: asyncio.subprocess.Process | None = None
        page = None

        async def read_demo() -> None:
            assert demo.stdout is not None
            async for raw in demo.stdout:
                line = raw.decode(errors="replace")
                log.write(line)
                log.flush()
                if "router on " in line and not endpoint.done():
                    endpoint.set_result(line.split("router on ", 1)[1].split()[0])
            await demo.wait()

        async def watch_it() -> None:
            try:
                await follow_on_page()
            except Exception as exc:  # the run goes on unwatched; the result says so
                page_state["error"] = repr(exc)

        async def follow_on_page() -> None:
            nonlocal console, page
            ep = await endpoint
            console = await _raptor("console", "--connect", ep, "--port", "0", "--plan",
                                    str(run_dir / "plan.json"), log=clog)
            assert console.stdout is not None
            url = ""
            while not url:
                raw = await asyncio.wait_for(console.stdout.readline(), 60.0)
                if not raw:
                    raise RuntimeError(f"raptor console ended; see {clog.name}")
                if raw.startswith(b"console "):
                    url = raw.decode().split()[1]
            page = await browser.new_page()
            await page.goto(url)
            shot_at = 0.0
            while True:   # what the page shows, until the demo ends (this task is cancelled)
                with contextlib.suppress(Exception):
                    page_state["poses"] = await page.evaluate("window.raptor.poses")
                    online = await page.text_content("#presence") == f"{ROBOT} online"
                    page_state["saw"] = page_state["saw"] or online
                    if online and time.monotonic() - shot_at > SHOT_PERIOD_S:
                        await page.screenshot(path=str(out / f"run-{k}.png"))
                        shot_at = time.monotonic()
                await asyncio.sleep(2.0)

        try:
            async with asyncio.TaskGroup() as tg:
                watcher = tg.create_task(watch_it())
                await tg.create_task(read_demo())
                watcher.cancel()
        finally:
            if page is not None:
                with contextlib.suppress(Exception):
                    await page.close()
            if console is not None:
                await _stop(console, signal.SIGINT)
            await _stop(demo, signal.SIGINT)
    wall_s = time.monotonic() - t0
    report: dict[str, Any] = {}
    with contextlib.suppress(OSError, ValueError):
        report = json.loads((run_dir / "report.json").read_text())
    bed = report.get("ceiling_bed") or {}
    cov = (bed.get("visible_coverage_executed") if bed.get("target_is_rectangle") is False
           else report.get("true_coverage_fraction"))   # a ceiling's target, not its rectangle
    return RunResult(k, demo.returncode if demo.returncode is not None else -1,
                     str(report.get("mission_state", "no report")),
                     str(report.get("mission_reason") or ""),
                     None if cov is None else 100 * cov, wall_s, report.get("achieved_speed"),
                     int(page_state["poses"]), bool(page_state["saw"]), page_state["error"],
                     tuple(report.get("advice") or ()))


def figure_line(results: list[RunResult], busy: int) -> str:
    done = [r for r in results if r.done]
    covs = [r.true_coverage_pct for r in done if r.true_coverage_pct is not None]
    cov = (f"true coverage {min(covs):.2f}–{max(covs):.2f} % (median "
           f"{statistics.median(covs):.2f} %)" if covs else "no coverage")
    walls = ", ".join(f"{r.wall_s:.0f}" for r in results)
    speeds = ", ".join("-" if r.achieved_speed is None else f"{r.achieved_speed:.2f}"
                       for r in results)
    return (f"{len(done)} of {len(results)} runs done with the console and a headless Chromium "
            f"page attached and {busy} × `yes > /dev/null` beside them; {cov}; wall time each "
            f"(planning included) {walls} s; speed reached ×{speeds}")


def _table(results: list[RunResult]) -> str:
    lines = ["run  exit  mission  coverage %  wall s  speed  page poses  reason / advice"]
    for r in results:
        cov = "-" if r.true_coverage_pct is None else f"{r.true_coverage_pct:.2f}"
        speed = "-" if r.achieved_speed is None else f"x{r.achieved_speed:.2f}"
        why = "" if r.done else f"{r.reason}; {' / '.join(r.advice) or 'see the log'}"
        if r.page_error or not r.page_saw_robot:
            why += f" [page: {r.page_error or 'never showed the robot online'}]"
        lines.append(f"{r.run:>3}  {r.exit_code:>4}  {r.mission_state:<7}  {cov:>10}  "
                     f"{r.wall_s:>6.0f}  {speed:>5}  {r.page_poses:>10}  {why}")
    return "\n".join(lines)


async def main(args: argparse.Namespace, demo_args: list[str]) -> int:
    from playwright.async_api import async_playwright

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    busy = [await asyncio.create_subprocess_exec("yes", stdout=asyncio.subprocess.DEVNULL,
                                                 start_new_session=True)
            for _ in range(args.busy)]
    results: list[RunResult] = []
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    load0 = os.getloadavg()[0]
    try:
        async with async_playwright() as pw:
            browser = await pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                                               headless=True)
            context = await browser.new_context(bypass_csp=True)
            try:
                for k in range(1, args.runs + 1):
                    r = await one_run(k, out, demo_args, context)
                    results.append(r)
                    print(f"run {k}: {r.mission_state}, exit {r.exit_code}, "
                          f"{'-' if r.true_coverage_pct is None else f'{r.true_coverage_pct:.2f}'}"
                          f" %, {r.wall_s:.0f} s, page {r.page_poses} poses"
                          + ("" if r.done else f" — {r.reason}; {' / '.join(r.advice)}"),
                          flush=True)
            finally:
                await context.close()
                await browser.close()
    finally:
        for p in busy:
            await _stop(p, signal.SIGTERM)
    line = figure_line(results, args.busy)
    print(_table(results))
    print(f"{line} (`python -m tools.demo_under_load --runs {args.runs}"
          f"{' -- ' + ' '.join(demo_args) if demo_args else ''}`, {started}, load average "
          f"{load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end)")
    (out / "summary.json").write_text(json.dumps(
        {"started": started, "runs": args.runs, "busy": args.busy, "demo_args": demo_args,
         "figure": line, "results": [asdict(r) for r in results]}, indent=2))
    return 0 if all(r.done for r in results) and len(results) == args.runs else 1


def run(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    demo_args: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, demo_args = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(prog="python -m tools.demo_under_load",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=10, help="demo runs, one after the other")
    p.add_argument("--busy", type=int, default=2, help="`yes > /dev/null` processes beside")
    p.add_argument("--out", default="out/demo-load", help="folder of the runs and the summary")
    args = p.parse_args(argv)
    if not 1 <= args.runs <= 100:
        p.error(f"--runs: must be in [1, 100], got {args.runs}")
    if not 0 <= args.busy <= 16:
        p.error(f"--busy: must be in [0, 16], got {args.busy}")
    if not Path(CHROMIUM).exists():
        print(f"demo_under_load: error: {CHROMIUM} missing (RAPTOR_CHROMIUM names another)",
              file=sys.stderr)
        return 2
    try:
        import playwright.async_api  # noqa: F401
    except ImportError:
        print("demo_under_load: error: playwright missing (pip install '.[browser]')",
              file=sys.stderr)
        return 2
    from raptor.interrupt import Interrupted, run_interruptible

    try:
        return run_interruptible(main(args, demo_args))
    except Interrupted as exc:
        print(f"demo_under_load: interrupted ({exc.signal_name}); runs so far in {args.out}/",
              file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(run())
