"""The client against the simulator over a real pty: every command the robot uses."""

import asyncio

import pytest

from drivers.roboclaw.codec import BufferLengths, Cmd, EncoderFlag, StatusFlag, VelocityPid
from drivers.roboclaw.errors import InvalidArgument, RoboclawTimeout


async def test_firmware(rig):
    assert await rig.client.read_firmware() == "USB Roboclaw 2x7a v4.2.8"


async def test_speeds_move_the_encoders_and_read_back_signed(rig):
    await rig.client.reset_encoders()
    await rig.client.set_speeds(2000, -1000)
    await asyncio.sleep(0.25)
    speeds = await rig.client.read_speeds()
    assert speeds.m1_qpps == pytest.approx(2000, abs=20)
    assert speeds.m2_qpps == pytest.approx(-1000, abs=20)
    filtered = await rig.client.read_speeds(filtered=True)
    assert filtered.m1_qpps > 1500 and filtered.m2_qpps < -700
    enc = await rig.client.read_encoders()
    assert enc.m1_counts > 200 and enc.m2_counts < -100
    m2 = await rig.client.read_encoder_status(2)
    assert m2.counts < 0 and EncoderFlag.BACKWARD in m2.flags
    assert (await rig.client.read_speed(2)).backward
    assert (await rig.client.read_speed(1, raw=True)).qpps == pytest.approx(2000, abs=20)
    assert (await rig.client.read_average_speeds()).m1_qpps > 0
    await rig.client.stop()
    await asyncio.sleep(0.15)
    stopped = await rig.client.read_speeds()
    assert abs(stopped.m1_qpps) < 30 and abs(stopped.m2_qpps) < 30
    assert rig.sim.motors[0].commanded_qpps == 0


async def test_acceleration_limits_the_ramp(rig):
    await rig.client.set_speeds(4000, 4000, accel_qpps2=4000)
    await asyncio.sleep(0.2)
    m1 = rig.sim.motors[0]
    assert m1.accel_qpps2 == 4000 and 0 < m1.speed_qpps < 2000
    await rig.client.set_speed(2, -300, accel_qpps2=100000)
    await rig.client.set_speed(1, 0)
    await asyncio.sleep(0.15)
    speeds = await rig.client.read_speeds()
    assert speeds.m2_qpps == pytest.approx(-300, abs=10) and abs(speeds.m1_qpps) < 10


async def test_set_encoder_and_wrap(rig):
    await rig.client.set_encoder(1, -5)
    await rig.client.set_encoder(2, 123456)
    enc = await rig.client.read_encoders()
    assert (enc.m1_counts, enc.m2_counts) == (-5, 123456)
    assert rig.sim.motors[0].encoder_counts == 2**32 - 5
    await rig.client.set_speed(1, 2000)
    await asyncio.sleep(0.1)
    reading = await rig.client.read_encoder_status(1)
    assert reading.counts > 0 and EncoderFlag.OVERFLOW in reading.flags
    assert EncoderFlag.OVERFLOW not in (await rig.client.read_encoder_status(1)).flags


async def test_duty(rig):
    await rig.client.set_duties(0.5, -0.25)
    await asyncio.sleep(0.2)
    pwms = await rig.client.read_pwms()
    assert pwms.m1_fraction == pytest.approx(0.5, abs=1e-3)
    assert pwms.m2_fraction == pytest.approx(-0.25, abs=1e-3)
    assert (await rig.client.read_speeds()).m1_qpps == pytest.approx(22000, rel=0.05)
    await rig.client.set_duty(1, 0.0)
    await rig.client.set_duty(2, 0.1, accel=32767)
    assert rig.sim.motors[1].duty == round(0.1 * 32767)
    with pytest.raises(InvalidArgument):
        await rig.client.set_duty(1, 1.5)


async def test_battery_temperature_currents(rig):
    rig.sim.main_battery_v = 11.7
    rig.sim.logic_battery_v = 5.1
    rig.sim.temperature_c = 31.4
    assert await rig.client.read_main_battery_v() == pytest.approx(11.7)
    assert await rig.client.read_logic_battery_v() == pytest.approx(5.1)
    assert await rig.client.read_temperature_c() == pytest.approx(31.4)
    assert await rig.client.read_temperature_c(2) == pytest.approx(25.0)
    await rig.client.set_speeds(20000, 0)
    await asyncio.sleep(0.2)
    rig.sim.motors[0].set_load(0.5)
    await asyncio.sleep(0.1)
    currents = await rig.client.read_currents()
    assert currents.m1_a > 1.0 and abs(currents.m2_a) < 0.1


async def test_status_bits(rig):
    status = await rig.client.read_status()
    assert status.raw == 0 and not status.fault and rig.client.status_form == 4
    rig.sim.raise_status(StatusFlag.E_STOP)
    rig.sim.motors[1].set_load(1.0, stalled=True)
    await rig.client.set_speeds(1000, 40000)
    await asyncio.sleep(0.1)
    status = await rig.client.read_status()
    assert status.estop and status.fault
    assert rig.sim.motors[0].speed_qpps == pytest.approx(0, abs=1)
    rig.sim.clear_status(StatusFlag.E_STOP)
    await asyncio.sleep(0.1)
    status = await rig.client.read_status()
    assert not status.estop and StatusFlag.M2_OVER_CURRENT_WARNING in status.flags
    rig.sim.main_battery_v = 9.0
    assert StatusFlag.MAIN_VOLTAGE_LOW_WARNING in (await rig.client.read_status()).flags


async def test_legacy_two_byte_status_is_detected(make_rig):
    rig = await make_rig(sim_kwargs={"status_form": 2})
    rig.sim.raise_status(StatusFlag.E_STOP)
    status = await rig.client.read_status()
    assert status.legacy and status.estop and rig.client.status_form == 2
    assert rig.client.stats.timeouts == 0
    status = await rig.client.read_status()
    assert status.legacy and status.estop


async def test_velocity_pid_round_trip_in_both_orders(rig):
    pid = VelocityPid(p=2.5, i=0.75, d=0.125, qpps=30000)
    await rig.client.set_velocity_pid(2, pid)
    assert await rig.client.read_velocity_pid(2) == pid
    assert await rig.client.read_velocity_pid(1) == VelocityPid(1.0, 0.5, 0.25, 44000)
    m2 = rig.sim.motors[1]
    assert (m2.pid_d, m2.pid_p, m2.pid_i, m2.max_qpps) == (8192, 163840, 49152, 30000)


async def test_serial_timeout_set_read(rig):
    await rig.client.set_serial_timeout(1.5)
    assert await rig.client.read_serial_timeout() == pytest.approx(1.5)
    with pytest.raises(InvalidArgument):
        await rig.client.set_serial_timeout(30)


async def test_buffered_moves_queue_replace_and_finish(rig):
    assert await rig.client.read_buffer_lengths() == BufferLengths(0x80, 0x80)
    await rig.client.buffered_move(100000, 4000, 8000, -4000, 8000, replace=True)  # 2 s
    await rig.client.buffered_move(100000, 4000, 400, -4000, 400, replace=False)
    lengths = await rig.client.read_buffer_lengths()
    assert lengths == BufferLengths(1, 1) and not lengths.idle
    await rig.client.buffered_move(100000, 8000, 400, -8000, 400, replace=True)
    assert await rig.client.read_buffer_lengths() == BufferLengths(0, 0)
    await asyncio.sleep(0.3)
    assert (await rig.client.read_buffer_lengths()).idle
    enc = await rig.client.read_encoders()
    assert 400 <= enc.m1_counts < 2000 and -2000 < enc.m2_counts <= -400
    # Single-motor and no-accel forms.
    await rig.client.request(Cmd.BUFFERED_SPEED_DIST_M1, 1000, 10, 1)
    await rig.client.request(Cmd.BUFFERED_SPEED_DIST_M1M2, 1000, 10, 1000, 10, 1)
    await rig.client.request(Cmd.BUFFERED_SPEED_ACCEL_DIST_M2, 5000, 1000, 10, 1)
    assert rig.sim.motors[1].active is not None


async def test_legacy_drive_acked_or_silent(make_rig):
    rig = await make_rig()
    await rig.client.request(Cmd.DRIVE_FORWARD_M1, 64)
    assert rig.sim.motors[0].duty == round(64 / 127 * 32767)
    quiet = await make_rig(margin_s=0.01, retries=0, sim_kwargs={"legacy_ack": False})
    with pytest.raises(RoboclawTimeout):
        await quiet.client.request(Cmd.DRIVE_BACKWARD_M2, 64)
    assert quiet.sim.stats.ignored == {"refused": 1}


async def test_wrong_address_is_silent(make_rig):
    rig = await make_rig(margin_s=0.01, retries=0, address=0x81)
    with pytest.raises(RoboclawTimeout):
        await rig.client.read_encoders()
    assert rig.sim.stats.ignored == {"other address": 1}
    assert rig.client.stats.timeouts == 1 and rig.client.stats.failed == 1


async def test_wire_time_emulation_slows_replies(make_rig):
    rig = await make_rig(sim_kwargs={"wire_time": True})
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    for _ in range(5):
        await rig.client.read_encoders()
    assert (loop.time() - t0) / 5 >= 12 * 10 / 38400


async def test_full_queue_is_refused_silently(make_rig):
    rig = await make_rig(margin_s=0.02, retries=0)
    await rig.client.buffered_move(1000, 1000, 10**6, 1000, 10**6, replace=True)
    for _ in range(64):
        await rig.client.buffered_move(1000, 1000, 10, 1000, 10, replace=False)
    assert await rig.client.read_buffer_lengths() == BufferLengths(64, 64)
    with pytest.raises(RoboclawTimeout):
        await rig.client.buffered_move(1000, 1000, 10, 1000, 10, replace=False)
    assert rig.sim.stats.ignored == {"refused": 1}
