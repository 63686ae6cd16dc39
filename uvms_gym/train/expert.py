"""The scripted ValveTurn-v1 expert and its demonstrations.

:class:`SetpointExpert` is the documented expert interface (``expert(obs) -> action`` in the
env's action space, built from the env's static parameters, reading nothing but the
observation), implemented for ValveTurn-v1's set-point mode. That a policy of the observation
alone succeeds is the v1 observation's Markov property in practice. :func:`collect_demos` records
its episodes as transitions for behaviour cloning and replay buffers.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..errors import UserInputError

if TYPE_CHECKING:
    import gymnasium as gym

__all__ = ["SetpointExpert", "make_expert", "collect_demos"]


class SetpointExpert:
    """Reach, grasp, turn from the ValveTurn-v1 set-point observation alone (read by name: ``observation_structure``).

    Not grasped: move the position set-point to vehicle + (handle - EE), the EE then lands on the
    handle; grasped: hold the position and lead the last joint's set-point ``turn_margin`` rad
    past the remaining valve-angle error (the gripper's last joint turns the valve, in the
    direction given by its axis against the valve's hinge at the start configuration: +1 on the
    Girona500, -1 on the BlueROV2's Alpha 5). The yaw set-point is pulled back to the current
    yaw. Any n joints.
    """

    def __init__(self, env: gym.Env, turn_margin: float = 0.1):
        u = env.unwrapped
        if getattr(u, "control", None) != "setpoint" or getattr(getattr(u, "task", None), "version", 0) < 1:
            raise UserInputError(
                "env: the expert needs ValveTurn-v1 in set-point mode (the set-point offset is observed)"
            )
        n = u.n
        self.n, self.step = n, u.controller.step_size.copy()
        self.q_range = u.task.q_hi - u.task.q_lo
        self.sp_scale = np.array([u.task.SP_POS_SCALE] * 3 + [u.task.SP_YAW_SCALE])
        part = u.task.observation_structure  # name -> slice of the observation
        self.handle_minus_ee, self.grasp = part["handle_minus_ee"], part["grasp"].start
        self.angle_error = part["angle_error"].start
        self.sp_offset = (part["position_setpoint_offset"], part["yaw_setpoint_offset"])  # (x, y, z), yaw
        self.joint_sp_offset = part["joint_setpoint_offsets"]
        self.turn_margin = float(turn_margin)
        self.turn_sign = _turn_sign(u)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)
        n = self.n
        a = np.zeros(4 + n)
        off = np.concatenate([obs[s] for s in self.sp_offset]) * self.sp_scale
        off_q = obs[self.joint_sp_offset] * self.q_range
        if obs[self.grasp] < 0.5:
            a[:3] = (obs[self.handle_minus_ee] - off[:3]) / self.step[:3]
        else:
            e = obs[self.angle_error] * math.pi
            a[:3] = -off[:3] / self.step[:3]
            lead = self.turn_sign * (e + math.copysign(self.turn_margin, e))
            a[3 + n] = (lead - off_q[-1]) / self.step[3 + n]
        a[3] = -off[3] / self.step[3]
        return np.clip(a, -1.0, 1.0).astype(np.float32)


def _turn_sign(env) -> float:
    """+1 when turning the last joint positively turns the valve positively (axes aligned at the
    task's start configuration), else -1."""
    import mujoco

    sim, task = env.sim, env.task
    m = sim.model
    d = mujoco.MjData(m)  # a scratch copy: the env's own state is not touched
    d.qpos[:] = sim.data.qpos
    d.qpos[sim.qpos_joints] = task.start_q
    yaw = task.start_eta[5]  # level at the start yaw; only the axes' directions matter
    d.qpos[sim.qpos_vehicle + 3 : sim.qpos_vehicle + 7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    mujoco.mj_kinematics(m, d)
    last = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"joint{env.n}")
    valve = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "valve")
    return 1.0 if float(d.xaxis[last] @ d.xaxis[valve]) >= 0.0 else -1.0


def make_expert(env: gym.Env) -> SetpointExpert:
    """The closed-loop expert for ``env`` (raises UserInputError naming ``env`` when there is none for it)."""
    return SetpointExpert(env)


def collect_demos(env_id: str, episodes: int, seed: int, env_kwargs: dict | None = None) -> dict[str, np.ndarray]:
    """``episodes`` expert episodes (seeds ``seed``, ``seed + 1``, ...): transitions and per-episode success."""
    import gymnasium as gym

    env = gym.make(env_id, **(env_kwargs or {}))
    expert = make_expert(env)
    cols: dict[str, list] = {k: [] for k in ("obs", "action", "reward", "next_obs", "done")}
    successes = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        while True:
            a = expert(obs)
            nxt, r, term, trunc, info = env.step(a)
            for k, v in zip(cols, (obs, a, r, nxt, term), strict=True):
                cols[k].append(v)
            obs = nxt
            if term or trunc:
                successes.append(bool(info["is_success"]))
                break
    env.close()
    out = {k: np.asarray(v, dtype=np.float32) for k, v in cols.items()}
    out["success"] = np.asarray(successes)
    return out
