"""The runtime geofence: commands that would bring the body to an opening, a rod, an obstacle
or the outline are refused before it gets there, naming the part; the rest pass, fast."""

import math

import pytest

from raptor.bed import load_bed, rectangle
from raptor.errors import PlanError
from raptor.geofence import DEFAULT_BODY, body_at
from raptor.mission.geofence_guard import GeofenceGuard, check_upload
from raptor.plan import BedRef, Plan, Pose2D, Rotate, Straight, plan_from_json
from tools.bench_mission_ticks import cost_us

B3 = load_bed("b3-l-shape")     # hatch 'hatch' at x 9.0–9.6, y 2.1–2.7; rods every 2.4 m
B4 = load_bed("b4-office-20x12")


@pytest.fixture(scope="module")
def b3() -> GeofenceGuard:
    return GeofenceGuard(B3)


def test_driving_toward_the_hatch_stops_before_the_body_reaches_it(b3):
    # front at 8.595: 0.405 m from the hatch, the stopping sweep is 0.06 m — clear
    assert b3.check_command(Pose2D(8.4, 2.4, 0.0), 0.2, 0.0).ok
    # front at 8.90: 0.10 m from it — still clear of the sweep plus 1 cm
    assert b3.check_command(Pose2D(8.705, 2.4, 0.0), 0.2, 0.0).ok
    v = b3.check_command(Pose2D(8.74, 2.4, 0.0), 0.2, 0.0)
    assert not v.ok and v.hit == "feature 12 (hatch)"
    assert v.clearance_m == pytest.approx(9.0 - (8.74 + 0.195 + 0.06), abs=1e-6)
    assert "feature 12 (hatch) 'hatch'" in v.reason and "stopped" in v.reason


def test_the_exact_measure_decides_near_the_threshold(b3):
    # the sweep ends 10.1 mm from the hatch: the fast test fails it, the exact measure passes
    v = b3.check_command(Pose2D(9.0 - 0.0101 - 0.195 - 0.06, 2.4, 0.0), 0.2, 0.0)
    assert v.ok and v.clearance_m == pytest.approx(0.0101, abs=1e-6)
    v = b3.check_command(Pose2D(9.0 - 0.005 - 0.195 - 0.06, 2.4, 0.0), 0.2, 0.0)
    assert not v.ok and v.clearance_m == pytest.approx(0.005, abs=1e-6)


def test_turning_in_place_sweeps_the_corners(b3):
    # rod 1 at (0.16, 0.20) in the body frame: 2 cm beside the body's left side but inside the
    # circle its front-left corner (0.262 m) runs on; turning left swings that corner into it
    pose = Pose2D(3.6 - 0.16, 1.2 - 0.20, 0.0)
    assert b3.check_command(pose, 0.0, 0.0).ok
    v = b3.check_command(pose, 0.0, 1.0)
    assert not v.ok and v.hit == "feature 1 (rod)"
    assert b3.check_command(pose, 0.0, -1.0).ok               # the corner swings away


def test_the_outline_and_its_reentrant_corner(b3):
    v = b3.check_command(Pose2D(0.25, 5.0, math.pi), 0.2, 0.0)
    assert not v.ok and v.hit == "outside the outline"
    # L-shape: the notch is x > 6, y > 4; driving north at x = 7 from y = 3.75 hits it
    v = b3.check_command(Pose2D(7.0, 3.75, math.pi / 2), 0.2, 0.0)
    assert not v.ok and v.hit == "outside the outline"
    assert b3.check_command(Pose2D(5.0, 5.0, math.pi / 2), 0.2, 0.0).ok


def test_a_body_already_too_close_may_only_move_away(b3):
    pose = Pose2D(9.0 - 0.195 - 0.004, 2.4, 0.0)          # front 4 mm from the hatch
    assert not b3.check_command(pose, 0.2, 0.0).ok          # on toward it
    assert b3.check_command(pose, -0.1, 0.0).ok             # backing away
    assert not b3.check_command(pose, 0.0, 1.0).ok          # turning sweeps closer
    overlapping = Pose2D(9.1, 2.4, 0.0)
    assert not b3.check_command(overlapping, -0.1, 0.0).ok  # over the hatch: no way out


def test_the_sweep_contains_the_body_along_the_arc():
    g = GeofenceGuard(rectangle(10, 10), decel_m_s2=0.5, decel_rad_s2=3.0)
    pose = Pose2D(5.0, 5.0, 0.3)
    hull = g.sweep(pose, 0.3, 0.8)
    s = 0.3 * 0.1 + 0.09 / 1.0
    th = 0.8 * 0.1 + 0.64 / 6.0
    for k in range(51):
        u = k / 50
        yaw = 0.3 + th * u
        r = s / th
        p = Pose2D(5.0 + r * (math.sin(yaw) - math.sin(0.3)),
                   5.0 - r * (math.cos(yaw) - math.cos(0.3)), yaw)
        assert hull.buffer(1e-9).contains(body_at(p, DEFAULT_BODY))
    end = g.sweep_end(pose, 0.3, 0.8)
    assert end.yaw_rad == pytest.approx(0.3 + th)


def _plan_on(bed, motions) -> Plan:
    return Plan(bed.length_m, bed.width_m, Pose2D(*motions[0].from_m, 0.0), tuple(motions),
                bed_ref=BedRef.of(bed))


def test_upload_refuses_a_plan_across_the_hatch_and_one_for_another_bed():
    safe = _plan_on(B3, [Straight((1.0, 2.4), (8.0, 2.4), row=0)])
    check_upload(safe, B3)
    across = _plan_on(B3, [Straight((1.0, 2.4), (9.7, 2.4), row=0)])
    with pytest.raises(PlanError, match=r"feature 12 \(hatch\)"):
        check_upload(across, B3)
    with pytest.raises(PlanError, match="made for bed 'b3-l-shape'"):
        check_upload(safe, B4)
    doc = safe.to_json()
    assert plan_from_json(doc).bed_ref == safe.bed_ref


def test_approach_after_a_restart_is_checked(b3):
    plan = _plan_on(B3, [Straight((8.0, 1.0), (8.0, 3.2), row=0),
                         Rotate((8.0, 3.2), 0.0)])
    assert b3.check_approach(Pose2D(7.0, 1.0, 0.0), plan, 0).ok
    # from east of the hatch the straight to the motion's start crosses it
    v = b3.check_approach(Pose2D(9.8, 3.2, math.pi), plan, 0)
    assert not v.ok and v.hit in ("feature 12 (hatch)", "outside the outline")
    assert "approach to motion 0" in v.reason


def test_corridors_never_pass_what_the_bed_refuses():
    """Poses scattered about a B3 plan's rows and turns, commands of every kind: whenever the
    plan's corridors pass a command, the exact bed test passes it too."""
    g = GeofenceGuard(B3)
    plan = _plan_on(B3, [Straight((1.0, 2.4), (8.3, 2.4), row=0), Rotate((8.3, 2.4), 1.5708),
                         Straight((8.3, 2.4), (8.3, 3.2)), Rotate((8.3, 3.2), 3.1416),
                         Straight((8.3, 3.2), (1.0, 3.2), row=1)])
    check_upload(plan, B3)
    corridors = g.prepare(plan)
    assert corridors.rects and corridors.discs
    rng = __import__("random").Random(7)
    passed = 0
    for _ in range(3000):
        i = rng.randrange(len(plan.motions))
        m = plan.motions[i]
        x, y = m.at_m if isinstance(m, Rotate) else m.from_m
        pose = Pose2D(x + rng.uniform(-0.5, 7.5) * (1 if i == 0 else 0) + rng.gauss(0, 0.08),
                      y + rng.gauss(0, 0.08), rng.uniform(-math.pi, math.pi))
        v, w = rng.choice([(0.2, 0.0), (0.2, 0.4), (0.0, 1.0), (0.0, -1.0), (-0.1, 0.0)])
        fast = g.check_command(pose, v, w, corridors, i)
        exact = g.check_command(pose, v, w)
        assert fast.ok == exact.ok or (fast.ok and exact.ok), (pose, v, w, fast, exact)
        passed += fast.ok
    assert 300 < passed < 3000


def test_per_tick_cost_on_b4_is_far_below_a_millisecond():
    """Along B4's free lanes (the common case: one prepared test) and right beside its
    troffers (every call measures exact distances and names the part). Loose bounds: the
    machine is shared; docs/runtime.md gives the figures of tools.bench_mission_ticks."""
    g = GeofenceGuard(B4)
    lane = [Pose2D(1.0 + 0.05 * k, 4.8, 0.0) for k in range(300)]    # between rod rows
    assert all(g.check_command(p, 0.2, 0.05).ok for p in lane)
    near = [Pose2D(3.6, 3.0 + 0.195 + 0.012 + 0.0001 * k, math.pi / 2 * 3) for k in range(100)]
    assert all(not g.check_command(p, 0.2, 0.0).ok for p in near)            # toward troffer 0
    plan = _plan_on(B4, [Straight((1.0, 4.8), (16.0, 4.8), row=0)])
    corridors = g.prepare(plan)
    assert cost_us(g, lane, 0.2, 0.05, corridors) < 300
    assert cost_us(g, lane, 0.2, 0.05) < 500
    assert cost_us(g, near, 0.2, 0.0) < 3000      # the refusal: once per stop
