"""The simulated world on a real ceiling: walls on the outline, rods and obstacles the body
collides with (named, never passed through), openings the robot falls into, beacon shadows."""

import asyncio
import json
import math

import pytest
from shapely.geometry import Point, Polygon, box, mapping

from drivers.marvelmind.sim import HedgehogSim, TruePose
from drivers.transport import PtyDevice
from raptor.bed import Bed, bed_from_json
from raptor.sim.plant import BodyConfig, SkidSteerPlant
from raptor.sim.world import HedgehogConfig, SimWorld, WorldConfig

EXACT = BodyConfig(turn_slip=0.0, rolling_slip=0.0, slip_noise=0.0)
DT_S = 0.01


def _bed(outline: Polygon, *features: tuple[str, object, dict]) -> Bed:
    """A ``raptor.bed/1`` document of these shapes, through the real validation."""
    doc = {"schema": "raptor.bed/1", "name": "test", "outline": mapping(outline),
           "features": [{"type": "Feature", "geometry": mapping(geom),
                         "properties": {"kind": kind, **extra}}
                        for kind, geom, extra in features]}
    return bed_from_json(json.loads(json.dumps(doc)), "test")


def _rod(x: float, y: float, r: float = 0.01) -> tuple[str, object, dict]:
    return ("rod", Point(x, y), {"radius_m": r})


def _drive(plant: SkidSteerPlant, left: float, right: float, seconds: float) -> list[bool]:
    return [plant.step(DT_S, (left, right, left, right)) for _ in range(round(seconds / DT_S))]


def _overlap_m2(plant: SkidSteerPlant, geom) -> float:
    return Polygon(plant.corners(plant.x_m, plant.y_m, plant.yaw_rad)).intersection(geom).area


def test_the_outline_is_a_wall_even_where_it_turns_a_corner():
    l_shape = Polygon([(0, 0), (4, 0), (4, 2), (2, 2), (2, 4), (0, 4)])
    plant = SkidSteerPlant(_bed(l_shape), (3.0, 1.0, math.pi / 2), body=EXACT)
    moved = _drive(plant, 0.3, 0.3, 4.0)
    assert not all(moved) and plant.collisions == 1
    assert plant.last_hit is not None and plant.last_hit.kind == "wall"
    assert plant.last_hit.feature is None
    assert plant.y_m + 0.39 / 2 <= 2.0 + 1e-9
    assert Polygon(l_shape.exterior).covers(
        Polygon(plant.corners(plant.x_m, plant.y_m, plant.yaw_rad)))


def test_a_rod_stops_the_body_and_is_named():
    bed = _bed(box(0, 0, 4, 2), _rod(3.0, 0.3), _rod(2.0, 1.05, 0.02))
    plant = SkidSteerPlant(bed, (1.0, 1.0, 0.0), body=EXACT)
    disc = Point(2.0, 1.05).buffer(0.02)
    for _ in range(300):
        plant.step(DT_S, (0.3, 0.3, 0.3, 0.3))
        assert _overlap_m2(plant, disc) < 1e-9
    assert plant.collisions == 1
    assert (plant.last_hit.feature, plant.last_hit.kind) == (1, "rod")
    assert 2.0 - 0.02 - 0.195 - 0.01 < plant.x_m <= 2.0 - 0.02 - 0.195


def test_the_body_slides_along_an_obstacle_it_meets_at_an_angle():
    duct = box(2.0, 0.0, 2.5, 3.0)
    bed = _bed(box(0, 0, 6, 4), ("obstacle", duct, {}))
    yaw = math.radians(30)
    plant = SkidSteerPlant(bed, (1.0, 1.0, yaw), body=EXACT)
    _drive(plant, 0.2, 0.2, 5.0)
    y_at_contact = plant.y_m
    assert plant.collisions == 1 and plant.last_hit.feature == 0
    assert plant.last_hit.kind == "obstacle"
    _drive(plant, 0.2, 0.2, 2.0)
    assert plant.y_m > y_at_contact + 0.1
    assert _overlap_m2(plant, duct) < 1e-9
    assert plant.in_contact


def test_a_wheel_over_a_hatch_is_a_fall_that_stops_the_body():
    bed = _bed(box(0, 0, 4, 2), ("hatch", box(2.0, 0.5, 2.6, 1.1), {}))
    plant = SkidSteerPlant(bed, (1.0, 0.7, 0.0), body=EXACT)
    moved = _drive(plant, 0.2, 0.2, 6.0)
    fall = plant.fall
    assert fall is not None and (fall.feature, fall.kind) == (0, "hatch")
    assert fall.wheel in ("front-left", "front-right")
    assert fall.x_m == pytest.approx(2.0, abs=0.01)
    assert plant.collisions == 0
    stopped_at = (plant.x_m, plant.y_m)
    assert not any(moved[-10:])
    _drive(plant, 0.2, 0.2, 1.0)
    assert (plant.x_m, plant.y_m) == stopped_at
    assert [type(e.what).__name__ for e in plant.events] == ["Fall"]


def test_a_hole_in_the_outline_is_an_opening_and_a_small_one_between_the_wheels_is_not():
    outline = Polygon(box(0, 0, 6, 2).exterior.coords,
                      [box(4.0, 0.2, 5.0, 1.8).exterior.coords])
    small = ("void", box(2.0, 0.97, 2.06, 1.03), {})
    plant = SkidSteerPlant(_bed(outline, small), (1.5, 1.0, 0.0), body=EXACT)
    _drive(plant, 0.4, 0.4, 7.0)
    assert plant.fall is not None and plant.fall.feature is None
    assert plant.fall.kind == "void"
    assert plant.fall.x_m == pytest.approx(4.0, abs=0.01)


def test_keepouts_are_not_physical():
    bed = _bed(box(0, 0, 4, 2), ("keepout", box(1.8, 0.0, 2.2, 2.0), {}))
    plant = SkidSteerPlant(bed, (1.0, 1.0, 0.0), body=EXACT)
    assert all(_drive(plant, 0.3, 0.3, 5.0))
    assert plant.x_m > 2.4


def test_a_start_pose_in_a_rod_or_over_a_hatch_is_refused():
    bed = _bed(box(0, 0, 4, 2), _rod(1.0, 1.0), ("hatch", box(2.5, 0.5, 3.1, 1.1), {}))
    with pytest.raises(ValueError, match=r"feature 0 \(rod\)"):
        SkidSteerPlant(bed, (1.05, 1.0, 0.0))
    with pytest.raises(ValueError, match=r"feature 1 \(hatch\)"):
        SkidSteerPlant(bed, (2.8, 0.8, 0.0))


async def test_the_world_logs_the_fall_to_the_truth_log_and_stops(tmp_path):
    bed = _bed(box(0, 0, 4, 2), ("hatch", box(1.5, 0.5, 2.1, 1.1), {}))
    world = SimWorld(WorldConfig(start=(1.0, 0.8, 0.0), body=EXACT), tmp_path / "dev",
                     tmp_path / "truth.jsonl", bed=bed)
    for sim in (world.front, world.back):
        sim.motors[0].command_speed(2000)
        sim.motors[1].command_speed(-2000)
    async with asyncio.timeout(10):
        await world.run()
    lines = [json.loads(x) for x in (tmp_path / "truth.jsonl").read_text().splitlines()]
    assert lines[-1]["falls"] == 1 and lines[0]["falls"] == 0
    events = [e for line in lines for e in line.get("events", [])]
    assert [e["event"] for e in events] == ["fall"]
    assert (events[0]["feature"], events[0]["kind"]) == (0, "hatch")
    assert events[0]["wheel"] in ("front-left", "front-right")
    assert world.fall_event == events[0]
    assert lines[-1]["energy_j"] > 0 and lines[-1]["battery_v"] < 12.6


def test_a_collision_is_an_event_in_the_truth_log(tmp_path):
    bed = _bed(box(0, 0, 4, 2), _rod(1.5, 1.0))
    world = SimWorld(WorldConfig(start=(1.0, 1.0, 0.0), body=EXACT, truth_period_s=0.0),
                     tmp_path / "dev", tmp_path / "truth.jsonl", bed=bed)
    world._truth_file = (tmp_path / "truth.jsonl").open("w")
    for sim in (world.front, world.back):
        sim.motors[0].command_speed(3000)
        sim.motors[1].command_speed(-3000)
    for i in range(300):
        world.step(0.005)
        world._write_truth(i * 0.005)
    world._truth_file.close()
    lines = [json.loads(x) for x in (tmp_path / "truth.jsonl").read_text().splitlines()]
    events = [e for line in lines for e in line.get("events", [])]
    assert [(e["event"], e["feature"], e["kind"]) for e in events] == [("collision", 0, "rod")]
    assert lines[-1]["collisions"] == 1 and lines[-1]["contact"]
    assert all(m.load > 0 for m in world.front.motors)


def test_the_world_knows_where_the_ceiling_shadows_the_beacon(tmp_path):
    tray = ("obstacle", box(2.0, 0.0, 2.2, 2.0), {"beacon_shadow": True})
    duct = ("keepout", box(3.0, 0.0, 4.0, 0.5), {"beacon_shadow": True})
    world = SimWorld(WorldConfig(start=(1.0, 1.0, 0.0)), tmp_path / "dev",
                     bed=_bed(box(0, 0, 4, 2), tray, duct))
    assert world._shadowed(TruePose(2.1, 1.0))
    assert world._shadowed(TruePose(3.5, 0.2))
    assert not world._shadowed(TruePose(1.0, 1.0))


@pytest.mark.parametrize("rate", [0.8, 0.3])
async def test_under_a_shadow_the_hedgehog_drops_that_fraction_of_fixes(tmp_path, rate):
    device = PtyDevice("hedgehog", link=tmp_path / "hedgehog")
    await device.open()
    frames = []
    sim = HedgehogSim(device, position_rate_hz=100.0, imu_rate_hz=0.0, seed=4,
                      pose_source=lambda t: TruePose(2.0 if int(t * 4) % 2 else 0.5, 1.0),
                      shadowed=lambda p: p.x_m > 1.0, shadow_drop_rate=rate,
                      on_fix=lambda _t, truth, frame: frames.append((truth.x_m > 1.0, frame)))
    task = asyncio.create_task(sim.serve())
    await asyncio.sleep(4.0)
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    await device.close()
    under = [f for shadowed, f in frames if shadowed]
    clear = [f for shadowed, f in frames if not shadowed]
    assert len(under) > 100 and len(clear) > 100
    lost = sum(not f.position_valid for f in under) / len(under)
    assert lost == pytest.approx(rate, abs=0.1)
    assert all(f.position_valid for f in clear)
    assert sim.stats["shadowed_fixes"] == sum(not f.position_valid for f in under)


def test_the_hedgehog_shadow_rate_is_a_sim_config_key():
    from raptor.sim.config import parse_world_config

    cfg = parse_world_config({"hedgehog": {"shadow_drop_rate": 0.5}})
    assert cfg.hedgehog == HedgehogConfig(shadow_drop_rate=0.5)


def test_the_demo_report_reads_falls_and_events_beside_collisions(tmp_path):
    from raptor.sim.report import truth_collisions, truth_events, truth_falls

    bed = _bed(box(0, 0, 4, 2), _rod(1.5, 1.1), ("hatch", box(0.3, 0.7, 0.85, 1.3), {}))
    world = SimWorld(WorldConfig(start=(1.0, 1.0, 0.0), body=EXACT), tmp_path / "dev",
                     tmp_path / "truth.jsonl", bed=bed)
    world._truth_file = (tmp_path / "truth.jsonl").open("w")
    for sim in (world.front, world.back):
        sim.motors[0].command_speed(3000)
        sim.motors[1].command_speed(-3000)
    for i in range(400):
        world.step(0.005)
        world._write_truth(i * 0.005)
    for sim in (world.front, world.back):
        sim.motors[0].command_speed(-2000)
        sim.motors[1].command_speed(2000)
    for i in range(400, 2000):
        if world.fallen:
            break
        world.step(0.005)
        world._write_truth(i * 0.005)
    world._truth_file.close()
    truth = tmp_path / "truth.jsonl"
    assert truth_collisions(truth) == 1 and truth_falls(truth) == 1
    assert [(e["event"], e["kind"]) for e in truth_events(truth)] == [("collision", "rod"),
                                                                       ("fall", "hatch")]


async def test_a_client_reads_turn_currents_duty_and_the_sagging_voltage(tmp_path):
    """Through the real client on the world's ptys: turning in place draws far more motor
    current than driving straight, the duty follows the wheel speed, the voltage sags."""
    from drivers.roboclaw.client import RoboclawClient
    from drivers.transport import SerialTransport

    world = SimWorld(WorldConfig(start=(2.0, 1.0, 0.0)), tmp_path / "dev")
    await world.open()
    qpps = round(0.15 / (math.pi * 0.065) * 1920)

    async def drive():
        clients = [RoboclawClient(SerialTransport(world.device_paths[n], 38400))
                   for n in ("roboclaw-front", "roboclaw-back")]
        for c in clients:
            await c.open()
        readings = {}
        for name, left, right in (("straight", qpps, qpps), ("turn", -qpps, qpps)):
            for c in clients:
                await c.set_speeds(left, -right)
            await asyncio.sleep(1.0)
            readings[name] = (await clients[0].read_currents(), await clients[0].read_pwms(),
                              await clients[0].read_main_battery_v())
        for c in clients:
            await c.stop()
            await c.close()
        return readings

    async with asyncio.TaskGroup() as tg:
        wt = tg.create_task(world.run())
        readings = await drive()
        wt.cancel()
    (s_cur, s_pwm, s_v), (t_cur, t_pwm, t_v) = readings["straight"], readings["turn"]
    assert min(abs(t_cur.m1_a), abs(t_cur.m2_a)) > 5 * max(abs(s_cur.m1_a), abs(s_cur.m2_a))
    assert t_cur.m1_a * t_pwm.m1_fraction > 0 and t_cur.m2_a * t_pwm.m2_fraction > 0
    assert s_cur.m1_a * s_pwm.m1_fraction > 0 and s_cur.m2_a * s_pwm.m2_fraction > 0
    assert s_pwm.m1_fraction == pytest.approx(qpps / 44000, rel=0.1)
    assert t_pwm.m1_fraction == pytest.approx(-qpps / 44000, rel=0.1)
    assert 12.0 < t_v <= s_v <= 12.6


@pytest.mark.parametrize("name", ["b2-duct-8x6", "b3-l-shape", "b4-office-20x12"])
def test_the_fast_checks_agree_with_brute_force_geometry(name):
    """Random poses, each judged by the ceiling's cached and analytic checks and by plain
    shapely on the true shapes (rods as exact circles: distance to the body < radius); falls
    on the poses the walls allow."""
    import numpy as np

    from raptor.bed import FeatureKind, load_bed
    from raptor.sim.ceiling import Ceiling

    bed = load_bed(name)
    ceiling = Ceiling(bed, BodyConfig().shape)
    rods = bed.of_kind(FeatureKind.ROD)
    obstacles = bed.of_kind(FeatureKind.OBSTACLE)
    outline = Polygon(bed.outline.exterior)
    rng = np.random.default_rng(7)
    x0, y0, x1, y1 = bed.bounds
    centres = [(f.footprint.centroid.x, f.footprint.centroid.y) for f in bed.features]
    hits = falls = 0
    for k in range(1000):
        if k % 2:
            cx, cy = centres[rng.integers(len(centres))]
            x, y = cx + rng.uniform(-0.35, 0.35), cy + rng.uniform(-0.35, 0.35)
        else:
            x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        yaw = rng.uniform(-math.pi, math.pi)
        body = Polygon(ceiling.body.corners(x, y, yaw))
        if not outline.contains(Point(x, y)):
            continue
        expect_hit = (not outline.covers(body)
                      or any(body.distance(f.geometry) < f.radius_m - 1e-12 for f in rods)
                      or any(body.intersection(f.footprint).area > 1e-12 for f in obstacles))
        assert (ceiling.hit(x, y, yaw) is not None) == expect_hit, (x, y, yaw)
        hits += expect_hit
        if expect_hit:
            continue
        wheels = ceiling.body.wheels(x, y, yaw)
        expect_fall = not all(bed.floor.intersects(Point(w)) for w in wheels)
        assert (ceiling.fall(x, y, yaw) is not None) == expect_fall, (x, y, yaw)
        falls += expect_fall
    assert hits > 50 and (falls > 5 or not bed.hatches)
