"""Every reset option and every physical argument of the envs is bounded.

Finite values used to be accepted wherever they blew up the physics: a 1e160 m/s current gave 24
NaN observation entries, an EE offset of -1e300 m an infinite distance, an OU correlation time
below the env step an exploding current. Each is now a ValueError naming the option and its range,
raised before anything is drawn; the values inside the ranges give finite episodes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from uvms_gym.envs.valve_turn import ValveTurnEnv
from uvms_gym.envs.valve_turn_v1 import ValveTurnV1Env

MAX_CURRENT = 5.0  # m/s (uvms_gym.envs.valve_task.MAX_CURRENT)


@pytest.fixture(scope="module")
def v1():
    e = ValveTurnV1Env()  # set-point mode
    yield e
    e.close()


def _finite_rollout(env, options, steps=40, seed=0):
    obs, info = env.reset(seed=seed, options=options)
    assert np.all(np.isfinite(obs)) and math.isfinite(info["ee_distance"])
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, reward, term, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        assert np.all(np.isfinite(obs)) and math.isfinite(reward)
        assert np.all(np.isfinite(env.sim.data.qpos)) and np.all(np.isfinite(env.sim.data.qvel))
        if term:
            break


@pytest.mark.parametrize(
    "options, match",
    [
        ({"current": [1e160, 0.0, 0.0]}, r"options\['current'\]: expected a current of at most 5 m/s"),
        ({"current": [0.0, -4.0, 4.0]}, r"options\['current'\]: .*at most 5 m/s, got 5.65"),
        ({"ee_offset": [-1e300, 0.0, 0.0]}, r"options\['ee_offset'\]: the EE start .* workspace box: x in \[-4"),
        ({"ee_offset": [0.0, 3.5, 0.0]}, r"options\['ee_offset'\]: .* y in \[-3, 3\]"),
        ({"ee_offset": [0.0, 0.0, 1e30]}, r"options\['ee_offset'\]"),
        ({"target_angle": 1e300}, r"options\['target_angle'\]: expected a number in \[-12.56"),
    ],
)
def test_out_of_range_reset_options_are_refused(v1, options, match):
    with pytest.raises(ValueError, match=match):
        v1.reset(seed=0, options=options)


def test_a_refused_reset_draws_nothing(v1):
    """The options are checked before the episode's draws: a refused reset leaves the env's stream alone."""
    ref = ValveTurnV1Env()
    ref.reset(seed=5)
    want, _ = ref.reset()
    v1.reset(seed=5)
    for bad in ({"current": [9.0, 0.0, 0.0]}, {"ee_offset": [0.1, np.nan, 0.0]}, {"target_angle": 20.0}):
        with pytest.raises(ValueError, match="options"):
            v1.reset(options={"current": [0.1, 0.0, 0.0], **bad})
    got, _ = v1.reset()
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize(
    "options",
    [
        {"current": [MAX_CURRENT, 0.0, 0.0]},  # the bound itself, into the panel
        {"current": [-MAX_CURRENT, 0.0, 0.0]},
        {"current": [0.0, 3.0, -4.0]},  # |c| = 5 exactly
        {"ee_offset": [-4.0, 0.0, 0.0]},  # the workspace corner behind the handle
        {"ee_offset": [-0.2, 3.0, 1.7]},
        {"target_angle": -4 * math.pi},
    ],
)
def test_options_at_their_bounds_give_finite_episodes(v1, options):
    _finite_rollout(v1, options)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"current_speed": (0.0, 1e160)}, r"current_speed: expected \(low, high\) with 0 <= low <= high <= 5 m/s"),
        ({"current_speed": (5.5, 6.0)}, "current_speed"),
        ({"current_sigma": 1e160}, r"current_sigma: expected a number in \[0, 1\]"),
        ({"current_tau": 1e-9}, r"current_tau: expected at least the env step \(0.04 s"),
        ({"current_tau": 0.01, "frame_skip": 10}, r"current_tau: expected at least the env step \(0.02 s"),
        ({"workspace": ((-1e300, 0.15), (-3, 3), (-2.5, 1.7))}, r"workspace: expected bounds within \+-100 m"),
        ({"turn_weight": 1e308}, r"turn_weight: expected a number in \[0, 1e\+06\]"),
        ({"success_bonus": 1e300}, "success_bonus"),
    ],
)
@pytest.mark.parametrize("cls", [ValveTurnEnv, ValveTurnV1Env])
def test_out_of_range_arguments_are_refused(cls, kwargs, match):
    with pytest.raises(ValueError, match=match):
        cls(**kwargs)


def test_arguments_at_their_bounds_give_finite_episodes():
    e = ValveTurnEnv(current_speed=(MAX_CURRENT, MAX_CURRENT), current_sigma=1.0, current_tau=0.04)
    for seed in range(3):
        _finite_rollout(e, None, steps=30, seed=seed)
    e.close()


def test_hover_config_bounds_its_weights_and_task_positions(hover_env):
    from uvms_gym.envs.hover_config import HoverConfigEnv

    with pytest.raises(ValueError, match=r"clearance_weight: expected a number in \[0, 1e\+06\]"):
        HoverConfigEnv(clearance_weight=1e308)
    with pytest.raises(ValueError, match=r"options\['pose'\]: the EE position must lie within \+-1000 m"):
        hover_env.reset(seed=0, options={"pose": [1e307, 0.0, 0.0, 0.0, 0.0, 0.0]})
    # At the bound every reward term stays finite (angles of any size are wrapped by the rotation).
    hover_env.reset(seed=0, options={"pose": [-1000.0, 1000.0, 1000.0, 1e300, -1e300, 1e300]})
    _, reward, *_, info = hover_env.step(np.zeros(hover_env.action_space.shape, np.float32))
    assert math.isfinite(reward) and all(math.isfinite(v) for k, v in info.items() if k.startswith("reward_"))
