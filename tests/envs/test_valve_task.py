"""ValveTask: the observation's named structure matches the vector the task assembles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uvms_gym.envs.valve_task import ValveTask, ValveTaskV1
from uvms_gym.envs.valve_turn import ValveTurnEnv
from uvms_gym.envs.valve_turn_v1 import ValveTurnV1Env

V0_NAMES = [
    "vehicle_position",
    "attitude_sincos",
    "body_velocity",
    "joint_angles",
    "joint_velocities",
    "handle_minus_ee",
    "valve_angle_sincos_rate",
    "angle_error",
    "grasp",
]
SETPOINT_NAMES = ["position_setpoint_offset", "yaw_setpoint_offset", "joint_setpoint_offsets"]


def _structure(cls: type[ValveTask], n: int, control: str, observe_current: bool) -> dict[str, slice]:
    """The structure of a task with n joints, without building its physics (it depends on n and the options only)."""
    task = object.__new__(cls)
    task.n, task.control, task.observe_current = n, control, observe_current
    fields = task.observation_fields()
    out, start = {}, 0
    for name, size in fields:
        out[name] = slice(start, start + size)
        start += size
    return out


@pytest.mark.parametrize("n", [1, 4, 6])
@pytest.mark.parametrize("cls", [ValveTask, ValveTaskV1])
@pytest.mark.parametrize("control", ["torque", "setpoint"])
@pytest.mark.parametrize("observe_current", [True, False])
def test_the_structure_tiles_the_observation_in_order(n, cls, control, observe_current):
    part = _structure(cls, n, control, observe_current)
    names = V0_NAMES + (SETPOINT_NAMES if cls is ValveTaskV1 and control == "setpoint" else [])
    assert list(part) == names + (["current"] if observe_current else [])
    stops = [0] + [s.stop for s in part.values()]
    assert [s.start for s in part.values()] == stops[:-1]  # contiguous, no gaps
    assert part["joint_angles"].stop - part["joint_angles"].start == n
    size = 23 + 2 * n + (4 + n if "position_setpoint_offset" in part else 0) + (3 if observe_current else 0)
    assert stops[-1] == size


@pytest.mark.parametrize(
    ("cls", "control", "observe_current"),
    [
        (ValveTurnEnv, "torque", True),
        (ValveTurnEnv, "setpoint", False),
        (ValveTurnV1Env, "setpoint", True),
        (ValveTurnV1Env, "torque", False),
    ],
)
def test_each_named_part_holds_its_quantity(cls, control, observe_current):
    env = cls(control=control, observe_current=observe_current)
    try:
        part = env.task.observation_structure
        assert part is env.observation_structure
        assert max(s.stop for s in part.values()) == env.observation_space.shape[0] == env.task.observation_size
        obs, _ = env.reset(seed=3)
        rng = np.random.default_rng(1)
        for _ in range(5):
            obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        sim, task = env.sim, env.task
        o = {name: obs[s].astype(float) for name, s in part.items()}
        R = sim.data.xmat[sim.body_vehicle].reshape(3, 3)
        eta, q, zeta = sim.state()
        np.testing.assert_allclose(o["handle_minus_ee"], task.handle - sim.data.site_xpos[sim.site_ee], atol=1e-6)
        angle = sim.valve_angle
        np.testing.assert_allclose(o["valve_angle_sincos_rate"][:2], [math.sin(angle), math.cos(angle)], atol=1e-6)
        assert o["angle_error"][0] == pytest.approx((task.target - angle) / math.pi, abs=1e-6)
        assert o["grasp"][0] == float(sim.grasped)
        np.testing.assert_allclose(o["body_velocity"], np.clip(zeta[:6], -1, 1), atol=1e-5)
        if observe_current:
            np.testing.assert_allclose(o["current"], np.clip(2 * R.T @ sim.current, -1, 1), atol=1e-6)
        else:
            assert "current" not in part
        if "joint_setpoint_offsets" in part:
            np.testing.assert_allclose(
                q + o["joint_setpoint_offsets"] * (task.q_hi - task.q_lo), env.controller.setpoint[4:], atol=1e-5
            )
    finally:
        env.close()
