"""Quaternion slerp and matrices: the same rotations as scipy's ``Slerp`` and ``Rotation``."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from fieldcount.geo.rotation import quat_to_matrix, slerp_quat


@settings(max_examples=80, deadline=None)
@given(
    n=st.integers(2, 12),
    seed=st.integers(0, 2**31),
    step_deg=st.sampled_from([1e-7, 0.01, 5.0, 90.0, 179.0]),
)
def test_slerp_is_scipys_for_any_samples_and_times(n, seed, step_deg):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.005, 0.5, n))
    # a random walk of rotations, steps up to step_deg; the sign of each quaternion at random
    steps = Rotation.from_rotvec(rng.normal(size=(n, 3)) * np.radians(step_deg) / 2)
    r = Rotation.identity()
    rots = []
    for k in range(n):
        r = steps[k] * r
        rots.append(r.as_quat() * rng.choice([-1.0, 1.0]))
    q = np.array(rots) * rng.uniform(0.5, 2.0, (n, 1))  # any norm
    tq = np.concatenate([rng.uniform(t[0] - 0.3, t[-1] + 0.3, 30), t])
    got = quat_to_matrix(slerp_quat(t, q, tq))
    ref = Slerp(t, Rotation.from_quat(q))(np.clip(tq, t[0], t[-1])).as_matrix()
    assert np.allclose(got, ref, atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31))
def test_matrices_are_rotations_and_scipys(seed):
    q = np.random.default_rng(seed).normal(size=(20, 4))
    m = quat_to_matrix(q)
    assert np.allclose(m, Rotation.from_quat(q).as_matrix(), atol=1e-12)
    assert np.allclose(m @ m.transpose(0, 2, 1), np.eye(3), atol=1e-12)


def test_one_sample_is_held():
    q = np.array([[0.0, 0.0, np.sin(0.3), np.cos(0.3)]])
    assert np.allclose(slerp_quat(np.array([5.0]), q, np.array([1.0, 5.0, 9.0])), q)
