"""Regenerate the replay fixtures in ``tests/captures/`` (see its README).

Each fixture is a real recording: the simulated world (:class:`raptor.sim.world.SimWorld`: two
RoboClaw twins and a hedgehog twin on ptys over one plant) runs in this process on the scaled
clock, and ``raptor run --speed K`` — the real runtime, as its own process, recording its
capture as on the robot — drives a plan made by ``raptor plan`` from ``--start`` until the
mission ends; then it is stopped with SIGTERM. Faults are injected in the world (beacon outages,
outliers and garbage; a RoboClaw unplugged and plugged back in mid-mission). The capture is
repacked into one MCAP file with large zstd chunks (the robot writes a small chunk every 0.25 s
to be crash-safe; a fixture needs no crash safety and compresses ~3× better in big chunks), and
a sidecar ``<name>.json`` keeps what the simulator knew: the ground truth's final pose and path
length, the mission's journal, the injected faults.

    python -m tools.make_capture_fixtures            # every fixture
    python -m tools.make_capture_fixtures --only mission-2x2 --speed 4

A recording depends on the machine's timing (it is a real-time run), so a regenerated fixture is
not byte-identical to the committed one, but it replays byte-exactly through the runtime that
recorded it. Regenerate after any change of the runtime that changes what it sends.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import itertools
import json
import math
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "captures"
#: a quick true-coverage plan (the paper's plans start with the body outside the bed)
PLAN_ARGS = ("--model", "true", "--pop", "24", "--gens", "10", "--seed", "1")


@dataclass(frozen=True)
class Fixture:
    """One recorded mission: the bed, the world's faults and when to unplug a controller."""

    name: str
    what: str
    bed: str = "2x2"
    #: drive the first ``rows`` rows of the plan (None: all of it)
    rows: int | None = 2
    hedgehog: dict[str, Any] = field(default_factory=dict)
    #: (controller, loop seconds after the mission started, seconds unplugged)
    unplug: tuple[str, float, float] | None = None
    #: beacon outages (loop seconds after the mission started, duration, silent): scheduled
    #: from the mission's start, not the world's, so they fall on a row whatever the start-up
    outages: tuple[tuple[float, float, bool], ...] = ()
    imu_rate_hz: float = 100.0
    #: the hedgehog streams its raw IMU only, not also the fused one (the runtime reads the raw
    #: gyro; the fused stream would be a fifth of a capture, and the fixtures must stay small)
    fused_imu: bool = False
    #: keep the robot running (at rest) after the mission until the capture is this long
    min_duration_s: float = 0.0
    seed: int = 7


#: zstd level of the repacked fixture (the recorder uses the library's default, 3)
ZSTD_LEVEL = 19

FIXTURES = {f.name: f for f in (
    Fixture("mission-2x2", "the first two rows of a 2x2 m true-coverage plan (row, turns, "
            "transition, row) driven to the end, no fault"),
    Fixture("beacon-faults", "the same two rows with two beacon outages during the first row "
            "(1 s silent, then 1.5 s of 'no fix' frames: shorter than the 2 s beacon timeout, so "
            "the robot drives on odometry and gyro), 5 % outliers and 2 garbage bursts a second",
            hedgehog={"outlier_rate": 0.05, "garbage_rate_hz": 2.0},
            outages=((4.5, 1.0, True), (6.5, 1.5, False))),
    Fixture("roboclaw-replug", "the first row of the same plan; the front RoboClaw is "
            "unplugged for 1 s during the row and plugged back in", rows=1,
            unplug=("front", 5.0, 1.0)),
)}


def make_plan(bed: str, rows: int | None, path: Path) -> dict[str, Any]:
    """``raptor plan``'s plan for the bed, cut after its row ``rows - 1`` (a short mission)."""
    subprocess.run([sys.executable, "-m", "raptor", "plan", "--bed", bed, *PLAN_ARGS,
                    "--out", str(path)], check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    doc = json.loads(path.read_text())
    doc.pop("front", None)
    if rows is not None and rows < doc["zigzag"]["n_rows"]:
        motions = doc["motions"]
        last = max(i for i, m in enumerate(motions) if m.get("row") == rows - 1)
        doc["motions"] = motions[: last + 1]
        doc["zigzag"]["n_rows"] = rows
        doc["objectives"]["path_length_m"] = sum(
            math.dist(m["from_m"], m["to_m"]) for m in doc["motions"] if m["kind"] == "straight")
        doc["note"] = f"the first {rows} rows of the plan"
        path.write_text(json.dumps(doc, indent=1))
    return doc


def world_config(fx: Fixture, plan: dict[str, Any]):
    from raptor.sim.world import HedgehogConfig, WorldConfig

    length_m, width_m = (float(v) for v in fx.bed.split("x"))
    s = plan["start"]
    return WorldConfig(bed_length_m=length_m, bed_width_m=width_m,
                       start=(s["x_m"], s["y_m"], math.remainder(s["yaw_rad"], math.tau)),
                       hedgehog=HedgehogConfig(imu_rate_hz=fx.imu_rate_hz, **fx.hedgehog),
                       seed=fx.seed)


def _journal(state_dir: Path) -> dict[str, Any] | None:
    try:
        return json.loads((state_dir / "journal.json").read_text())
    except (OSError, ValueError):
        return None


async def record(fx: Fixture, work: Path, speed: float, timeout_s: float) -> dict[str, Any]:
    """Run the world and ``raptor run`` until the mission ends; return what the world knew."""
    from drivers.marvelmind.sim import Outage
    from raptor.sim.config import dumps_toml, runtime_config
    from raptor.sim.world import SimWorld

    plan = make_plan(fx.bed, fx.rows, work / "plan.json")
    cfg = world_config(fx, plan)
    world = SimWorld(cfg, work / "dev", work / "truth.jsonl")
    world.hedgehog.fused_imu = fx.fused_imu
    await world.open()
    state_dir = work / "state"
    doc = runtime_config(cfg, world.device_paths, state_dir, link_enabled=False,
                         capture_dir=work / "captures", speed=speed)
    (work / "raptor.toml").write_text(dumps_toml(doc))
    loop = asyncio.get_running_loop()
    events: list[dict[str, Any]] = []
    final: dict[str, Any] | None = None

    async def drive() -> None:
        nonlocal final
        run = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "raptor", "run", "--config", str(work / "raptor.toml"),
            "--plan", str(work / "plan.json"), "--start", "--speed", str(speed),
            "--log-level", "warning", cwd=ROOT, stderr=(work / "run.log").open("w"))
        run_started_s = loop.time()
        started_s: float | None = None
        unplugged = False
        deadline = time.monotonic() + timeout_s
        try:
            while time.monotonic() < deadline:
                await asyncio.sleep(0.05 * speed)
                if run.returncode is not None:
                    raise RuntimeError(f"raptor run exited early ({run.returncode}): "
                                       f"{(work / 'run.log').read_text()[-2000:]}")
                j = _journal(state_dir)
                if j is None:
                    continue
                if started_s is None and j["state"] != "idle":
                    started_s = loop.time()
                    since = started_s - served_s  # the hedgehog's outages count from serve()
                    world.hedgehog.dropout = tuple(Outage(since + a, d, silent)
                                                   for a, d, silent in fx.outages)
                    events.extend({"outage_start_s": started_s + a, "duration_s": d,
                                   "silent": silent} for a, d, silent in fx.outages)
                if (fx.unplug and not unplugged and started_s is not None
                        and loop.time() >= started_s + fx.unplug[1]):
                    unplugged = True
                    sim = world.front if fx.unplug[0] == "front" else world.back
                    events.append({"unplug": fx.unplug[0], "t_s": loop.time(),
                                   "duration_s": fx.unplug[2]})
                    await sim.unplug(fx.unplug[2])
                    events.append({"replug": fx.unplug[0], "t_s": loop.time()})
                if j["state"] in ("done", "fault", "estop"):
                    final = j
                    # a few ticks at rest after the end
                    await asyncio.sleep(max(0.2 * speed, fx.min_duration_s
                                            - (loop.time() - run_started_s)))
                    break
        finally:
            if run.returncode is None:
                run.send_signal(signal.SIGTERM)
            code = await run.wait()
        if code != 0:
            raise RuntimeError(f"raptor run exited {code}: "
                               f"{(work / 'run.log').read_text()[-2000:]}")

    async with asyncio.TaskGroup() as tg:
        served_s = loop.time()
        served = tg.create_task(world.run())
        try:
            await drive()
        finally:
            served.cancel()
    from raptor.capture.reader import read_capture

    cap = read_capture(work / "captures")
    t0 = cap.start_ns / 1e9
    transitions = [[round(j.t_s - t0, 3), j.obj["state"], j.obj["reason"]] for j in cap.json
                   if j.topic == "/mission/state"]
    truth = [json.loads(line) for line in (work / "truth.jsonl").read_text().splitlines()]
    path_m = sum(math.dist((a["x_m"], a["y_m"]), (b["x_m"], b["y_m"]))
                 for a, b in itertools.pairwise(truth))
    last = truth[-1]
    return {
        "name": fx.name, "what": fx.what, "bed": fx.bed, "speed": speed,
        "plan": {"n_rows": plan["zigzag"]["n_rows"], "start": plan["start"],
                 "path_m": plan["objectives"]["path_length_m"]},
        "journal": final,
        "transitions": transitions,
        "truth": {"final_pose": [last["x_m"], last["y_m"], last["yaw_rad"]],
                  "path_m": path_m, "collisions": last["collisions"],
                  "track": [[round(r["t_s"] - t0, 2), r["x_m"], r["y_m"], r["yaw_rad"]]
                            for r in truth[::25]]},
        "hedgehog_imu": {"rate_hz": fx.imu_rate_hz, "fused": fx.fused_imu},
        "faults": {"hedgehog": dict(fx.hedgehog), "events": events},
        "sim_stats": {"front": dataclasses.asdict(world.front.stats),
                      "back": dataclasses.asdict(world.back.stats)},
    }


def repack(src_dir: Path, dst: Path) -> None:
    """Copy a capture (the files of a run) into one MCAP file with large zstd chunks at
    ``ZSTD_LEVEL`` and a chunk index only (message indexes would cost 16 bytes a message)."""
    from unittest import mock

    import mcap.writer
    import zstandard
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, IndexType, Writer

    from raptor.capture import format as fmt

    class _Zstd:  # the mcap writer calls zstandard.compress() and has no level option
        @staticmethod
        def compress(data: bytes) -> bytes:
            return zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(data)

    files = sorted(src_dir.glob(f"*{fmt.FILE_SUFFIX}"))
    if len(files) != 1:
        raise RuntimeError(f"expected one capture file in {src_dir}, got {len(files)}")
    with (files[0].open("rb") as f, dst.open("wb") as out,
          mock.patch.object(mcap.writer, "zstandard", _Zstd)):
        reader = make_reader(f)
        header = reader.get_header()
        writer = Writer(out, compression=CompressionType.ZSTD, chunk_size=64 << 20,
                        index_types=IndexType.CHUNK)
        writer.start(profile=header.profile, library=header.library)
        for m in reader.iter_metadata():
            writer.add_metadata(m.name, m.metadata)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if channel.id not in channels:
                if schema.id not in schemas:
                    schemas[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                                schema.data)
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id],
                    channel.metadata)
            writer.add_message(channels[channel.id], msg.log_time, msg.data, msg.publish_time,
                               msg.sequence)
        writer.finish()


def _as_meant(fx: Fixture, facts: dict[str, Any]) -> str | None:
    """Why a recording does not show what the fixture is for (a loaded machine can starve the
    runtime into a loop-overrun fault), else None."""
    j = facts["journal"]
    if j is None or j["state"] != "done":
        return f"mission ended {j and j['state']!r}: {facts['transitions'][-1:]}"
    if fx.unplug and not any("unplug" in e for e in facts["faults"]["events"]):
        return "the mission ended before the unplug"
    if facts["truth"]["collisions"]:
        return f"the body hit a wall {facts['truth']['collisions']} times"
    return None


def make(fx: Fixture, speed: float, timeout_s: float, attempts: int = 5) -> Path:
    from raptor import clock

    for attempt in range(1, attempts + 1):
        with tempfile.TemporaryDirectory(prefix=f"raptor-fixture-{fx.name}-") as tmp:
            work = Path(tmp)
            facts = clock.run(record(fx, work, speed, timeout_s),
                              clock.ClockSpec.from_speed(speed))
            why = _as_meant(fx, facts)
            if why is None:
                return _store(fx, work, facts)
            print(f"{fx.name}: attempt {attempt}: {why}; recording again", flush=True)
    raise RuntimeError(f"{fx.name}: no recording as meant in {attempts} attempts")


def _store(fx: Fixture, work: Path, facts: dict[str, Any]) -> Path:
    dst = OUT / f"{fx.name}.mcap"
    repack(work / "captures", dst)
    facts["capture_bytes"] = dst.stat().st_size
    (OUT / f"{fx.name}.json").write_text(json.dumps(facts, indent=2) + "\n")
    return dst


#: the real hedgehog's bytes (MIT; see the README next to it), kept by the Marvelmind tests
HEDGEHOG_BIN = ROOT / "tests" / "drivers" / "marvelmind" / "data" / "hedgehog-2016-stationary.bin"
HEDGEHOG = "hedgehog-2016-stationary"


def make_hedgehog() -> Path:
    """The real hedgehog capture as a fixture: ``raptor capture import --marvelmind``."""
    dst = OUT / f"{HEDGEHOG}.mcap"
    subprocess.run([sys.executable, "-m", "raptor", "capture", "import", "--marvelmind",
                    str(HEDGEHOG_BIN), "-o", str(dst), "--rate-hz", "16"], check=True, cwd=ROOT,
                   stdout=subprocess.DEVNULL)
    return dst


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", action="append", choices=sorted([*FIXTURES, HEDGEHOG]),
                   help="fixture name (repeatable; default: all)")
    p.add_argument("--speed", type=float, default=2.0, help="clock speed factor (default 2)")
    p.add_argument("--timeout", type=float, default=120.0, help="wall seconds per mission")
    args = p.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    for name in args.only or [HEDGEHOG, *sorted(FIXTURES)]:
        t0 = time.monotonic()
        dst = make_hedgehog() if name == HEDGEHOG else make(FIXTURES[name], args.speed,
                                                             args.timeout)
        print(f"{dst.relative_to(ROOT)}: {dst.stat().st_size / 1e3:.0f} kB "
              f"in {time.monotonic() - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
