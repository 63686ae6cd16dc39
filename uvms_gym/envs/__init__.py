"""Gymnasium environments of uvms_gym, registered on import.

* ``uvms_gym/HoverConfig-v1`` (:class:`HoverConfigEnv`; v0 lets the arm through the panel): the one-step warm-start learning
  problem: pick a hovering configuration for a desired EE pose; reward = wrench margin minus
  penalties; ``info["x0"]`` seeds :meth:`uvms_gym.optim.HoverProblem.solve`.
* ``uvms_gym/ValveTurn-v1`` (:class:`ValveTurnV1Env`; v0, :class:`ValveTurnEnv`, pays an agent
  for crashing and hides the set-point): MuJoCo dynamics: reach, grasp and turn the panel's
  T-bar valve against a water current (1000 steps per episode, the TimeLimit of the registration).
* ``uvms_gym/ValveTurn-v2`` (:class:`ValveTurnV2Env`): v1 with the set-point controller's gains
  from the spec (PID by pole placement, anti-windup), for platforms of any size.

Example::

    import gymnasium as gym
    import uvms_gym.envs  # registers the ids

    env = gym.make("uvms_gym/ValveTurn-v1")  # set-point control
"""

from __future__ import annotations

from typing import Any

import gymnasium

__all__ = ["HoverConfigEnv", "ValveTurnEnv", "ValveTurnV1Env", "ValveTurnV2Env", "register_envs", "ENV_IDS"]

ENV_IDS = (
    "uvms_gym/HoverConfig-v0",
    "uvms_gym/HoverConfig-v1",
    "uvms_gym/ValveTurn-v0",
    "uvms_gym/ValveTurn-v1",
    "uvms_gym/ValveTurn-v2",
)

_REGISTRATIONS: dict[str, dict[str, Any]] = {
    # v0 is kept as it was (the arm may pass through the panel unpenalised) for reproducibility.
    "uvms_gym/HoverConfig-v0": {
        "entry_point": "uvms_gym.envs.hover_config:HoverConfigEnv",
        "kwargs": {"arm_panel": False},
    },
    "uvms_gym/HoverConfig-v1": {"entry_point": "uvms_gym.envs.hover_config:HoverConfigEnv"},
    # v0 is kept as it was (its reward pays for crashing) for reproducibility.
    "uvms_gym/ValveTurn-v0": {"entry_point": "uvms_gym.envs.valve_turn:ValveTurnEnv", "max_episode_steps": 1000},
    # max_episode_steps is valve_turn_v1.HORIZON (not imported here: registering must not import MuJoCo).
    "uvms_gym/ValveTurn-v1": {"entry_point": "uvms_gym.envs.valve_turn_v1:ValveTurnV1Env", "max_episode_steps": 1000},
    # v2: v1 with the set-point gains from the spec (PID, anti-windup) and the integral observed.
    "uvms_gym/ValveTurn-v2": {"entry_point": "uvms_gym.envs.valve_turn_v2:ValveTurnV2Env", "max_episode_steps": 1000},
}


def register_envs() -> None:
    """Register the environments with Gymnasium; ids already in the registry are left alone."""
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
    if name == "ValveTurnV1Env":
        from .valve_turn_v1 import ValveTurnV1Env

        return ValveTurnV1Env
    if name == "ValveTurnV2Env":
        from .valve_turn_v2 import ValveTurnV2Env

        return ValveTurnV2Env
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
