"""EE paths: endpoints, quintic time scaling, continuity of the Euler angles, input validation."""

import numpy as np
import pytest

from uvms_gym.geometry import rpy_to_matrix, so3_log
from uvms_gym.planning import ee_path, quintic, validate_poses

PI = np.pi
CASE1 = ([-4.3, 2.5, -1.1, 0, -PI / 8, -PI / 5], [0, 0, 0, 0, 0, 0])
CASE2 = ([-4, -1.5, -1, 0, -PI / 8, PI / 12], [0, 0, 0, PI / 2, 0, 0])


@pytest.mark.parametrize("ends", [CASE1, CASE2])
def test_endpoints_are_exact(ends):
    path = ee_path(*ends, n=100)
    assert path.shape == (100, 6)
    np.testing.assert_array_equal(path[0], ends[0])
    np.testing.assert_array_equal(path[-1], ends[1])


def test_quintic_time_scaling():
    t = np.linspace(0, 1, 1001)
    s = quintic(t)
    assert s[0] == 0 and s[-1] == 1
    assert np.all(np.diff(s) >= 0)
    ds = np.gradient(s, t)
    assert abs(ds[0]) < 1e-5 and abs(ds[-1]) < 1e-5  # starts and stops at rest
    assert ds.max() == pytest.approx(1.875, rel=1e-4)


@pytest.mark.parametrize("ends", [CASE1, CASE2])
def test_path_is_smooth_linear_and_slerp(ends):
    start, goal = np.array(ends[0]), np.array(ends[1])
    path = ee_path(start, goal, n=100)
    s = quintic(np.linspace(0, 1, 100))
    # Position on the straight segment at s(t).
    np.testing.assert_allclose(path[:, :3], start[:3] + s[:, None] * (goal[:3] - start[:3]), atol=1e-12)
    # Orientation: rotation angle from the start grows as s * total angle (slerp) about one axis.
    R0, R1 = rpy_to_matrix(start[3:]), rpy_to_matrix(goal[3:])
    w = so3_log(R0.T @ R1)
    for k in (10, 50, 90):
        np.testing.assert_allclose(so3_log(R0.T @ rpy_to_matrix(path[k, 3:])), s[k] * w, atol=1e-9)
    # Small steps, largest in the middle, tiny at the ends.
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert steps.max() < 0.12
    assert steps[0] < 0.01 * steps.max() and steps[-1] < 0.01 * steps.max()


def test_euler_angles_do_not_wrap():
    # Yaw from 3.0 to -3.0 rad: the short way crosses +-pi; the angles must stay continuous.
    start, goal = [0, 0, 0, 0, 0, 3.0], [1, 0, 0, 0, 0, -3.0]
    path = ee_path(start, goal, n=50)
    assert np.max(np.abs(np.diff(path[:, 3:], axis=0))) < 0.05
    np.testing.assert_array_equal(path[0], start)
    np.testing.assert_allclose(rpy_to_matrix(path[-1, 3:]), rpy_to_matrix(goal[3:]), atol=1e-12)
    assert path[-1, 5] == pytest.approx(-3.0 + 2 * PI)


def test_user_pose_sequences_are_validated():
    poses = np.zeros((3, 6))
    np.testing.assert_array_equal(validate_poses(poses), poses)
    assert validate_poses([0, 0, 0, 0, 0, 0]).shape == (1, 6)
    for bad in (np.zeros((3, 5)), np.zeros((0, 6)), np.zeros((2, 6, 1)), [[0, 0, 0, 0, 0, np.nan]], "poses", [[1, 2]]):
        with pytest.raises(ValueError, match="poses"):
            validate_poses(bad)


def test_bad_path_arguments():
    with pytest.raises(ValueError, match="n"):
        ee_path(*CASE1, n=1)
    with pytest.raises(ValueError, match="start_pose"):
        ee_path([0, 0, 0], CASE1[1])
    with pytest.raises(ValueError, match="goal_pose"):
        ee_path(CASE1[0], [0, 0, 0, 0, 0, np.inf])
