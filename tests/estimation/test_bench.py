"""The estimator benchmark runs and its accuracy targets hold on the quick zig-zag."""

from tools.bench import estimator


def test_quick_benchmark_meets_accuracy_targets():
    f = estimator.measure(quick=True)
    assert f["fused_rms_m"] < 0.5 * f["beacon_rms_m"] and f["fused_rms_m"] <= 0.015
    assert f["heading_rms_deg"] <= 1.0
    assert f["outage_max_m"] <= 0.05 and f["outage_beacon_timeouts"] == 1
    assert f["outlier_rms_change"] < 0.10
    assert f["outliers_injected"] > 0 and f["outliers_rejected"] == f["outliers_injected"]
    assert f["arrival_stamped_rms_m"] > f["fused_rms_m"]
    rows = estimator.results(f)
    assert all(r.ok for r in rows if r.ok is not None and "step" not in r.metric)
