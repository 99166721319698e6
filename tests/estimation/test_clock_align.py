"""DeviceClockAligner: offset, drift, jitter and device resets."""

import numpy as np
import pytest

from raptor.estimation import DeviceClockAligner


def stream(n, rate_hz=16.0, offset_s=-500.0, drift_ppm=0.0, latency_s=0.06, jitter_s=0.005,
           seed=1, t0=100.0):
    rng = np.random.default_rng(seed)
    t_true = t0 + np.arange(n) / rate_hz
    device = (t_true - t0) * (1 + drift_ppm * 1e-6) + t0 + offset_s
    rx = t_true + latency_s + rng.exponential(jitter_s, n)
    return t_true, np.round(device, 3), rx


def test_recovers_emission_time_despite_jitter():
    al = DeviceClockAligner(latency_s=0.06)
    t_true, dev, rx = stream(16 * 60)
    err = np.array([al.to_host(d, r) for d, r in zip(dev, rx, strict=True)]) - t_true
    assert np.abs(err[16 * 5:]).max() < 0.003  # after the first buckets fill
    assert np.abs(rx - 0.06 - t_true).max() > 0.02  # the raw arrival jitter is far worse


def test_follows_clock_drift():
    al = DeviceClockAligner(latency_s=0.06)
    t_true, dev, rx = stream(16 * 600, drift_ppm=200.0)
    err = np.array([al.to_host(d, r) for d, r in zip(dev, rx, strict=True)]) - t_true
    assert np.abs(err[16 * 60:]).max() < 0.003
    assert al.drift_ppm == pytest.approx(-200.0, abs=30.0)
    assert 200e-6 * 600 > 0.1  # without the drift term the error would be > 100 ms


def test_unix_millisecond_timestamps_keep_their_precision():
    al = DeviceClockAligner(latency_s=0.06)
    t_true, dev, rx = stream(16 * 30, offset_s=1.765e9)
    err = np.array([al.to_host(d, r) for d, r in zip(dev, rx, strict=True)]) - t_true
    assert np.abs(err[16 * 5:]).max() < 0.003


def test_device_reset_restarts_alignment():
    al = DeviceClockAligner(latency_s=0.06)
    t1, d1, r1 = stream(16 * 20)
    t2, d2, r2 = stream(16 * 20, offset_s=-t1[-1] - 1.0, t0=t1[-1] + 1.0, seed=2)
    for d, r in zip(d1, r1, strict=True):
        al.to_host(d, r)
    out = [al.to_host(d, r) for d, r in zip(d2, r2, strict=True)]
    assert al.resets == 1
    assert abs(out[-1] - t2[-1]) < 0.003


def test_bad_arguments():
    with pytest.raises(ValueError, match="latency_s"):
        DeviceClockAligner(latency_s=-1)
    with pytest.raises(ValueError, match="bucket_s"):
        DeviceClockAligner(window_s=1.0, bucket_s=2.0)
    with pytest.raises(ValueError, match="finite"):
        DeviceClockAligner().to_host(float("nan"), 1.0)


def test_envelope_refitted_only_when_a_bucket_changes(monkeypatch):
    """A sample above its bucket's minimum leaves the fit as it was: the same times come out
    as from refitting on every sample, with a fraction of the fits (16 Hz, 1 s buckets)."""
    _, dev, rx = stream(16 * 40)
    fits = []
    al = DeviceClockAligner(latency_s=0.06)
    fit = al._fit
    monkeypatch.setattr(al, "_fit", lambda: fits.append(1) or fit())
    out = [al.to_host(d, r) for d, r in zip(dev, rx, strict=True)]
    ref = DeviceClockAligner(latency_s=0.06)
    expected = []
    for d, r in zip(dev, rx, strict=True):
        expected.append(ref.to_host(d, r))
        ref._fit()
    assert out == expected
    assert len(fits) < len(dev) / 3
