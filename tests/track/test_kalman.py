import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcount.track import KalmanBank, cv_matrices


def filterpy_filter(z0, dt, q, r, p0):
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], float)
    kf.H = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], float)
    kf.Q = Q_discrete_white_noise(dim=2, dt=dt, var=q, block_size=2, order_by_dim=False)
    kf.R = r * np.eye(2)
    kf.P = p0.copy()
    kf.x = np.array([z0[0], z0[1], 0.0, 0.0])
    return kf


def test_q_matches_filterpy():
    F, Q, H, R = cv_matrices(0.04, 3.0, 2.0)
    ref = Q_discrete_white_noise(dim=2, dt=0.04, var=3.0, block_size=2, order_by_dim=False)
    np.testing.assert_allclose(Q, ref, rtol=1e-12)


@given(
    seed=st.integers(0, 10_000),
    n=st.integers(1, 12),
    steps=st.integers(2, 40),
    q=st.floats(0.01, 50.0),
    r=st.floats(0.01, 20.0),
)
@settings(max_examples=40, deadline=None)
def test_bank_equals_filterpy_on_the_same_sequences(seed, n, steps, q, r):
    rng = np.random.default_rng(seed)
    dt = 0.04
    z = np.cumsum(rng.normal(0, 3, (steps, n, 2)), axis=0) + rng.uniform(0, 1000, (1, n, 2))
    bank = KalmanBank(q, r)
    bank.add(z[0])
    refs = [filterpy_filter(z[0, i], dt, q, r, bank.p0) for i in range(n)]
    for k in range(1, steps):
        bank.predict(dt)
        seen = rng.random(n) > 0.3  # some tracks get no measurement this frame
        bank.update(np.flatnonzero(seen), z[k, seen])
        for i, kf in enumerate(refs):
            kf.predict()
            if seen[i]:
                kf.update(z[k, i])
    for i, kf in enumerate(refs):
        np.testing.assert_allclose(bank.x[i], kf.x, rtol=1e-9, atol=1e-8)
        np.testing.assert_allclose(bank.P[i], kf.P, rtol=1e-9, atol=1e-8)


def test_warp_carries_positions_and_covariance():
    bank = KalmanBank(1.0, 1.0)
    bank.add(np.array([[100.0, 200.0]]))
    W = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, -3.0], [0.0, 0.0, 1.0]])
    bank.predict(0.04, W)
    assert bank.x[0, :2] == pytest.approx([105.0, 197.0])
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 deg about origin
    b2 = KalmanBank(1.0, 1.0, p0_pos=4.0, p0_vel=1.0)
    b2.add(np.array([[10.0, 0.0]]))
    b2.P[0, 0, 0] = 9.0
    b2.predict(1e-9, rot)
    assert b2.x[0, :2] == pytest.approx([0.0, 10.0])
    assert b2.P[0, 1, 1] == pytest.approx(9.0) and b2.P[0, 0, 0] == pytest.approx(4.0)
