"""The generic env checks, run over every registered ``uvms_gym/`` id (found in Gymnasium's registry).

Gymnasium's and Stable-Baselines3's env checkers without a warning, seeded determinism, copies and
pickles that step like the original, ``info["is_success"]`` from reset and step, and bad actions
refused with a ValueError naming the action. Env-specific behaviour lives in the per-env files.
"""

from __future__ import annotations

import copy
import pickle
import warnings

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest

import uvms_gym.envs  # noqa: F401  (registers the ids)

from .helpers import assert_same

ENV_IDS = sorted(env_id for env_id in gym.registry if env_id.startswith("uvms_gym/"))
STEPS = 12  # per rollout; the one-step HoverConfig resets after each


def test_every_listed_id_is_registered():
    assert set(uvms_gym.envs.ENV_IDS) == set(ENV_IDS)


def _make(env_id: str) -> gym.Env:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # Gymnasium's "v1 exists" notice for v0 ids
        return gym.make(env_id)


@pytest.fixture(scope="module", params=ENV_IDS)
def env(request):
    e = _make(request.param)
    yield e
    e.close()


def _rollout(env: gym.Env, seed: int, steps: int = STEPS) -> list:
    """Resets and steps with seeded actions; every (obs, info) and step tuple, in order."""
    env.action_space.seed(seed)
    out: list = [env.reset(seed=seed)]
    for _ in range(steps):
        step = env.step(env.action_space.sample())
        out.append(step)
        if step[2] or step[3]:
            out.append(env.reset())
    return out


def _assert_same_rollouts(a: list, b: list) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            assert_same(u, v)


def test_checkers_pass_without_warnings(env):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped)


def test_seeded_determinism(env):
    env_id = env.spec.id
    twin = _make(env_id)
    try:
        a, b = _rollout(env, 3), _rollout(twin, 3)
        _assert_same_rollouts(a, b)
        assert not np.array_equal(a[0][0], _rollout(twin, 4, steps=0)[0][0]), "another seed, another start"
    finally:
        twin.close()


@pytest.mark.parametrize("how", ["deepcopy", "pickle", "cloudpickle"])
def test_copies_step_and_reset_like_the_original(env, how):
    u = env.unwrapped
    _rollout(u, 5, steps=3)  # mid-episode (or between one-step episodes)
    if how == "deepcopy":
        twin = copy.deepcopy(u)
    elif how == "pickle":
        twin = pickle.loads(pickle.dumps(u))
    else:
        twin = cloudpickle.loads(cloudpickle.dumps(u))
    rng = np.random.default_rng(1)
    actions = [rng.uniform(-1, 1, u.action_space.shape).astype(np.float32) for _ in range(STEPS)]
    for a in actions:
        x, y = u.step(a), twin.step(a)
        for p, q in zip(x, y, strict=True):
            assert_same(p, q)
        if x[2]:
            for p, q in zip(u.reset(), twin.reset(), strict=True):  # the same random stream travels with the copy
                assert_same(p, q)
    twin.close()


def test_is_success_in_reset_and_step_info(env):
    _, info = env.reset(seed=0)
    assert info["is_success"] is False
    _, _, term, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert isinstance(info["is_success"], bool)
    assert not info["is_success"] or term  # success ends the episode


def _bad_actions(n: int) -> list:
    shape = rf"action: expected shape \({n},\)"
    return [
        (np.zeros(n - 1, np.float32), shape),
        (np.zeros((1, n), np.float32), shape),
        ([0.0] * (n + 1), shape),
        (np.r_[np.nan, np.zeros(n - 1)].astype(np.float32), "action: non-finite"),
        (np.r_[np.zeros(n - 1), -np.inf], "action: non-finite"),
        (["x"] * n, f"action: expected {n} numbers"),
        (None, f"action: expected {n} numbers"),
    ]


def test_bad_actions_are_refused_naming_the_action(env):
    n = env.action_space.shape[0]
    env.reset(seed=0)
    for action, match in _bad_actions(n):
        with pytest.raises(ValueError, match=match):
            env.step(action)


def test_finite_actions_outside_the_box_are_clipped_to_it(env):
    """The documented rule for finite values beyond [-1, 1]: the step of the clipped action."""
    u = env.unwrapped
    twin = copy.deepcopy(u)
    u.reset(seed=2)
    twin.reset(seed=2)
    a = np.linspace(-3.0, 3.0, u.action_space.shape[0]).astype(np.float32)
    for p, q in zip(u.step(a), twin.step(np.clip(a, -1.0, 1.0)), strict=True):
        assert_same(p, q)
    twin.close()
