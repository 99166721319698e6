from types import SimpleNamespace

from raptor.runtime.safety import BatteryMonitor, LoopTiming, OverrunMonitor, status_fault


def test_battery_sag_shorter_than_the_delay_is_ignored():
    m = BatteryMonitor(10.5, 2.0)
    assert m.update(0.0, 10.2) is None
    assert m.update(1.5, 10.3) is None
    assert m.update(1.6, 11.0) is None  # recovered: the timer restarts
    assert m.update(3.0, 10.4) is None
    reason = m.update(5.1, 10.4)
    assert reason is not None and "10.40 V below the cut-off 10.50 V" in reason


def test_one_long_stall_or_a_run_of_late_ticks_is_an_overrun():
    period = 0.02
    m = OverrunMonitor(period, 0.2)
    assert m.update(1.0, 0.001) is None
    assert m.update(1.1, 0.05) is None  # one missed tick
    assert m.update(1.12, 0.0) is None
    assert "off its 20 ms schedule" in m.update(2.0, 0.5)  # one 0.5 s stall
    m = OverrunMonitor(period, 0.2)
    t = 3.0
    for _ in range(6):
        t += 0.03
        assert m.update(t, 0.03) is None
    assert m.update(t + 0.2, 0.03) is not None  # late for longer than 0.2 s in a row


def test_loop_timing_percentiles():
    lt = LoopTiming(0.02)
    for i in range(100):
        lt.record(0.001 if i < 99 else 0.01, 0, i * 0.02)
    lt.record(0.03, 1, 100 * 0.02 + 0.03)
    d = lt.as_dict()
    assert d["ticks"] == 101 and d["overruns"] == 1
    assert d["jitter_p50_s"] == 0.001 and d["jitter_max_s"] == 0.03
    assert abs(d["period_p50_s"] - 0.02) < 1e-9


def test_status_fault_reasons():
    ok = SimpleNamespace(estop=False, fault=False, raw=0, flags=0)
    assert status_fault("front", ok) is None
    est = SimpleNamespace(estop=True, fault=True, raw=1, flags="E_STOP")
    assert "E-stop" in status_fault("front", est)
    flt = SimpleNamespace(estop=False, fault=True, raw=0x40, flags="M1_DRIVER_FAULT")
    assert "controller fault" in status_fault("front", flt)
