"""geometry: SO(3) log and the rotation angle exact on [0, pi], rotations and DH frames."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uvms_gym.geometry import matrix_to_rpy, rotation_angle, rpy_to_matrix, so3_exp, so3_log

unit_axes = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).filter(lambda a: np.linalg.norm(a) > 1e-3)
# angles on the whole range, with weight at the ends where arccos-based formulas break
angles = st.one_of(
    st.floats(0.0, math.pi),
    st.sampled_from([0.0, 1e-12, 1e-9, 1e-6, math.pi - 1e-6, math.pi - 1e-9, math.pi - 1e-12, math.pi]),
)


@settings(max_examples=300, deadline=None)
@given(axis=unit_axes, angle=angles)
def test_log_inverts_exp_on_the_whole_range(axis, angle):
    n = np.asarray(axis) / np.linalg.norm(axis)
    R = so3_exp(angle * n)
    w = so3_log(R)
    assert np.linalg.norm(w) == pytest.approx(angle, abs=1e-9)
    assert rotation_angle(R) == pytest.approx(angle, abs=1e-9)
    np.testing.assert_allclose(so3_exp(w), R, atol=1e-9)


@pytest.mark.parametrize("angle", [math.pi, math.pi - 1e-9, math.pi - 1e-6, 3.0])
def test_angle_near_pi_about_random_axes(angle):
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = rng.normal(size=3)
        R = so3_exp(angle * n / np.linalg.norm(n))
        assert rotation_angle(R) == pytest.approx(angle, abs=1e-9)
        assert np.linalg.norm(so3_log(R)) == pytest.approx(angle, abs=1e-9)


def test_rpy_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(20):
        rpy = rng.uniform([-math.pi, -1.5, -math.pi], [math.pi, 1.5, math.pi])
        np.testing.assert_allclose(rpy_to_matrix(matrix_to_rpy(rpy_to_matrix(rpy))), rpy_to_matrix(rpy), atol=1e-12)
