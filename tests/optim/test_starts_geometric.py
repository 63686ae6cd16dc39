"""The geometric cold start: a level vehicle behind the EE goal whose hull clears the panel and the
seabed, on every shipped platform and on a scaled copy of work-class size; the nominal guess stays."""

import dataclasses
import math

import numpy as np
import pytest

from uvms_gym.eval.case_studies import platform_of
from uvms_gym.geometry import rot_z, rpy_to_matrix
from uvms_gym.optim import HoverProblem
from uvms_gym.optim.starts import cold_start, nominal_start, orientation_yaw, postures, random_start
from uvms_gym.scene import VALVE_PANEL
from uvms_gym.tasks import sample_tasks

from .scaled_platform import BIG_SCENE, big_spec

POSE0 = np.zeros(6)


def _platform_problem(spec) -> HoverProblem:
    return HoverProblem(spec, scene=platform_of(spec)[0])


@pytest.fixture(scope="module")
def big():
    return HoverProblem(big_spec(), scene=BIG_SCENE)


def _hull_margins(problem, x) -> tuple[float, float]:
    """(panel, seabed) margins in metres of the level hull at x (>= 0: clear), from the hull box itself."""
    eta, sc, v = x[:6], problem.scene, problem.spec.vehicle
    corners = eta[:3] + v.hull_corners @ rot_z(eta[5]).T
    return (sc.panel_x - sc.panel_clearance) - corners[:, 0].max(), (sc.seabed_z - sc.seabed_clearance) - corners[
        :, 2
    ].max()


def _check_clear(problem, x):
    eta, q = x[:6], x[problem.idx["q"]]
    assert eta[3] == 0.0 and eta[4] == 0.0
    assert np.all(q >= problem.spec.arm.joint_lower) and np.all(q <= problem.spec.arm.joint_upper)
    panel, seabed = _hull_margins(problem, x)
    assert panel >= -1e-9 and seabed >= -1e-9, (panel, seabed)


def test_without_a_pose_the_cold_start_is_the_nominal_guess(girona):
    problem = HoverProblem(girona)
    arm = girona.arm
    x = cold_start(problem)
    np.testing.assert_array_equal(x, nominal_start(problem))
    np.testing.assert_array_equal(x[:6], np.zeros(6))
    np.testing.assert_array_equal(x[problem.idx["q"]], 0.5 * (arm.joint_lower + arm.joint_upper))
    assert not np.any(x[6 + girona.n_joints :])


@pytest.mark.every_spec
def test_the_geometric_start_clears_panel_and_seabed_with_the_ee_at_the_goal(spec):
    problem = _platform_problem(spec)
    dist = platform_of(spec)[1]
    for i, task in enumerate([None, *sample_tasks(12, seed=5, distribution=dist)]):
        pose = POSE0 if task is None else task.pose
        x = cold_start(problem, pose, w=None if task is None else task.w)
        _check_clear(problem, x)
        if task is None:  # the default goal: a posture clears it with the EE on the goal
            p, _ = problem.numeric.fk(x[:6], x[problem.idx["q"]])
            np.testing.assert_allclose(p, pose[:3], atol=1e-9, err_msg=f"pose {i}")


def test_the_big_copy_clears_where_the_nominal_guess_does_not(big):
    # the nominal guess (vehicle at the valve) puts the 2.55 m hull through the panel
    assert _hull_margins(big, nominal_start(big))[0] < -1.0
    for task in [None, *sample_tasks(12, seed=5)]:
        pose = POSE0 if task is None else task.pose
        _check_clear(big, cold_start(big, pose))
    x = cold_start(big, POSE0)
    p, _ = big.numeric.fk(x[:6], x[big.idx["q"]])
    np.testing.assert_allclose(p, 0.0, atol=1e-9)


@pytest.mark.every_spec
def test_the_geometric_cold_start_solves_the_default_goal(spec):
    # (this one means the cold start itself; reachability tests use find_configuration)
    problem = _platform_problem(spec)
    sol = problem.solve(POSE0, start=cold_start(problem, POSE0, w=0.9), w=0.9)
    assert sol.success and sol.max_violation <= 1e-6, sol.message


@pytest.mark.parametrize("w", [0.0, 0.5, 0.9])
def test_the_geometric_cold_start_solves_the_big_copy_at_the_default_goal(big, w):
    sol = big.solve(POSE0, start=cold_start(big, POSE0, w=w), w=w)
    assert sol.success and sol.max_violation <= 1e-6, sol.message
    assert _hull_margins(big, sol.x)[0] >= -1e-6


def test_a_hull_that_cannot_clear_is_moved_up(girona):
    # a seabed level with the valve: no posture puts the EE 0.8 m below the vehicle's origin (its
    # hull then 0.3 m above the seabed), so the vehicle rises until it clears (the EE above the goal)
    problem = HoverProblem(girona, scene=dataclasses.replace(VALVE_PANEL, seabed_z=0.0))
    x = cold_start(problem, POSE0)
    _check_clear(problem, x)
    assert _hull_margins(problem, x)[1] == pytest.approx(0.0, abs=1e-9)
    p, _ = problem.numeric.fk(x[:6], x[problem.idx["q"]])
    assert p[2] < -1e-3


def test_the_yaw_brings_the_ee_orientation_closest_to_the_goal():
    rng = np.random.default_rng(1)
    for _ in range(20):
        R_V, R_d = rpy_to_matrix(rng.uniform(-1.5, 1.5, 3)), rpy_to_matrix(rng.uniform(-1.5, 1.5, 3))
        yaw = orientation_yaw(R_V, R_d, 0.0)
        grid = np.linspace(-math.pi, math.pi, 721)
        closeness = [np.trace(R_d.T @ rot_z(a) @ R_V) for a in grid]
        assert np.trace(R_d.T @ rot_z(yaw) @ R_V) >= max(closeness) - 1e-9


def test_postures_start_at_mid_range_and_keep_a_quarter_of_each_range(girona):
    lo, hi = girona.arm.joint_lower, girona.arm.joint_upper
    qs = list(postures(girona))
    n = girona.n_joints
    assert len(qs) == 1 + 2 * n + 4 * n * (n - 1) // 2 and len({tuple(q) for q in qs}) == len(qs)
    np.testing.assert_array_equal(qs[0], 0.5 * (lo + hi))
    f = (np.array(qs) - lo) / (hi - lo)
    assert np.all(f >= 0.25 - 1e-12) and np.all(f <= 0.75 + 1e-12)


def test_a_clear_random_start_has_the_same_draws_and_a_clear_hull(big):
    moved = 0
    for seed in range(12):
        a = random_start(big, POSE0, np.random.default_rng(seed))
        b = random_start(big, POSE0, np.random.default_rng(seed), clear=True)
        np.testing.assert_array_equal(a[6:], b[6:])  # the same joints (and lam, thrusts)
        assert a[5] == b[5]
        _check_clear(big, b)
        if min(_hull_margins(big, a)) < 0:
            moved += 1
        else:
            np.testing.assert_array_equal(a, b)
    assert moved > 0  # some draws put the hull through the panel or the seabed
