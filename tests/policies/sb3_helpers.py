"""Tiny SB3 models for the agent-file tests (no training): shared by tests/policies/test_sb3.py and test_agent.py."""

import numpy as np
import torch

ENV = "uvms_gym/ValveTurn-v1"


def tiny_model(algo: str, env, seed: int = 0):
    """A tiny SB3 model (no training); its output layer scaled up so that PPO's clip to the action
    bounds and SAC / TD3's tanh saturation are both exercised."""
    from stable_baselines3 import PPO, SAC, TD3

    cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]
    kw = {"buffer_size": 1} if algo != "ppo" else {}
    model = cls("MlpPolicy", env, policy_kwargs={"net_arch": [16, 16]}, device="cpu", seed=seed, **kw)
    with torch.no_grad():
        out = {"ppo": lambda: model.policy.action_net, "sac": lambda: model.actor.mu, "td3": lambda: model.actor.mu[-2]}
        layer = out[algo]()
        layer.weight.mul_(50.0)
        layer.bias.add_(0.5)
    return model


def observations(n: int = 64) -> np.ndarray:
    return np.random.default_rng(1).uniform(-1, 1, (n, 42)).astype(np.float32)
