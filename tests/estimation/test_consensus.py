import pytest

from raptor.estimation.consensus import FixConsensus


def test_agreement_needs_enough_close_fixes_and_is_their_median():
    c = FixConsensus(need=3, window=5, radius_m=0.1)
    assert c.add(2.0, 1.0) is None           # an outlier first
    assert c.add(0.30, 0.30) is None
    assert c.add(0.32, 0.29) is None          # two good of three
    a = c.add(0.31, 0.31)
    assert a is not None and a.support == 3
    assert (a.x_m, a.y_m) == pytest.approx((0.31, 0.30))


def test_scattered_fixes_never_agree_and_old_ones_leave_the_window():
    c = FixConsensus(need=3, window=4, radius_m=0.05)
    for k in range(20):
        assert c.add(0.5 * (k % 3), 0.3 * (k % 2)) is None
    for _ in range(2):
        c.add(1.0, 1.0)
    assert c.add(1.0, 1.01) is not None
    c.clear()
    assert len(c) == 0 and c.add(1.0, 1.0) is None


@pytest.mark.parametrize("need, window, radius", [(0, 5, 0.1), (6, 5, 0.1), (3, 5, 0.0)])
def test_bad_parameters_are_refused(need, window, radius):
    with pytest.raises(ValueError):
        FixConsensus(need, window, radius)


def test_an_absurd_fix_is_outvoted_not_an_overflow():
    """A corrupt fix of 1.3e154 m squared overflows a Python float (OverflowError, found by
    the estimator's property test): the distance is a hypot, and the fix is simply not close."""
    c = FixConsensus(need=2, window=3)
    assert c.add(1.3407807929942597e+154, 0.0) is None
    assert c.add(0.0, 0.0) is None
    agreed = c.add(0.0, 0.0)
    assert agreed is not None and (agreed.x_m, agreed.y_m) == (0.0, 0.0)
