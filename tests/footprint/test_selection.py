"""Selection rules: limits on path, time and energy; the default `quickest` within a margin of
the best coverage found; infeasible limits are one line naming the option."""

from __future__ import annotations

import numpy as np
import pytest

from raptor.errors import UsageError
from raptor.footprint.optimise import Limits, select

#            area missed m², path m  (target 8 m²)
F = np.array([[0.0000, 19.69],
              [0.0008, 14.76],        # 99.99 %: within 0.1 pp of the best
              [0.0400, 12.00],        # 99.5 %
              [2.0000, 5.00]])
TIME = np.array([120.0, 80.0, 70.0, 30.0])
ENERGY = np.array([5.0, 3.0, 2.5, 1.0])


def test_quickest_within_the_margin_of_the_best_coverage():
    assert select(F, "max-coverage") == 0
    assert select(F, "quickest", target_area_m2=8.0) == 1            # by path without times
    assert select(F, "quickest", target_area_m2=8.0, coverage_margin=0.01) == 2
    assert select(F, "quickest", target_area_m2=8.0, coverage_margin=0.0) == 0
    slow_second = np.array([120.0, 130.0, 70.0, 30.0])
    assert select(F, "quickest", target_area_m2=8.0, time_s=slow_second) == 0   # by time


def test_limits_on_path_time_and_energy():
    assert select(F, "max-coverage", limits=Limits(max_path_m=15.0)) == 1
    assert select(F, "max-coverage", limits=Limits(max_time_s=75.0), time_s=TIME) == 2
    assert select(F, "max-coverage", limits=Limits(max_energy_wh=2.0), time_s=TIME,
                  energy_wh=ENERGY) == 3
    # quickest applies its margin among the plans within the limits
    assert select(F, "quickest", limits=Limits(max_path_m=13.0), target_area_m2=8.0) == 2


@pytest.mark.parametrize(("limits", "key", "words"), [
    (Limits(max_path_m=1.0), "max_path_m", "no design on the front has a path <= 1 m "
                                           "(the least is 5.000 m)"),
    (Limits(max_time_s=10.0), "max_time_s", "a mission time <= 10 s (the least is 30.000 s)"),
    (Limits(max_energy_wh=0.5), "max_energy_wh", "an energy <= 0.5 Wh (the least is 1.000 Wh)"),
])
def test_infeasible_limits_name_the_option(limits, key, words):
    with pytest.raises(UsageError) as info:
        select(F, "quickest", limits=limits, time_s=TIME, energy_wh=ENERGY, target_area_m2=8.0)
    assert info.value.option == key and words in str(info.value)


def test_time_limit_without_predictions_is_refused():
    with pytest.raises(UsageError, match="max_time_s: this plan has no predicted time"):
        select(F, "knee", limits=Limits(max_time_s=10.0))
