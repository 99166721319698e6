"""The LiPo model: curve, inverse, energy integral, and the fused estimator."""

import itertools
import math

import numpy as np
import pytest

from raptor.estimation.battery import (
    CELL_OCV_SOC,
    CELL_OCV_V,
    DEFAULT_PACK,
    BatteryEstimator,
    LipoPack,
    battery_current_a,
    cell_ocv_v,
    cell_soc,
)


def test_curve_is_monotone_and_its_inverse_round_trips():
    assert all(b > a for a, b in itertools.pairwise(CELL_OCV_V))
    assert CELL_OCV_SOC[0] == 0.0 and CELL_OCV_SOC[-1] == 1.0
    for soc in np.linspace(0.0, 1.0, 41):
        assert cell_soc(cell_ocv_v(float(soc))) == pytest.approx(soc, abs=1e-12)
    assert DEFAULT_PACK.ocv_v(1.0) == pytest.approx(12.6)


def test_energy_is_the_integral_of_the_curve():
    pack = LipoPack(cutoff_soc=0.0)
    soc = np.linspace(0.0, 1.0, 200001)
    ocv = np.interp(soc, CELL_OCV_SOC, CELL_OCV_V)
    numeric = 3 * 2.8 * 3600 * float(np.sum(0.5 * (ocv[1:] + ocv[:-1]) * np.diff(soc)))
    assert pack.full_j == pytest.approx(numeric, rel=1e-9)
    assert pack.full_j / 3600 == pytest.approx(32.04, abs=0.01)   # 3S, 2800 mAh, 0 → 100 %
    # additive, and the load's I²R is lost inside
    assert pack.energy_j(0.9, 0.3) + pack.energy_j(0.3, 0.1) == pytest.approx(
        pack.energy_j(0.9, 0.1))
    lost = pack.energy_j(0.9, 0.1) - pack.energy_j(0.9, 0.1, load_a=2.0)
    assert lost == pytest.approx(2.0 * 0.06 * 0.8 * 2.8 * 3600)
    assert DEFAULT_PACK.remaining_j(0.05) == 0.0 and pack.energy_j(0.2, 0.5) == 0.0


def test_voltage_under_load_is_not_taken_for_discharge():
    pack = DEFAULT_PACK
    v = pack.terminal_v(0.6, 3.0)
    assert v < pack.ocv_v(0.6)
    assert pack.soc_from_voltage(v, 3.0) == pytest.approx(0.6)


def test_estimator_tracks_a_simulated_discharge_and_corrects_a_bad_start():
    """Discharge at 1–4 A square-wave load from 0.8; the estimator starts from a voltage read
    under load with a wrong current (too low by 2 A) and must converge on the truth."""
    pack = DEFAULT_PACK
    est = BatteryEstimator(pack, tau_s=30.0)
    soc, t, dt = 0.8, 0.0, 0.1
    first = est.update(t, pack.terminal_v(soc, 3.0), 1.0)
    assert first.soc < 0.8 - 0.01                           # the wrong current misleads it
    errs = []
    while t < 600.0:
        current = 4.0 if int(t) % 10 < 5 else 1.0
        soc -= current * dt / pack.capacity_c
        t += dt
        s = est.update(t, pack.terminal_v(soc, current), current)
        errs.append(abs(s.soc - soc))
    assert errs[-1] < 1e-3
    assert max(errs[-1000:]) < 2e-3                          # no sag-shaped wobble
    assert s.remaining_j == pytest.approx(pack.remaining_j(soc, current), rel=0.01)


def test_bad_values_are_refused():
    with pytest.raises(ValueError, match="cutoff_soc"):
        LipoPack(cutoff_soc=1.0)
    with pytest.raises(ValueError, match="non-finite"):
        BatteryEstimator().update(0.0, math.nan, 0.0)
    with pytest.raises(ValueError, match="voltage"):
        battery_current_a(10.0, 5.0, 0.0)
    assert battery_current_a(7.0, 5.0, 12.0) == pytest.approx(1.0)
