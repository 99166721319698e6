"""Zenoh link faults and security, with the real link processes.

The runtime's link connects (peer mode) to a ``raptor router`` process on a fixed loopback
port; operators are ``raptor ctl`` processes; the flood is :mod:`tools.faults.flood`. Zenoh runs
on wall time, so waits that concern the link are wall seconds (``ctx.speed`` × loop seconds).

* **laptop gone**: an operator's ``ctl watch`` (it holds an operator liveliness token) is
  killed mid-row and stays away; with the default policy ``continue`` the mission goes on
  (the loss is logged), and a laptop that comes back sees the robot again;
* **router restarted**: the router is killed mid-row and started again on the same port; the
  mission never notices, and operators reach the robot again through the new router;
* **flood**: 1000 queries/s (half malformed) during a row; the control loop keeps its rate,
  every malformed query gets an error reply, the mission completes;
* **security**: a router with user/password authentication and an access-control list, or
  with mutual TLS — clients without credentials, with a wrong password or a rogue certificate
  cannot reach the robot, a viewer can watch but not command, and the mission is untouched.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import statistics
import sys
from pathlib import Path
from typing import Any

from raptor.sim.procs import free_port
from tools.faults.bed import ROOT, Bed
from tools.faults.scenarios import Context, Scenario, _to_the_end, run_bed
from tools.faults.verdict import Result

ROBOT = "raptor-sim"


class Procs:
    """Helper processes of one scenario (router, operators, flood), always cleaned up.

    They stand for other machines — the laptop, a fleet router — so each starts in a session of
    its own: where the kernel groups CPU time by session (Linux's autogroup, on by default), a
    helper in the campaign's session would take its CPU from the share the runtime and the
    simulated world get; a 1000 queries/s flooder alone needs half a core."""

    def __init__(self, out: Path, speed: float) -> None:
        self.out = out
        self.speed = speed
        self.procs: dict[str, asyncio.subprocess.Process] = {}
        out.mkdir(parents=True, exist_ok=True)

    def wall(self, seconds: float) -> float:
        """Loop seconds that last ``seconds`` on the wall clock."""
        return seconds * self.speed

    async def start(self, name: str, *args: str, module: str = "raptor") -> Path:
        log = self.out / f"{name}.log"
        with log.open("w") as f:
            self.procs[name] = await asyncio.create_subprocess_exec(
                sys.executable, "-m", module, *args, cwd=str(ROOT), stdout=f, stderr=f,
                stdin=asyncio.subprocess.DEVNULL, start_new_session=True,
                env={**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"})
        return log

    async def wait_line(self, log: Path, text: str, wall_s: float) -> str:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.wall(wall_s)
        while loop.time() < deadline:
            for line in log.read_text(errors="replace").splitlines():
                if text in line:
                    return line
            await asyncio.sleep(self.wall(0.05))
        raise TimeoutError(f"{log.name}: no {text!r} within {wall_s} s")

    async def router(self, endpoint: str, config: Path | None = None, name: str = "router"
                     ) -> None:
        args = ["router", "--config", str(config)] if config else ["router", "--listen",
                                                                  endpoint]
        log = await self.start(name, *args)
        await self.wait_line(log, "listening on", 20.0)

    async def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        p = self.procs.pop(name)
        if p.returncode is None:
            p.send_signal(sig)
        await p.wait()

    async def ctl(self, endpoint: str | None, *args: str, config: Path | None = None,
                  timeout_s: float = 2.0) -> tuple[int, str, str]:
        where = ["--config", str(config)] if config else ["--connect", endpoint or ""]
        p = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "raptor", "ctl", *where, "--robot", ROBOT, "--timeout",
            str(timeout_s), *args, cwd=str(ROOT), stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE, stdin=asyncio.subprocess.DEVNULL,
            start_new_session=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
        out, err = await p.communicate()
        return p.returncode or 0, out.decode(errors="replace"), err.decode(errors="replace")

    async def close(self) -> None:
        for name in list(self.procs):
            with contextlib.suppress(ProcessLookupError):
                await self.kill(name, signal.SIGTERM if name.startswith("router") else
                                signal.SIGKILL)


async def _reach(procs: Procs, endpoint: str, wall_s: float, config: Path | None = None
                 ) -> float | None:
    """Wall seconds until a ``status`` query to the robot is answered (None: not within
    ``wall_s``). Asked from this process (a Zenoh client session per attempt, as ``raptor
    ctl`` opens one) so that polling does not start a Python process every few hundred ms
    next to the runtime it measures."""
    from raptor.link import codec
    from raptor.link.client import ask
    from raptor.link.config import Mode, ZenohSettings, load_tool_settings, open_session_async
    from raptor.link.errors import LinkError
    from raptor.link.keys import RobotKeys

    settings = (load_tool_settings(str(config), Mode.CLIENT)[0] if config else
                ZenohSettings(mode=Mode.CLIENT, connect=(endpoint,)))
    key = RobotKeys(ROBOT).cmd("status")
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    while loop.time() - t0 < procs.wall(wall_s):
        try:
            session = await open_session_async(settings)
        except LinkError:
            session = None
        if session is not None:
            try:
                await ask(session, key, codec.encode_request("status"), 1.0)
                return (loop.time() - t0) / procs.speed
            except LinkError:
                pass
            finally:
                session.close()
        await asyncio.sleep(procs.wall(0.3))
    return None


def _tick_stats(capture: Any, t0: float, t1: float, period_s: float) -> dict[str, Any]:
    """Control-loop figures between loop times t0 and t1 from the capture's /tick records."""
    ticks = [j.obj for j in capture.json if j.topic == "/tick" and t0 <= j.obj["nominal_s"] <= t1]
    if len(ticks) < 2:
        return {"ticks": len(ticks)}
    late = sorted(t["start_s"] - t["nominal_s"] for t in ticks)
    return {"ticks": len(ticks), "expected": round((t1 - t0) / period_s),
            "overruns": sum(bool(t["overrun"]) for t in ticks),
            "late_p50_ms": round(1000 * statistics.median(late), 2),
            "late_p99_ms": round(1000 * late[min(len(late) - 1, int(0.99 * len(late)))], 2)}


def _link(endpoint: str, **extra: Any) -> dict[str, Any]:
    return {"mode": "peer", "listen": [], "connect": [endpoint], **extra}


# ---- the laptop gone, the router restarted ---------------------------------------------------


def laptop_gone(policy: str) -> Any:
    async def fn(ctx: Context, res: Result) -> None:
        gone_s = 30.0
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        procs = Procs(ctx.dir(res) / "procs", ctx.speed)

        async def body(bed: Bed) -> None:
            watch = await procs.start("laptop", "ctl", "--connect", endpoint, "--robot", ROBOT,
                                      "--timeout", "20", "watch")
            await bed.wait_row(0, 0.3, 60.0)
            await procs.wait_line(watch, "", 5.0)
            await procs.kill("laptop")
            loop = asyncio.get_running_loop()
            t_gone = loop.time()
            if policy == "pause":
                await bed.wait_state("paused", procs.wall(5.0))
                res.check("reason", "operator link lost" in bed.status_text, bed.status_text)
                rest = res.metrics["safe_stop_s"] = await bed.wait_rest(loop.time())
                res.check("safe stop", rest <= 1.0, f"{rest} s")
            while loop.time() - t_gone < gone_s and bed.state not in ("done", "fault"):
                await asyncio.sleep(0.2)
            back = res.metrics["reach_after_s"] = await _reach(procs, endpoint, 10.0)
            res.check("laptop back", back is not None, "ctl status failed after the laptop "
                      "came back")
            if policy == "pause":
                code, _, err = await procs.ctl(endpoint, "resume")
                res.check("resume", code == 0, f"exit {code}: {err.strip()[-120:]}")
            await _to_the_end(bed, res)
            logs = bed.runtime.log_text()
            res.check("loss seen", "operator link lost" in logs,
                      "the runtime did not log the operator's link loss")

        try:
            await procs.router(endpoint)
            spec = ctx.spec(link=_link(endpoint, on_link_loss=policy))
            bed = await run_bed(ctx, res, spec, body)
        finally:
            await procs.close()
        m = res.metrics
        res.outcome = (f"{'paused, resumed by the operator, ' if policy == 'pause' else ''}"
                       f"{bed.end_state}")
        res.figure = (f"laptop away {gone_s:g} s; reachable again after "
                      f"{_fmt(m.get('reach_after_s'))} s")
    return fn


async def router_restart(ctx: Context, res: Result) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs = Procs(ctx.dir(res) / "procs", ctx.speed)

    async def body(bed: Bed) -> None:
        first = await _reach(procs, endpoint, 20.0)
        res.check("reachable", first is not None, "the robot never answered through the router")
        await bed.wait_row(0, 0.4, 60.0)
        await procs.kill("router")
        await asyncio.sleep(procs.wall(2.0))
        res.check("mission goes on", bed.state in ("row", "turning", "transition", "aligning",
                                                   "done"), bed.status_text)
        await procs.router(endpoint, name="router-2")
        again = res.metrics["reach_after_s"] = await _reach(procs, endpoint, 20.0)
        res.check("reachable again", again is not None,
                  "no ctl status through the restarted router within 20 s")
        await _to_the_end(bed, res)

    try:
        await procs.router(endpoint)
        bed = await run_bed(ctx, res, ctx.spec(link=_link(endpoint)), body)
    finally:
        await procs.close()
    res.outcome = bed.end_state
    res.figure = (f"router down 2 s; robot reachable {_fmt(res.metrics.get('reach_after_s'))} s "
                  "after it came back")


# ---- the flood -------------------------------------------------------------------------------


async def flood(ctx: Context, res: Result) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs = Procs(ctx.dir(res) / "procs", ctx.speed)
    duration_s = 8.0 if ctx.long else 4.0
    window: list[float] = []

    async def body(bed: Bed) -> None:
        first = await _reach(procs, endpoint, 20.0)
        res.check("reachable", first is not None, "the robot never answered")
        await bed.wait_row(0, 0.1, 60.0)
        loop = asyncio.get_running_loop()
        window.append(loop.time())
        log = await procs.start("flood", "--connect", endpoint, "--robot", ROBOT, "--rate",
                                "1000", "--duration", str(duration_s), module="tools.faults.flood")
        line = await procs.wait_line(log, '"sent"', duration_s + 30.0)
        window.append(window[0] + procs.wall(duration_s))
        summary = json.loads(line)
        res.metrics["flood"] = summary
        replies = summary["replies"]
        bad = sum(v for k, v in replies.items() if k != "ok")
        res.check("flood sent", summary["rate_hz"] >= 800, f"only {summary['rate_hz']}/s sent")
        res.check("malformed refused", bad > 0 and "internal" not in replies,
                  f"replies {replies}")
        res.check("state untouched", bed.state in ("row", "turning", "transition", "aligning",
                                                   "done"), bed.status_text)
        await _to_the_end(bed, res)

    try:
        await procs.router(endpoint)
        # what the flood costs the runtime, not what the host's other load does (cpu-hog's
        # question): the runtime at its unit's priority, in a session of its own
        bed = await run_bed(ctx, res, ctx.spec(link=_link(endpoint), unit_priority=True), body)
        res.metrics["priority"] = bed.priority
    finally:
        await procs.close()
    from tools.faults.verdict import load_capture

    capture, _ = load_capture(bed)
    if capture is not None and len(window) == 2:
        during = _tick_stats(capture, window[0], window[1], 0.02)
        # the same length of row before the flood, from the runtime's first tick at most
        first = min((j.obj["nominal_s"] for j in capture.json if j.topic == "/tick"),
                    default=window[0])
        before = _tick_stats(capture, max(first, 2 * window[0] - window[1]), window[0], 0.02)
        res.metrics.update(loop_during=during, loop_before=before)
        ok = (during.get("ticks", 0) >= 0.95 * during.get("expected", 1)
              and during.get("overruns", 0) <= max(5, 0.01 * during.get("ticks", 0)))
        res.check("loop rate", ok, f"during the flood: {during}")
    f = res.metrics.get("flood") or {}
    d = res.metrics.get("loop_during") or {}
    res.outcome = (f"{bed.end_state}; {f.get('sent', 0)} queries at {f.get('rate_hz', 0)}/s, "
                   f"{f.get('no_reply', '?')} unanswered")
    res.figure = (f"loop during flood: {d.get('ticks')}/{d.get('expected')} ticks, "
                  f"{d.get('overruns')} overruns, late p99 {d.get('late_p99_ms')} ms")


# ---- security --------------------------------------------------------------------------------


async def security_password(ctx: Context, res: Result) -> None:
    d = ctx.dir(res) / "pki"
    d.mkdir(parents=True, exist_ok=True)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    (d / "users").write_text("op:op-secret\nviewer:viewer-secret\nraptor-sim:robot-secret\n")
    for user, pw in (("op", "op-secret"), ("viewer", "viewer-secret"),
                     ("raptor-sim", "robot-secret"), ("wrong", "guess")):
        (d / f"{user}.pw").write_text(pw + "\n")
        os.chmod(d / f"{user}.pw", 0o600)
    (d / "router.toml").write_text(
        f'[link]\nlisten = ["{endpoint}"]\noperators = ["op"]\nviewers = ["viewer"]\n'
        f'robots = ["{ROBOT}"]\n[link.auth]\ndictionary_file = "users"\n')

    def client(name: str, user: str | None, pw: str | None) -> Path:
        p = d / f"{name}.toml"
        text = f'[link]\nconnect = ["{endpoint}"]\n'
        if user:
            text += f'[link.auth]\nuser = "{user}"\npassword_file = "{pw}.pw"\n'
        p.write_text(text)
        return p

    procs = Procs(ctx.dir(res) / "procs", ctx.speed)
    attempts = [("no credentials", client("anon", None, None), "estop", 3),
                ("wrong password", client("wrong", "op", "wrong"), "estop", 3),
                ("viewer commands", client("viewer", "viewer", "viewer"), "estop", 4),
                ("viewer pauses", client("viewer", "viewer", "viewer"), "pause", 4),
                ("viewer watches", client("viewer", "viewer", "viewer"), "status", 0),
                ("operator", client("op", "op", "op"), "status", 0)]
    await _security(ctx, res, procs, endpoint, d / "router.toml",
                    {"auth": {"user": ROBOT, "password_file": str(d / "raptor-sim.pw")}},
                    attempts)


async def security_tls(ctx: Context, res: Result) -> None:
    d = ctx.dir(res) / "pki"
    d.mkdir(parents=True, exist_ok=True)
    try:
        from tests.link.pki import make_ca, make_leaf
    except ImportError as exc:
        res.error = f"no certificate helpers: {exc}"
        return
    try:
        make_ca(d, "ca")
        make_ca(d, "rogue-ca")
        for cn in ("router", ROBOT, "op", "viewer"):
            make_leaf(d, "ca", cn)
        make_leaf(d, "rogue-ca", "intruder")
        make_leaf(d, "rogue-ca", "op-forged")
    except BaseException as exc:  # pytest.skip's exception when openssl is missing
        res.error = f"cannot make test certificates: {exc!r}"
        return
    endpoint = f"tls/127.0.0.1:{free_port()}"
    (d / "router.toml").write_text(
        f'[link]\nlisten = ["{endpoint}"]\noperators = ["op"]\nviewers = ["viewer"]\n'
        f'robots = ["{ROBOT}"]\n[link.tls]\nca_path = "ca.pem"\ncert_path = "router.pem"\n'
        'key_path = "router.key"\nmutual = true\n')

    def client(cn: str | None, ca: str = "ca.pem", plain: bool = False) -> Path:
        p = d / f"client-{cn}-{plain}.toml"
        ep = endpoint.replace("tls/", "tcp/") if plain else endpoint
        text = f'[link]\nconnect = ["{ep}"]\n[link.tls]\nca_path = "{ca}"\n'
        if cn:
            text += f'cert_path = "{cn}.pem"\nkey_path = "{cn}.key"\nmutual = true\n'
        p.write_text(text)
        return p

    procs = Procs(ctx.dir(res) / "procs", ctx.speed)
    attempts = [("no certificate", client(None), "estop", 3),
                ("rogue CA", client("intruder"), "estop", 3),
                ("forged operator name", client("op-forged"), "estop", 3),
                ("plain TCP", client("op", plain=True), "estop", 3),
                ("viewer commands", client("viewer"), "estop", 4),
                ("operator", client("op"), "status", 0)]
    robot_tls = {"tls": {"ca_path": str(d / "ca.pem"), "cert_path": str(d / f"{ROBOT}.pem"),
                         "key_path": str(d / f"{ROBOT}.key"), "mutual": True}}
    await _security(ctx, res, procs, endpoint, d / "router.toml", robot_tls, attempts)


async def _security(ctx: Context, res: Result, procs: Procs, endpoint: str, router_cfg: Path,
                    robot_link: dict[str, Any], attempts: list[tuple[str, Path, str, int]]
                    ) -> None:
    outcomes: list[str] = []

    async def body(bed: Bed) -> None:
        op = next(cfg for what, cfg, _, _ in attempts if what == "operator")
        first = await _reach(procs, endpoint, 20.0, config=op)
        res.check("operator reaches", first is not None, "the operator never reached the robot")
        await bed.wait_row(0, 0.2, 60.0)
        for what, cfg, verb, want in attempts:
            code, out, err = await procs.ctl(None, verb, config=cfg)
            outcomes.append(f"{what}: {verb} -> exit {code}")
            res.check(what, code == want, f"{verb}: exit {code} (want {want}): "
                      f"{(err or out).strip()[-120:]}")
        res.check("mission untouched", bed.state not in ("estop", "paused", "fault", "idle"),
                  bed.status_text)
        await _to_the_end(bed, res)

    try:
        await procs.router(endpoint, router_cfg)
        bed = await run_bed(ctx, res, ctx.spec(link=_link(endpoint, **robot_link)), body)
    finally:
        await procs.close()
    refused = sum(1 for o in outcomes if not o.split("exit ")[-1].startswith("0"))
    res.metrics["attempts"] = outcomes
    res.outcome = f"{bed.end_state}; {refused}/{len(outcomes)} attempts refused"
    res.figure = ", ".join(o.replace(" -> ", " ") for o in outcomes)[:160]


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.1f}"


SCENARIOS = [
    Scenario("link-laptop-gone", "6 link", "operator's laptop gone for 30 s mid-row (policy "
             "continue)", laptop_gone("continue")),
    Scenario("link-laptop-gone-pause", "6 link", "operator's laptop gone for 30 s mid-row "
             "(policy pause)", laptop_gone("pause"), short=False),
    Scenario("link-router-restart", "6 link", "Zenoh router killed mid-row, restarted 2 s "
             "later", router_restart),
    Scenario("link-flood", "6 link", "1000 commands/s (half malformed) during a row", flood),
    Scenario("security-password", "9 security", "unauthenticated, wrong-password and "
             "read-only clients command", security_password),
    Scenario("security-tls", "9 security", "mutual TLS: no certificate, a rogue CA, plain TCP, "
             "a viewer command", security_tls),
]
