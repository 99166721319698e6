"""The energy meter integrates V·Σ d·I exactly on a known profile and attributes it by motion."""

import pytest

from raptor.energy_meter import EnergyMeter, MotionTag, tags_for_plan
from raptor.plan import MotionRole
from tests.mission.test_cells import two_cell_plan

ROW = MotionTag(0, MotionRole.ROW, cell=0, row=0, length_m=2.0)
TURN = MotionTag(1, MotionRole.TURN, cell=0, turn_rad=1.5)


def _feed(meter: EnergyMeter, t_end_s: float = 2.0, dt_s: float = 0.05, change_at: float = 0.725,
          reverse_rear: bool = False) -> None:
    """Both controllers at 12.0 V; front at +100 % duty, rear at −100 % with negative current
    when ``reverse_rear`` (driving backwards: still motoring); currents 1 A + 2 A/s · t on
    both motors — on the 10 mA grid at every 50 ms sample."""
    meter.set_motion(0.0, ROW)
    for name in meter.controllers:
        meter.battery(name, 0.0, 120)
    n = round(t_end_s / dt_s)
    changed = False
    for k in range(n + 1):
        t = k * dt_s
        if not changed and t > change_at:
            meter.set_motion(change_at, TURN)
            changed = True
        units = 100 + round(200 * t)
        meter.duty("front", t, 32767, 32767)
        meter.currents("front", t, units, units)
        sign = -1 if reverse_rear else 1
        meter.duty("rear", t, sign * 32767, sign * 32767)
        meter.currents("rear", t, sign * units, sign * units)
        meter.advance(t)


def _motor_j(t0: float, t1: float) -> float:
    """4 motors · 12 V · ∫(1 + 2t) dt."""
    return 4 * 12.0 * ((t1 - t0) + (t1 ** 2 - t0 ** 2))


@pytest.mark.parametrize("reverse_rear", [False, True])
def test_a_known_current_profile_integrates_exactly_and_splits_at_the_motion_change(
        reverse_rear):
    meter = EnergyMeter(("front", "rear"), p0_w=5.0)
    _feed(meter, reverse_rear=reverse_rear)
    row, turn = meter.motion(0), meter.motion(1)
    assert row is not None and turn is not None
    assert row.motor_j == pytest.approx(_motor_j(0.0, 0.725), rel=1e-12)
    assert turn.motor_j == pytest.approx(_motor_j(0.725, 2.0), rel=1e-12)
    assert row.p0_j == pytest.approx(5.0 * 0.725) and turn.p0_j == pytest.approx(5.0 * 1.275)
    s = meter.summary()
    assert s.energy_j == pytest.approx(_motor_j(0.0, 2.0) + 10.0, rel=1e-12)
    assert s.row_j_per_m == pytest.approx(row.energy_j / 2.0)
    assert s.turn_j_per_rad == pytest.approx(turn.energy_j / 1.5)
    assert s.by_role_j[MotionRole.ROW] == pytest.approx(row.energy_j)
    assert s.unmeasured_s == 0.0


def test_regeneration_counts_negative_and_duty_scales_the_current():
    meter = EnergyMeter(("front",), p0_w=0.0)
    meter.set_motion(0.0, ROW)
    meter.battery("front", 0.0, 111)             # 11.1 V
    meter.duty("front", 0.0, 16384, 16384)        # ≈ 50 %
    meter.currents("front", 0.0, 200, -100)       # 2 A motoring, 1 A regenerating
    meter.currents("front", 1.0, 200, -100)
    e = meter.motion(0)
    assert e is not None
    assert e.motor_j == pytest.approx(11.1 * 16384 / 32767 * (2.0 - 1.0), rel=1e-12)
    assert meter.motor_power_w == pytest.approx(11.1 * 16384 / 32767, rel=1e-12)


def test_readings_before_duty_and_voltage_are_not_guessed_and_gaps_are_not_bridged():
    meter = EnergyMeter(("front",), p0_w=0.0, max_gap_s=0.5)
    meter.set_motion(0.0, ROW)
    meter.currents("front", 0.0, 500, 500)        # no duty or voltage yet: ignored
    assert meter.samples("front") == 0
    meter.battery("front", 0.0, 120)
    meter.duty("front", 0.0, 32767, 32767)
    meter.currents("front", 0.1, 100, 100)
    meter.currents("front", 0.2, 100, 100)
    meter.currents("front", 2.2, 100, 100)        # 2 s silence
    e = meter.motion(0)
    assert e is not None
    assert e.motor_j == pytest.approx(12.0 * 2.0 * 0.1)
    assert e.unmeasured_s == pytest.approx(2.0)
    with pytest.raises(ValueError, match="unknown controller 'rear'"):
        meter.currents("rear", 0.0, 0, 0)


def test_time_between_missions_is_kept_apart():
    meter = EnergyMeter(("front",), p0_w=4.0)
    meter.advance(0.0)
    meter.advance(10.0)
    meter.set_motion(10.0, ROW)
    meter.advance(12.0)
    meter.set_motion(12.0, None)
    meter.advance(20.0)
    assert meter.idle.p0_j == pytest.approx(4.0 * 18.0)
    assert meter.summary().energy_j == pytest.approx(8.0)


def test_tags_for_plan_carry_roles_cells_rows_lengths_and_turns():
    plan = two_cell_plan()
    tags = tags_for_plan(plan)
    assert [t.role for t in tags] == [m.role for m in plan.motions]
    assert [t.cell for t in tags] == [m.cell for m in plan.motions]
    assert tags[0].row == 0 and tags[0].length_m == pytest.approx(1.0)
    assert tags[1].turn_rad == pytest.approx(1.5707963, rel=1e-6)
