"""Gymnasium environments of uvms_gym, registered on import.

* ``uvms_gym/HoverConfig-v1`` (:class:`HoverConfigEnv`; v0 lets the arm through the panel): the one-step warm-start learning
  problem: pick a hovering configuration for a desired EE pose; reward = wrench margin minus
  penalties; ``info["x0"]`` seeds :meth:`uvms_gym.optim.HoverProblem.solve`.
* ``uvms_gym/ValveTurn-v0`` (:class:`ValveTurnEnv`): MuJoCo dynamics: reach, grasp and turn
  the panel's T-bar valve against a water current (1000 steps per episode).

Example::

    import gymnasium as gym
    import uvms_gym.envs  # registers the ids

    env = gym.make("uvms_gym/ValveTurn-v0", control="setpoint")
"""

from __future__ import annotations

import gymnasium

__all__ = ["HoverConfigEnv", "ValveTurnEnv", "register_envs", "ENV_IDS"]

ENV_IDS = ("uvms_gym/HoverConfig-v0", "uvms_gym/HoverConfig-v1", "uvms_gym/ValveTurn-v0")

_REGISTRATIONS = {
    # v0 is kept as it was (the arm may pass through the panel unpenalised) for reproducibility.
    "uvms_gym/HoverConfig-v0": {
        "entry_point": "uvms_gym.envs.hover_config:HoverConfigEnv",
        "kwargs": {"arm_panel": False},
    },
    "uvms_gym/HoverConfig-v1": {"entry_point": "uvms_gym.envs.hover_config:HoverConfigEnv"},
    "uvms_gym/ValveTurn-v0": {"entry_point": "uvms_gym.envs.valve_turn:ValveTurnEnv", "max_episode_steps": 1000},
}


def register_envs() -> None:
    """Register both environments with Gymnasium; ids already in the registry are left alone."""
    for env_id, kwargs in _REGISTRATIONS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, **kwargs)


register_envs()


def __getattr__(name: str):
    # Lazy class access: ``import uvms_gym.envs`` only registers, it does not import MuJoCo or CasADi.
    if name == "HoverConfigEnv":
        from .hover_config import HoverConfigEnv

        return HoverConfigEnv
    if name == "ValveTurnEnv":
        from .valve_turn import ValveTurnEnv

        return ValveTurnEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
