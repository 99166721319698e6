"""Bad input everywhere: every parser and command path fed random and mutated input.

Plain seeded random (reproducible: a failing case prints its target, seed and index), two
kinds of input per target: random bytes, and *mutations of valid input* (bytes flipped,
inserted, deleted, truncated, spliced) — random bytes alone rarely get past a CRC, mutations of
valid frames reach the decoders behind it. Each target names the exceptions its contract
allows (the "clear error"); anything else is a crash, and a case running longer than
:data:`HANG_S` is a hang (an interval timer interrupts it).

Targets: the RoboClaw reply decoder, the Marvelmind stream parser, the capture reader, the link
codec (command payloads) and the runtime's command handler, runtime configs, simulator configs
and plans (as documents and as TOML/JSON text); then the user's view: ``raptor run``,
``raptor config check``, ``raptor sim`` and ``raptor capture info`` on broken files must exit
with a one-line error (code 2 / non-zero), never a traceback.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tools.faults.verdict import Result

HANG_S = 2.0
ROOT = Path(__file__).resolve().parents[2]


class Hang(Exception):
    pass


@contextlib.contextmanager
def hang_guard(seconds: float) -> Iterator[None]:
    def fire(_sig, _frame):
        raise Hang(f"no result within {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def mutate(rng: random.Random, data: bytes, pool: list[bytes]) -> bytes:
    """1–4 random edits of ``data`` (flip, insert, delete, truncate, duplicate, splice)."""
    b = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(7)
        i = rng.randrange(len(b) + 1)
        if op == 0 and b:
            b[min(i, len(b) - 1)] ^= 1 << rng.randrange(8)
        elif op == 1 and b:
            b[min(i, len(b) - 1)] = rng.randrange(256)
        elif op == 2:
            b[i:i] = rng.randbytes(rng.randint(1, 16))
        elif op == 3:
            del b[i:i + rng.randint(1, 16)]
        elif op == 4:
            del b[i:]
        elif op == 5 and b:
            j = rng.randrange(len(b))
            b[i:i] = b[j:j + rng.randint(1, 32)]
        else:
            other = rng.choice(pool)
            b = b[:i] + other[rng.randrange(len(other) + 1):]
    return bytes(b)


def random_json(rng: random.Random, depth: int = 0) -> Any:
    """A random JSON-able value, weighted to the nasty ones (NaN, huge, nested, wrong types)."""
    k = rng.randrange(12 if depth < 3 else 8)
    if k == 0:
        return None
    if k == 1:
        return rng.random() < 0.5
    if k == 2:
        return rng.choice([0, -1, 1, 2**31, -2**63, 10**30, 7])
    if k == 3:
        return rng.choice([0.0, -0.0, 1e308, -1e-308, math.nan, math.inf, -math.inf,
                           rng.uniform(-10, 10)])
    if k in (4, 5):
        return rng.choice(["", "x" * rng.randint(1, 300), "\x00", "é", "row", "0x80",
                           "/dev/null", "tcp/127.0.0.1:1", "left", "peer"])
    if k in (6, 7):
        return rng.uniform(-5, 5)
    if k in (8, 9):
        return [random_json(rng, depth + 1) for _ in range(rng.randint(0, 4))]
    return {rng.choice(["x_m", "y_m", "yaw_rad", "plan", "plan_id", "reason", "resume",
                        "k", "", "schema"]): random_json(rng, depth + 1)
            for _ in range(rng.randint(0, 4))}


def mutate_doc(rng: random.Random, doc: Any, n: int | None = None) -> Any:
    """A deep copy of a JSON/TOML document with 1–3 random changes at random paths: a key
    removed, a value replaced by a random one, an unknown key added, a table flattened."""
    doc = copy.deepcopy(doc)
    for _ in range(n or rng.randint(1, 3)):
        node, parent, key = doc, None, None
        for _depth in range(rng.randint(0, 4)):
            if isinstance(node, dict) and node:
                parent, key = node, rng.choice(list(node))
            elif isinstance(node, list) and node:
                parent, key = node, rng.randrange(len(node))
            else:
                break
            node = parent[key]
        op = rng.randrange(4)
        if parent is None:
            if isinstance(doc, dict):
                doc[f"unknown_{rng.randrange(99)}"] = random_json(rng)
            continue
        if op == 0:
            del parent[key]
        elif op == 1 or op == 3:
            parent[key] = random_json(rng)
        elif isinstance(parent, dict):
            parent[f"typo_{rng.randrange(99)}"] = random_json(rng)
    return doc


@dataclass
class FuzzOutcome:
    cases: int = 0
    clear_errors: int = 0
    crashes: list[str] = field(default_factory=list)
    hangs: list[str] = field(default_factory=list)
    wall_s: float = 0.0


def fuzz(name: str, n: int, seed: int, case: Callable[[random.Random], Any],
         allowed: tuple[type[BaseException], ...],
         check: Callable[[BaseException], str] | None = None) -> FuzzOutcome:
    """Run ``case`` ``n`` times with per-case seeds; ``check(exc)`` may find an allowed error
    still unclear (returns why)."""
    out = FuzzOutcome()
    t0 = time.perf_counter()
    guard_every = 64  # the interval timer is re-armed per block of cases, not per case
    i = 0
    while i < n:
        block = min(guard_every, n - i)
        try:
            with hang_guard(HANG_S * block):
                for j in range(i, i + block):
                    rng = random.Random(f"{seed}:{name}:{j}")
                    try:
                        case(rng)
                    except allowed as exc:
                        out.clear_errors += 1
                        why = check(exc) if check else ""
                        if why and len(out.crashes) < 5:
                            out.crashes.append(f"case {j}: unclear error: {why}")
                    except Hang:
                        raise
                    except Exception as exc:
                        if len(out.crashes) < 5:
                            out.crashes.append(f"case {j}: {type(exc).__name__}: {exc}"[:300])
                        if len(out.crashes) >= 5:
                            out.cases = j + 1
                            out.wall_s = time.perf_counter() - t0
                            return out
        except Hang as exc:
            out.hangs.append(f"cases {i}..{i + block - 1}: {exc}")
        i += block
        out.cases = i
    out.wall_s = time.perf_counter() - t0
    return out


# ---- the targets -----------------------------------------------------------------------------


def roboclaw_case() -> tuple[Callable[[random.Random], Any], tuple]:
    from drivers.roboclaw.codec import COMMANDS, Kind, encode_firmware, encode_reply_data
    from drivers.roboclaw.errors import RoboclawError
    from drivers.roboclaw.parser import ReplyDecoder

    cmds = sorted(COMMANDS)
    reads = [c for c in cmds if COMMANDS[c].kind is not Kind.WRITE]

    def valid(rng: random.Random, cmd: int) -> bytes:
        spec = COMMANDS[cmd]
        if spec.kind is Kind.WRITE:
            return b"\xff"
        if spec.variable:
            return encode_firmware(0x80, "USB Roboclaw 2x7a v4.2.8\n")
        return encode_reply_data(0x80, cmd, rng.randbytes(spec.reply.size))

    def case(rng: random.Random) -> None:
        cmd = rng.choice(reads if rng.random() < 0.8 else cmds)
        good = valid(rng, cmd)
        data = (rng.randbytes(rng.randint(0, 64)) if rng.random() < 0.3
                else mutate(rng, good, [good]) if rng.random() < 0.8 else good)
        dec = ReplyDecoder(0x80, cmd, status_form=rng.choice([4, 2, None]))
        pos = 0
        while pos < len(data) and not dec.done:
            step = rng.randint(1, 8)
            dec.feed(data[pos:pos + step])
            pos += step
        if not dec.done:
            dec.on_silence()

    return case, (RoboclawError,)


def marvelmind_case() -> tuple[Callable[[random.Random], Any], tuple]:
    from drivers.marvelmind.codec import SPECS, encode_frame
    from drivers.marvelmind.parser import MarvelmindParser

    specs = list(SPECS.values())

    def frame(rng: random.Random) -> bytes:
        s = rng.choice(specs)
        n = rng.choice(sorted(s.lengths))
        return encode_frame(s.packet_type, s.code, rng.randbytes(n))

    def case(rng: random.Random) -> None:
        stream = b"".join(frame(rng) for _ in range(rng.randint(1, 6)))
        if rng.random() < 0.2:
            stream = rng.randbytes(rng.randint(0, 600))
        elif rng.random() < 0.9:
            stream = mutate(rng, stream, [stream])
        parser = MarvelmindParser()
        pos = 0
        while pos < len(stream):
            step = rng.randint(1, 300)
            parser.feed(stream[pos:pos + step])
            pos += step
            if parser.pending_bytes >= 262:
                raise AssertionError(f"parser holds {parser.pending_bytes} bytes")

    return case, ()


def sample_capture(directory: Path) -> bytes:
    """A small real capture: the recorder's own output with every record kind."""
    from drivers.transport import TapEvent
    from raptor.capture.recorder import Recorder, RecorderConfig

    rec = Recorder(RecorderConfig(directory=directory, prefix="fuzz"),
                   runtime_config={"robot": {"name": "fuzz"}})
    rec.start(0.0)
    for i in range(40):
        t = i * 0.02
        rec.on_tx("roboclaw_front", bytes([0x80, 78, i]), t)
        rec.on_rx("roboclaw_front", bytes(range(i % 9 + 1)), t + 0.001)
        rec.on_rx("hedgehog", b"\xff\x47\x11\x00" + bytes(8), t + 0.002)
        rec.log_json("/tick", {"n": i, "nominal_s": t}, t)
        if i % 10 == 0:
            rec.log_json("/pose", {"x_m": 0.1 * i, "y_m": 0.2, "yaw_rad": 0.0}, t)
    rec.on_event("roboclaw_front", TapEvent.ERROR, "fuzz", 0.5)
    rec.close()
    files = sorted(directory.glob("*.mcap"))
    return files[0].read_bytes()


def capture_case(workdir: Path) -> tuple[Callable[[random.Random], Any], tuple]:
    from raptor.capture.reader import CaptureError, read_capture

    good = sample_capture(workdir / "sample")
    path = workdir / "case.mcap"

    def case(rng: random.Random) -> None:
        r = rng.random()
        if r < 0.1:
            data = rng.randbytes(rng.randint(0, 400))
        elif r < 0.3:
            data = good[: rng.randrange(len(good) + 1)]
        else:
            data = mutate(rng, good, [good])
        path.write_bytes(data)
        cap = read_capture(path)
        assert isinstance(cap.problems, list)

    return case, (CaptureError,)


def link_codec_case() -> tuple[Callable[[random.Random], Any], tuple]:
    from raptor.link import codec
    from raptor.link.errors import CodecError
    from raptor.runtime.api import VERBS

    valid = [codec.encode_request("set-pose", {"x_m": 1.0, "y_m": 0.5, "yaw_rad": 0.1}),
             codec.encode_request("pause", {"reason": "lunch"}),
             codec.encode_request("start", {"plan_id": "abc", "resume": True}),
             codec.encode_request("status")]

    def case(rng: random.Random) -> None:
        verb = rng.choice([*VERBS, "nope", ""])
        r = rng.random()
        if r < 0.3:
            data = rng.randbytes(rng.randint(0, 80))
        elif r < 0.6:
            data = mutate(rng, rng.choice(valid), valid)
        else:
            data = json.dumps(random_json(rng)).encode()
        codec.decode_request(verb, data)

    return case, (CodecError,)


def command_case(runtime: Any, plan_doc: dict) -> tuple[Callable[[random.Random], Any], tuple]:
    from raptor.runtime.api import VERBS, CommandError
    from raptor.runtime.commands import dispatch

    def case(rng: random.Random) -> None:
        verb = rng.choice([*VERBS, "nope"])
        r = rng.random()
        if r < 0.4:
            args = random_json(rng)
        elif r < 0.7:
            args = mutate_doc(rng, {"plan": plan_doc, "resume": True})
        else:
            args = mutate_doc(rng, {"x_m": 1.0, "y_m": 0.5, "yaw_rad": 0.0})
        reply = dispatch(runtime.core, verb, args, 0.0, runtime.status_dict)
        if not isinstance(reply, dict) or "state" not in reply:
            raise AssertionError(f"{verb}: reply {reply!r:.80}")
        json.dumps(reply, allow_nan=False)

    return case, (CommandError,)


def _key_named(exc: BaseException) -> str:
    key = getattr(exc, "key", None)
    return "" if key else f"no key named: {exc}"


def config_case(doc: dict, workdir: Path) -> tuple[Callable[[random.Random], Any], tuple]:
    from raptor.config import parse_config
    from raptor.errors import ConfigError

    def case(rng: random.Random) -> None:
        parse_config(mutate_doc(rng, doc), "fuzz.toml")

    return case, (ConfigError,)


def config_text_case(text: str, workdir: Path) -> tuple[Callable[[random.Random], Any], tuple]:
    from raptor.config import load_config
    from raptor.errors import ConfigError

    path = workdir / "fuzz.toml"
    raw = text.encode()

    def case(rng: random.Random) -> None:
        path.write_bytes(mutate(rng, raw, [raw]))
        load_config(path)

    return case, (ConfigError,)


def sim_config_case(doc: dict, workdir: Path) -> tuple[Callable[[random.Random], Any], tuple]:
    from raptor.errors import ConfigError
    from raptor.sim.config import dumps_toml, load_world_config, parse_world_config

    raw = dumps_toml(doc).encode()
    path = workdir / "sim.toml"

    def case(rng: random.Random) -> None:
        if rng.random() < 0.7:
            parse_world_config(mutate_doc(rng, doc), "sim.toml")
        else:
            path.write_bytes(mutate(rng, raw, [raw]))
            load_world_config(path)

    return case, (ConfigError,)


def plan_case(plan_doc: dict, workdir: Path) -> tuple[Callable[[random.Random], Any], tuple]:
    """Plan documents and plan files; what the robot drives (start, motions) must come out
    finite — metadata is carried along as it came."""
    from raptor.errors import PlanError
    from raptor.plan import check_fits_bed, load_plan, plan_from_json

    text = json.dumps(plan_doc).encode()
    path = workdir / "plan.json"

    def case(rng: random.Random) -> None:
        if rng.random() < 0.7:
            plan = plan_from_json(mutate_doc(rng, plan_doc, rng.randint(1, 4)))
        else:
            path.write_bytes(mutate(rng, text, [text]))
            plan = load_plan(path)
        check_fits_bed(plan, 2.0, 2.0, 0.05)
        drive = plan.to_json()
        json.dumps({k: drive[k] for k in ("bed", "start", "motions")}, allow_nan=False)

    return case, (PlanError,)


# ---- the scenario ----------------------------------------------------------------------------


def _fixtures(workdir: Path) -> dict[str, Any]:
    import tomllib

    from raptor.config import parse_config
    from raptor.runtime.app import Runtime
    from raptor.sim.config import dumps_toml, runtime_config
    from raptor.sim.world import WorldConfig
    from tools.faults.bed import zigzag_plan

    dev = workdir / "dev"
    dev.mkdir(parents=True, exist_ok=True)
    paths = {n: str(dev / n) for n in ("roboclaw-front", "roboclaw-back", "hedgehog")}
    for p in paths.values():
        Path(p).touch()
    world = WorldConfig(bed_length_m=2.0, bed_width_m=2.0, start=(0.3, 0.3, 0.0))
    doc = runtime_config(world, paths, workdir / "state", link_enabled=False)
    text = dumps_toml(doc)
    doc = tomllib.loads(text)
    cfg = parse_config(doc, "fuzz.toml")
    runtime = Runtime(cfg, journal_fsync=False)
    runtime._build_devices()  # as when the link starts: devices exist, none is open yet
    sim_doc = {"world": {"bed_length_m": 2.0, "bed_width_m": 2.0, "start": [0.3, 0.3, 0.0],
                         "seed": 1},
               "body": {"track_m": 0.3}, "battery": {"initial_soc": 0.9},
               "hedgehog": {"outages": [[5.0, 2.0]], "outlier_rate": 0.05,
                            "position_code": 17},
               "faults": {"roboclaw_front": {"corrupt_rate": 0.001, "delay_s": 0.03}}}
    return {"doc": doc, "text": text, "runtime": runtime,
            "plan": zigzag_plan(2.0, 2.0, 4), "sim": sim_doc}


def targets(n: int, workdir: Path) -> list[tuple[str, int, Callable, tuple, Any]]:
    fx = _fixtures(workdir)
    return [
        ("RoboClaw reply decoder", n, *roboclaw_case(), None),
        ("Marvelmind stream parser", n, *marvelmind_case(), None),
        ("capture reader", n, *capture_case(workdir), None),
        ("link codec (command payloads)", n, *link_codec_case(), None),
        ("runtime command handler", n, *command_case(fx["runtime"], fx["plan"]), None),
        ("runtime config (documents)", n, *config_case(fx["doc"], workdir), _key_named),
        ("runtime config (TOML text)", n, *config_text_case(fx["text"], workdir),
         _key_named),
        ("simulator config", n, *sim_config_case(fx["sim"], workdir), _key_named),
        ("plans", n, *plan_case(fx["plan"], workdir), None),
    ]


def fuzz_scenario(long_n: int, short_n: int):
    async def fn(ctx, res: Result) -> None:
        n = long_n if ctx.long else short_n
        total = crashes = hangs = 0
        per: dict[str, Any] = {}
        with tempfile.TemporaryDirectory(prefix="raptor-fuzz-", dir=_tmp_dir()) as tmp:
            for name, count, case, allowed, check in targets(n, Path(tmp)):
                out = fuzz(name, count, 1, case, allowed, check)
                total += out.cases
                crashes += len(out.crashes)
                hangs += len(out.hangs)
                per[name] = {"cases": out.cases, "clear_errors": out.clear_errors,
                             "wall_s": round(out.wall_s, 1)}
                res.check(name, not out.crashes and not out.hangs,
                          "; ".join(out.crashes[:2] + out.hangs[:1]))
        res.metrics["targets"] = per
        res.outcome = (f"{len(per)} targets, {total} cases: {crashes} crashes, {hangs} hangs")
        res.figure = (f"{min(v['cases'] for v in per.values())} cases per target, "
                      f"{sum(v['wall_s'] for v in per.values()):.0f} s")
    return fn


def _tmp_dir() -> str | None:
    shm = Path("/dev/shm")
    return str(shm) if shm.is_dir() else None


# ---- broken files through the command line ---------------------------------------------------


def _cli(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "raptor", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout_s)


def broken_files_scenario():
    async def fn(ctx, res: Result) -> None:
        import tomllib

        with tempfile.TemporaryDirectory(prefix="raptor-broken-") as tmp:
            d = Path(tmp)
            fx = _fixtures(d)
            good = copy.deepcopy(fx["doc"])
            for dev, path in zip(good["devices"].values(), ("/dev/null", "/dev/zero",
                                                            "/dev/full"), strict=True):
                dev["path"] = path  # distinct character devices that exist everywhere
            cases: list[tuple[str, list[str], str]] = []

            def config(name: str, mutate_fn: Callable[[dict], Any] | None = None,
                       text: str | None = None) -> str:
                p = d / f"{name}.toml"
                if text is None:
                    doc = copy.deepcopy(good)
                    mutate_fn(doc)  # type: ignore[misc]
                    from raptor.sim.config import dumps_toml
                    text = dumps_toml(doc)
                p.write_text(text)
                return str(p)

            cases += [
                ("missing key", ["run", "--config", config(
                    "missing", lambda c: c["geometry"].pop("wheel_diameter_m"))],
                 "geometry.wheel_diameter_m"),
                ("wrong type", ["run", "--config", config(
                    "type", lambda c: c["control"].__setitem__("rate_hz", "fast"))],
                 "control.rate_hz"),
                ("unknown key", ["run", "--config", config(
                    "unknown", lambda c: c["limits"].__setitem__("max_sped_m_s", 1.0))],
                 "limits.max_sped_m_s"),
                ("missing device", ["run", "--config", config(
                    "device", lambda c: c["devices"]["hedgehog"].__setitem__(
                        "path", "/dev/raptor/nope"))], "devices.hedgehog.path"),
                ("not TOML", ["config", "check", config("toml", text="[robot\nname = 1")],
                 "toml"),
                ("binary file", ["config", "check", "--no-devices",
                                 config("bin", text="\x00\x01\xff garbage")], "toml"),
            ]
            ok_config = config("ok", lambda c: None)
            plan_bad = d / "plan-bad.json"
            bad_plan = copy.deepcopy(fx["plan"])
            bad_plan["motions"][0]["to_m"] = [9.0, 0.3]
            plan_bad.write_text(json.dumps(bad_plan))
            plan_torn = d / "plan-torn.json"
            plan_torn.write_text(json.dumps(fx["plan"])[:100])
            cases += [("plan outside the bed", ["run", "--config", ok_config, "--plan",
                                                str(plan_bad)], "outside"),
                      ("torn plan", ["run", "--config", ok_config, "--plan", str(plan_torn)],
                       "json")]
            cap_dir = d / "cap"
            good_cap = sample_capture(cap_dir)
            torn = d / "torn.mcap"
            torn.write_bytes(good_cap[: len(good_cap) // 2])
            junk = d / "junk.mcap"
            junk.write_bytes(b"\x00" * 100)
            cases += [("torn capture", ["capture", "info", str(torn)], ""),
                      ("not a capture", ["capture", "info", str(junk)], "mcap")]
            sim_bad = d / "sim.toml"
            sim_bad.write_text("[hedgehog]\noutages = [[1, -2]]\n")
            cases += [("broken sim config", ["sim", "--config", str(sim_bad), "--out",
                                             str(d / "simout")], "hedgehog.outages")]
            del tomllib
            results = []
            for what, argv, must_name in cases:
                p = _cli(*argv)
                err = p.stderr.strip()
                lines = err.splitlines()
                clean = "Traceback" not in p.stderr
                if what == "torn capture":
                    ok = clean and p.returncode == 0 and "problem" in (p.stdout + err).lower()
                else:
                    ok = (clean and p.returncode == 2 and len(lines) == 1
                          and must_name.lower() in err.lower())
                results.append((what, p.returncode, lines[-1] if lines else ""))
                res.check(what, ok, f"exit {p.returncode}, stderr {err[-200:]!r}")
        res.metrics["cases"] = [{"case": w, "exit": c, "stderr": e} for w, c, e in results]
        n_ok = sum(c.ok for c in res.checks)
        res.outcome = f"{n_ok}/{len(res.checks)} broken files give a one-line error"
        res.figure = "exit 2, one line naming the key/file; torn capture read with problems"
    return fn


def _scenarios():
    from tools.faults.scenarios import Scenario

    return [
        Scenario("fuzz", "8 bad input", "random and mutated bytes/documents into every parser "
                 "and command path", fuzz_scenario(100_000, 2_000)),
        Scenario("broken-files", "8 bad input", "broken configs, plans, captures and sim "
                 "configs on the command line", broken_files_scenario()),
    ]


SCENARIOS = _scenarios()
