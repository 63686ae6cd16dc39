"""Reinforcement learning on ValveTurn-v1: the scripted expert, SB3 training, evaluation and pickle-free export.

* :class:`SetpointExpert`: the documented expert interface (``expert(obs) -> action`` in the
  env's action space, built from the env's static parameters, reading nothing but the
  observation), implemented for ValveTurn-v1's set-point mode. That a policy of the observation
  alone succeeds is the v1 observation's Markov property in practice.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["SetpointExpert", "make_expert"]


class SetpointExpert:
    """Reach, grasp, turn from the ValveTurn-v1 set-point observation alone (layout in ``ValveTurnV1Env``).

    Not grasped: move the position set-point to vehicle + (handle - EE), the EE then lands on the
    handle; grasped: hold the position and lead the last joint's set-point ``turn_margin`` rad
    past the remaining valve-angle error (the gripper's last joint turns the valve). The yaw
    set-point is pulled back to the current yaw. Any n joints.
    """

    def __init__(self, env, turn_margin: float = 0.1):
        u = env.unwrapped
        if getattr(u, "control", None) != "setpoint" or getattr(getattr(u, "task", None), "version", 0) < 1:
            raise ValueError("env: the expert needs ValveTurn-v1 in set-point mode (the set-point offset is observed)")
        n = u.n
        self.n, self.step = n, u.controller.step_size.copy()
        self.q_range = u.task.q_hi - u.task.q_lo
        self.sp_scale = np.array([u.task.SP_POS_SCALE] * 3 + [u.task.SP_YAW_SCALE])
        self.i_he = 15 + 2 * n  # handle minus EE; then valve sin, cos, rate, angle error, grasp flag
        self.i_sp = self.i_he + 8  # set-point offset (4 + n)
        self.turn_margin = float(turn_margin)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)
        n, i_he, i_sp = self.n, self.i_he, self.i_sp
        a = np.zeros(4 + n)
        off = obs[i_sp : i_sp + 4] * self.sp_scale
        off_q = obs[i_sp + 4 : i_sp + 4 + n] * self.q_range
        if obs[i_he + 7] < 0.5:
            a[:3] = (obs[i_he : i_he + 3] - off[:3]) / self.step[:3]
        else:
            e = obs[i_he + 6] * math.pi
            a[:3] = -off[:3] / self.step[:3]
            a[3 + n] = (e + math.copysign(self.turn_margin, e) - off_q[-1]) / self.step[3 + n]
        a[3] = -off[3] / self.step[3]
        return np.clip(a, -1.0, 1.0).astype(np.float32)


def make_expert(env) -> SetpointExpert:
    """The closed-loop expert for ``env`` (raises ValueError naming ``env`` when there is none for it)."""
    return SetpointExpert(env)
