"""The scripted ValveTurn-v1 expert: its demonstrations and episodes succeed, on both platforms."""

import gymnasium as gym
import pytest

import uvms_gym.envs  # noqa: F401
from uvms_gym.train.expert import collect_demos, make_expert
from uvms_gym.train.rl import evaluate


def test_expert_demos_succeed():
    d = collect_demos("uvms_gym/ValveTurn-v1", 2, seed=50)
    assert d["success"].all() and d["obs"].shape[1] == 42 and d["action"].shape[1] == 8
    assert len(d["obs"]) == len(d["action"]) == len(d["next_obs"]) and d["done"].sum() == 2


def test_expert_refuses_an_env_without_the_setpoint_observation():
    with pytest.raises(ValueError, match="env: the expert needs ValveTurn-v1 in set-point mode"):
        make_expert(gym.make("uvms_gym/ValveTurn-v1", control="torque"))


def test_expert_evaluation_succeeds():
    out = evaluate("expert", episodes=3, seed=7)
    assert out["success_rate"] == 1.0 and out["mean_return"] > 20


@pytest.mark.parametrize("scene", ["bluerov2_heavy_alpha5", "valve_panel"])
def test_expert_turns_the_valve_on_the_second_platform(scene):
    """Its wrist turns the valve the other way round (turn_sign -1) and its roll is actuated."""
    kwargs = {"spec": "bluerov2_heavy_alpha5", "scene": scene}
    assert make_expert(gym.make("uvms_gym/ValveTurn-v1", **kwargs).unwrapped).turn_sign == -1.0
    out = evaluate("expert", episodes=3, seed=7, env_kwargs=kwargs)
    assert out["success_rate"] == 1.0 and out["mean_return"] > 20
