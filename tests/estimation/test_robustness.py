"""Any sequence of calls, times and values: no exception, a finite state, an honest covariance."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from raptor.estimation import EkfConfig, Health, PoseEstimator

finite = st.floats(-1e3, 1e3, allow_nan=False)
anything = st.floats(allow_nan=True, allow_infinity=True)
times = st.floats(-1.0, 20.0, allow_nan=False)
calls = st.one_of(
    st.tuples(st.just("wheels"), times, st.tuples(*[st.integers(-10**6, 10**6)] * 4)),
    st.tuples(st.just("imu"), times, st.tuples(anything, st.none() | anything)),
    st.tuples(st.just("beacon"), times | anything, st.tuples(finite | anything, finite)),
    st.tuples(st.just("estimate"), times, st.tuples()),
    st.tuples(st.just("set_pose"), times, st.tuples(finite, finite, finite)),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(calls, max_size=60), st.booleans())
def test_arbitrary_call_sequences_never_break_the_filter(seq, sorted_times):
    est = PoseEstimator(EkfConfig(), 0.0, (1.0, 1.0, 0.0))
    if sorted_times:
        seq = sorted(seq, key=lambda c: c[1] if math.isfinite(c[1]) else 0.0)
    for kind, t, args in seq:
        if kind == "wheels":
            est.on_wheels(t, args)
        elif kind == "imu":
            est.on_imu(t, *args)
        elif kind == "beacon":
            assert isinstance(est.on_beacon(t, *args), bool)
        elif kind == "estimate":
            e = est.estimate(t)
            assert isinstance(e.health, Health)
        else:
            est.set_pose(t, *args)
        x, P = est._kf.x, est._kf.P
        assert x.shape == (7, 1) and P.shape == (7, 7)
        assert np.isfinite(x).all() and np.isfinite(P).all()
        assert -math.pi <= x[2, 0] < math.pi
        assert np.allclose(P, P.T, atol=1e-9)
        assert np.linalg.eigvalsh(P).min() > -1e-9
    stats = est.stats
    assert stats["health"] in {"ok", "degraded", "lost"}
