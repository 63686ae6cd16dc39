"""Golden digests: every registered env steps bit-identically to the recorded rollouts.

Each env is rolled out with fixed seeds and fixed actions; the SHA-256 of the observations,
rewards, termination flags and the physics-bearing info entries is compared with a digest
recorded from the code before the envs' input checks were added. A change in the dynamics,
the reward, the observation or the random-number stream shows up here as a different digest.

The digests are of IEEE doubles, so they hold on the platform they were recorded on (x86-64
Linux wheels of MuJoCo / NumPy / Pinocchio); regenerate them with ``python -m
tests.envs.test_golden`` only when a change of the dynamics is intended (with a version bump).
"""

from __future__ import annotations

import hashlib

import gymnasium as gym
import numpy as np
import pytest

import uvms_gym.envs  # noqa: F401  (registers the ids)

GOLDEN = {
    "uvms_gym/HoverConfig-v0": "e1e5863effaa34f59eac92e96b35c283fb9a4c6b99f27474fdd888d1d8c49262",
    "uvms_gym/HoverConfig-v1": "4d630fb6179bbc3f6caf477f46a9b5143ab5b0f071885a398cc60855aecd4dff",
    "uvms_gym/ValveTurn-v0": "f6bd24669e35771f31b4e0d0ae71c3bb09968f76f976a1f8263fc85578ad1572",
    "uvms_gym/ValveTurn-v0/setpoint": "90edae9c54ba1b3c83ddf94d18de9e940209e5b88263d40913a6f4a105458cc1",
    "uvms_gym/ValveTurn-v1": "26cb20b1122617a3e5cd922cd31e43f7a195c518e982d14009d0a60f3271fe69",
    "uvms_gym/ValveTurn-v1/setpoint/bluerov2_heavy_alpha5": "c15989e73b51b8e2a6c4a4a602f273d6da991d518f7e1d81266e7581660cc381",
    "uvms_gym/ValveTurn-v1/torque": "ddea452e907b3dfaf92826f0756ff013b0cabb68ec41442c4941a58787047610",
    "uvms_gym/ValveTurn-v2": "b53c6e22c51f65590a142bb76076bf879b7458104f0042f1c22444c59216c53d",
    "uvms_gym/ValveTurn-v2/setpoint/bluerov2_heavy_alpha5": "3acd7a838d0ee859e76e6218c35d3d62f1bea37b4502558dc1598e96c3acd438",
}

HOVER_EPISODES = 25  # one step each
VALVE_STEPS = 50


def _feed(h, *arrays) -> None:
    for a in arrays:
        h.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())


def rollout_digest(key: str) -> str:
    """SHA-256 of a fixed-seed, fixed-action rollout of the env named by ``key`` (id[/control[/platform]])."""
    parts = key.split("/")
    env_id = "/".join(parts[:2])
    kwargs = {"control": parts[2]} if len(parts) > 2 else {}
    if len(parts) > 3:  # another shipped platform in its own scene (its scaled set-point gains)
        kwargs |= {"spec": parts[3], "scene": parts[3]}
    env = gym.make(env_id, **kwargs)
    rng = np.random.default_rng(1234)
    h = hashlib.sha256()
    try:
        if "HoverConfig" in env_id:
            near_panel = {"pose": [0.14, 0.0, 0.0, 0.0, 0.0, 0.0], "w": 0.5}  # the arm may pass the panel (v0 != v1)
            for k in range(HOVER_EPISODES):
                obs, _ = env.reset(seed=k, options=near_panel if k % 3 == 2 else None)
                _feed(h, obs)
                obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
                _feed(
                    h,
                    obs,
                    [reward, term, trunc],
                    info["x0"],
                    info["margin"],
                    info["clearance_violation"],
                    info["arm_panel_violation"],
                )
        else:
            seed = 7
            obs, _ = env.reset(seed=seed)
            _feed(h, obs)
            for _ in range(VALVE_STEPS):
                action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
                obs, reward, term, trunc, info = env.step(action)
                _feed(h, obs, [reward, term, trunc], info["ctrl"], info["current"], info["valve_angle"])
                if term or trunc:
                    seed += 1
                    obs, _ = env.reset(seed=seed)
                    _feed(h, obs)
            u = env.unwrapped
            _feed(h, u.sim.data.qpos, u.sim.data.qvel)
    finally:
        env.close()
    return h.hexdigest()


@pytest.mark.parametrize("key", sorted(GOLDEN))
def test_registered_envs_step_bit_identically(key):
    assert rollout_digest(key) == GOLDEN[key], f"{key}: the dynamics, reward or observation changed"


if __name__ == "__main__":  # print the digests of the current code
    for k in sorted(GOLDEN):
        print(f'    "{k}": "{rollout_digest(k)}",')
