"""Every shipped spec (and $UVMS_GYM_SPEC), and the solvable fixture specs of test_agreement (a
URDF arm whose gripper is a side branch, a tool offset), solve, verify and pass the environment checkers."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import uvms_gym.envs  # noqa: F401  (registers the ids)
from tests.models.test_agreement import SOLVED_FIXTURE_SPECS, on_fixture_specs
from uvms_gym.optim import HoverProblem
from uvms_gym.optim.multistart import find_configuration


@pytest.mark.every_spec
def test_the_default_goal_solves_and_verifies(spec):
    _default_goal_solves(spec)


@on_fixture_specs(SOLVED_FIXTURE_SPECS)
def test_the_default_goal_solves_and_verifies_on_the_fixture_specs(spec):
    _default_goal_solves(spec)


def _default_goal_solves(spec):
    # the valve at the origin, EE x-axis into the panel: every shipped spec reaches it in the default scene
    # (reachability: from whichever start finds it; tests/optim/test_starts.py holds the cold start to it)
    sol = find_configuration(HoverProblem(spec), [0, 0, 0, 0, 0, 0], w=0.9)
    assert sol.success and sol.max_violation <= 1e-6, f"{sol.route}: {sol.message}"
    assert sol.thrust.shape == (spec.n_thrusters,) and sol.q.shape == (spec.n_joints,)
    assert sol.objective > 0


@pytest.mark.every_spec
def test_hover_config_passes_the_gymnasium_and_sb3_checkers(spec):
    _passes_the_checkers(spec)


@on_fixture_specs(SOLVED_FIXTURE_SPECS)
def test_hover_config_passes_the_checkers_on_the_fixture_specs(spec):
    _passes_the_checkers(spec)


def _passes_the_checkers(spec):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        e = gym.make("uvms_gym/HoverConfig-v1", spec=spec)
        assert e.action_space.shape == (1 + spec.n_joints,)
        check_env(e.unwrapped)
        sb3_check_env(e.unwrapped)
        _, info = e.reset(seed=0)
        assert np.all(np.isfinite(e.step(e.action_space.sample())[0]))
        e.close()
