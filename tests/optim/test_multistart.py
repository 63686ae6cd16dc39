"""find_configuration: the policy start, the geometric cold start, then seeded random starts; the
first verified success, labelled with the start that found it, deterministically."""

import numpy as np
import pytest

from uvms_gym.errors import UserInputError
from uvms_gym.optim import HoverProblem
from uvms_gym.optim.multistart import ROUTES, find_configuration

from .scaled_platform import BIG_SCENE, big_spec

POSE0 = np.zeros(6)
DEEP = [0.0, 0.0, 5.0, 0.0, 0.0, 0.0]  # below the seabed clearance: proven infeasible


@pytest.fixture(scope="module")
def problem(girona):
    return HoverProblem(girona)


def _cold_fails(monkeypatch, problem):
    """Make the cold attempt a genuine failed solve (one IPOPT iteration) and leave the others alone."""
    real = problem.solve

    def solve(pose, start="cold", **kwargs):
        if isinstance(start, str) and start == "cold":
            kwargs["max_iter"] = 1
        return real(pose, start=start, **kwargs)

    monkeypatch.setattr(problem, "solve", solve)


def test_the_cold_start_comes_first_without_a_policy(problem):
    sol = find_configuration(problem, POSE0, w=0.9)
    assert sol.success and sol.route == "cold" and sol.solver == "ipopt"
    direct = problem.solve(POSE0, start="cold", w=0.9)
    np.testing.assert_array_equal(sol.x, direct.x)
    assert sol.iterations == direct.iterations


def test_the_policy_start_comes_first_and_keeps_autos_path_in_the_message(problem):
    sol = find_configuration(problem, POSE0, w=0.9, policy="policy")
    assert sol.success and sol.route == "policy" and sol.solver == "auto"
    assert sol.message.startswith("auto route ")


def test_a_failed_cold_start_falls_back_to_the_seeded_multistart(monkeypatch, problem):
    _cold_fails(monkeypatch, problem)
    a = find_configuration(problem, POSE0, w=0.9, k=4, seed=3)
    b = find_configuration(problem, POSE0, w=0.9, k=4, seed=3)
    assert a.success and a.route == "multistart"
    np.testing.assert_array_equal(a.x, b.x)  # deterministic
    assert a.iterations == b.iterations and a.iterations > 1  # the failed cold attempt is counted


def test_none_succeeding_returns_the_least_violating_failure(monkeypatch, problem):
    _cold_fails(monkeypatch, problem)
    sol = find_configuration(problem, POSE0, w=0.9, k=2, max_iter=1)
    assert not sol.success and sol.route in ROUTES and sol.iterations >= 3
    cold = problem.solve(POSE0, start="cold", w=0.9, max_iter=1)
    assert sol.max_violation <= cold.max_violation


def test_a_pose_proven_infeasible_stops_at_the_cold_start(problem):
    sol = find_configuration(problem, DEEP, w=0.5, k=8)
    assert not sol.success and sol.proven_infeasible and sol.route == "cold" and sol.iterations == 0


def test_a_bad_policy_or_k_is_refused(problem):
    with pytest.raises(UserInputError, match="policy"):
        find_configuration(problem, POSE0, policy="nearest-ish")
    with pytest.raises(UserInputError, match="k: expected"):
        find_configuration(problem, POSE0, k=-1)


def test_the_big_copy_is_reachable_at_the_default_goal():
    big = HoverProblem(big_spec(), scene=BIG_SCENE)
    for w in (0.0, 0.5, 0.9):
        sol = find_configuration(big, POSE0, w=w)
        assert sol.success and sol.max_violation <= 1e-6, sol.message
