"""ValveTurn-v1: no reward for crashing, a Markov set-point observation, is_success, copy and pickle."""

import copy
import math
import pickle
import warnings

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest

import uvms_gym.envs  # noqa: F401  (registers the ids)
from uvms_gym.envs.valve_turn_v1 import HORIZON, ValveTurnV1Env
from uvms_gym.train.expert import SetpointExpert

from .helpers import assert_same

ENV_ID = "uvms_gym/ValveTurn-v1"


@pytest.fixture(scope="module")
def v1():
    e = gym.make(ENV_ID)  # set-point mode, TimeLimit 1000
    yield e
    e.close()


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def test_registration_and_time_limit():
    e = gym.make(ENV_ID)
    assert e.spec.max_episode_steps == HORIZON == 1000
    assert isinstance(e.unwrapped, ValveTurnV1Env) and e.unwrapped.control == "setpoint"
    direct = ValveTurnV1Env()
    assert not isinstance(direct, gym.Wrapper) and direct.spec is None  # no TimeLimit without the registration
    e.close()


@pytest.mark.parametrize(("env_id", "control"), [(ENV_ID, "torque"), ("uvms_gym/ValveTurn-v0", "setpoint")])
def test_checkers_pass_in_the_other_control_mode(env_id, control):
    """The registry test checks each id's default mode; the other one here."""
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    e = gym.make(env_id, control=control).unwrapped  # outside the filter: Gymnasium warns that v1 exists
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(e)
        sb3_check_env(e)
    e.close()


def test_observation_table(v1):
    """Every documented entry is the quantity it names; the set-point is recoverable from the observation."""
    u = v1.unwrapped
    n, sim, task, ctl = u.n, u.sim, u.task, u.controller
    assert u.observation_space.shape == (31 + 2 * (n - 4) + (4 + n) + 3,)
    assert ValveTurnV1Env(control="torque").observation_space.shape == (34 + 2 * (n - 4),)
    assert ValveTurnV1Env(observe_current=False).observation_space.shape == (31 + 2 * (n - 4) + 4 + n,)
    obs, _ = v1.reset(seed=4)
    rng = np.random.default_rng(0)
    part = task.observation_structure
    for k in range(40):
        obs, *_ = v1.step(rng.uniform(-1, 1, 4 + n).astype(np.float32))
        o = {name: obs[s].astype(float) for name, s in part.items()}
        eta, q, zeta = sim.state()
        d = sim.data
        mid, half = task.workspace.mean(axis=1), 0.5 * np.diff(task.workspace, axis=1).ravel()
        np.testing.assert_allclose(o["vehicle_position"], (eta[:3] - mid) / half, atol=1e-6)
        R = d.xmat[sim.body_vehicle].reshape(3, 3)
        yaw = math.atan2(R[1, 0], R[0, 0])
        np.testing.assert_allclose(o["attitude_sincos"][4:], [math.sin(yaw), math.cos(yaw)], atol=1e-6)
        np.testing.assert_allclose(
            o["joint_angles"],
            np.clip((q - (task.q_hi + task.q_lo) / 2) / ((task.q_hi - task.q_lo) / 2), -1, 1),
            atol=1e-6,
        )
        np.testing.assert_allclose(
            o["handle_minus_ee"], np.clip(task.handle - d.site_xpos[sim.site_ee], -1, 1), atol=1e-6
        )
        assert o["angle_error"][0] == pytest.approx((task.target - sim.valve_angle) / math.pi, abs=1e-6)
        assert o["grasp"][0] == float(sim.grasped)
        # The controller's state, from the observation and the configuration.
        sp = ctl.setpoint
        np.testing.assert_allclose(eta[:3] + 0.6 * o["position_setpoint_offset"], sp[:3], atol=1e-6)
        assert _wrap(yaw + o["yaw_setpoint_offset"][0] - sp[3]) == pytest.approx(0.0, abs=1e-6)
        np.testing.assert_allclose(q + o["joint_setpoint_offsets"] * (task.q_hi - task.q_lo), sp[4:], atol=1e-5)
        off = np.concatenate([o["position_setpoint_offset"], o["yaw_setpoint_offset"], o["joint_setpoint_offsets"]])
        assert np.all(np.abs(off) < 1.0), k  # never clipped: the offset is exact
        np.testing.assert_allclose(o["current"], np.clip(2 * R.T @ sim.current, -1, 1), atol=1e-6)


def test_the_observation_determines_the_next_command(v1):
    """Markov for the controller: equal observations give equal actuator commands, whatever the history."""
    u = v1.unwrapped
    v1.reset(seed=2)
    for _ in range(5):
        v1.step(np.full(4 + u.n, 0.7, dtype=np.float32))
    twin = copy.deepcopy(u)
    twin.controller.setpoint = twin.controller.setpoint + 0.05  # same physics, different hidden set-point
    assert not np.array_equal(twin._get_obs(), u._get_obs())  # v1 shows it (v0 does not: below)
    zero = np.zeros(4 + u.n)
    same = copy.deepcopy(u)
    np.testing.assert_array_equal(same.controller.control(zero), u.controller.control(zero))
    v0 = gym.make("uvms_gym/ValveTurn-v0", control="setpoint").unwrapped
    v0.reset(seed=2)
    v0_twin = copy.deepcopy(v0)
    v0_twin.controller.setpoint = v0_twin.controller.setpoint + 0.05
    np.testing.assert_array_equal(v0_twin._get_obs(), v0._get_obs())
    assert not np.array_equal(v0_twin.controller.control(zero), v0.controller.control(zero))


def test_observation_only_expert_succeeds_and_reports_is_success(v1):
    expert = SetpointExpert(v1)
    for seed in (11, 12, 13):
        obs, info = v1.reset(seed=seed)
        assert info["is_success"] is False
        total = 0.0
        for _ in range(HORIZON):
            obs, r, term, trunc, info = v1.step(expert(obs))
            total += r
            assert r == pytest.approx(sum(info[k] for k in v1.unwrapped.task.REWARD_TERMS), abs=1e-12)
            if term or trunc:
                break
        assert term and info["is_success"] is True and info["success"] is True and info["grasped"]
        assert abs(info["valve_angle"] - info["target_angle"]) <= v1.unwrapped.angle_tolerance
        assert total > v1.unwrapped.weights["success_bonus"]


def test_reset_info_has_the_step_keys(v1):
    _, reset_info = v1.reset(seed=0)
    _, _, _, _, step_info = v1.step(v1.action_space.sample())
    assert reset_info.keys() == step_info.keys()
    for k in reset_info:
        assert type(reset_info[k]) is type(step_info[k]), k
    assert all(reset_info[k] == 0.0 for k in v1.unwrapped.task.REWARD_TERMS)


# ------------------------------------------------------------------------------ reward ordering


def _crash_action(name, expert, obs, info, n):
    a = np.zeros(4 + n, dtype=np.float32)
    if name == "ram":  # into the panel
        a[0], a[1] = 1.0, 0.3
    elif name == "dive":  # to the seabed
        a[2] = 1.0
    elif name == "rise":  # out of the top of the workspace
        a[2] = -1.0
    elif name == "flee":  # out of the back of the workspace
        a[0] = -1.0
    elif name == "spin":
        a[0], a[3] = 1.0, 1.0
    elif name == "approach_then_ram":  # collect the distance potential first, then crash
        if info["ee_distance"] > 0.05 and not info["grasped"]:
            return expert(obs)
        a[0], a[1] = 1.0, 1.0
    return a


CRASHES = ("ram", "dive", "rise", "flee", "spin", "approach_then_ram")


def _hold_action(env) -> np.ndarray:
    """Hold the start pose: zero set-point change, or in torque mode the set-point controller's hold command."""
    u = env.unwrapped
    if u.control == "setpoint":
        return np.zeros(env.action_space.shape, dtype=np.float32)
    ctrl = u.controller.control(np.zeros(u.controller.size))
    return np.where(ctrl >= 0, ctrl / u.sim.ctrl_hi, ctrl / -u.sim.ctrl_lo).astype(np.float32)


def _hold_return(env, seed):
    env.reset(seed=seed)
    total = 0.0
    for _ in range(HORIZON):
        _, r, term, trunc, info = env.step(_hold_action(env))
        total += r
        assert not term
    assert trunc
    return total


def _crash_return(env, seed, name, expert):
    obs, info = env.reset(seed=seed)
    start_potential = info.get("potential")
    total = 0.0
    for _ in range(HORIZON):
        obs, r, term, trunc, info = env.step(_crash_action(name, expert, obs, info, env.unwrapped.n))
        total += r
        if term or trunc:
            break
    assert term and (info["collision"] or info["out_of_workspace"]), (name, seed)
    return total, start_potential, info


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_crash_returns_less_than_holding_still(v1, seed):
    u = v1.unwrapped
    expert = SetpointExpert(v1)
    hold = _hold_return(v1, seed)
    for name in CRASHES:
        crash, phi0, info = _crash_return(v1, seed, name, expert)
        assert crash < hold, (name, crash, hold)
        # The return telescopes: Phi_min - Phi(s_0) - failure_penalty - costs, wherever the crash happened.
        costs = 0.0  # effort + saturation are the only non-telescoping terms, and they are <= 0
        assert crash <= u.task.potential_min - phi0 - u.weights["failure_penalty"] + costs + 1e-9, name


def test_torque_mode_bang_bang_crashes_return_less_than_holding():
    e = gym.make(ENV_ID, control="torque")
    hold = _hold_return(e, 5)
    rng = np.random.default_rng(5)
    for trial in range(4):
        e.reset(seed=5)
        total, sign = 0.0, rng.choice([-1.0, 1.0], size=e.action_space.shape)
        for _ in range(HORIZON):
            _, r, term, trunc, info = e.step(sign.astype(np.float32))
            total += r
            if term or trunc:
                break
        assert term and (info["collision"] or info["out_of_workspace"]), trial
        assert total < hold, (trial, total, hold)
    e.close()


def test_v0_pays_for_crashing():
    """The bug v1 fixes: in v0 ramming the panel returns more than holding still (why the tests above can fail)."""
    e = gym.make("uvms_gym/ValveTurn-v0", control="setpoint")
    hold = _hold_return(e, 0)
    obs, info = e.reset(seed=0)
    total = 0.0
    for _ in range(HORIZON):
        obs, r, term, trunc, info = e.step(_crash_action("ram", None, obs, info, e.unwrapped.n))
        total += r
        if term:
            break
    assert info["collision"] and total > hold
    e.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"observe_current": 1}, "observe_current"),
        ({"failure_penalty": 5.0}, "failure_penalty: must exceed 1000"),
        ({"effort_weight": 0.1}, "failure_penalty: must exceed"),
        ({"turn_weight": float("nan")}, "turn_weight"),
        ({"control": "velocity"}, "control"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ValveTurnV1Env(**kwargs)


# --------------------------------------------------------------------------------- copy / pickle


def _steps(env, actions):
    return [env.step(a) for a in actions]


@pytest.mark.parametrize(
    "env_id, control", [(ENV_ID, "setpoint"), (ENV_ID, "torque"), ("uvms_gym/ValveTurn-v0", "setpoint")]
)
def test_copies_and_pickles_step_identically(env_id, control):
    e = gym.make(env_id, control=control).unwrapped
    obs, info = e.reset(seed=7)
    if control == "setpoint" and env_id == ENV_ID:  # copy a grasped env: the weld's pose must travel too
        expert = SetpointExpert(e)
        while not info["grasped"]:
            obs, _, _, _, info = e.step(expert(obs))
    else:
        for _ in range(10):
            e.step(np.full(e.action_space.shape, 0.3, dtype=np.float32))
    blob = pickle.dumps(e)
    assert len(blob) < 50_000  # the spec, the arguments and the MuJoCo state, not the compiled model
    clones = [copy.deepcopy(e), pickle.loads(blob), cloudpickle.loads(cloudpickle.dumps(e))]
    rng = np.random.default_rng(1)
    actions = [rng.uniform(-1, 1, e.action_space.shape).astype(np.float32) for _ in range(60)]
    ref = _steps(e, actions)
    for clone in clones:
        assert clone.sim is not e.sim and clone.controller.sim is clone.sim  # no shared MuJoCo buffers
        for x, y in zip(ref, _steps(clone, actions), strict=True):
            for u, v in zip(x, y, strict=True):
                assert_same(u, v)


def test_a_rendering_env_copies_without_its_renderer():
    e = ValveTurnV1Env(render_mode="rgb_array", width=64, height=48)
    e.reset(seed=0)
    e.render()
    c = copy.deepcopy(e)
    assert c._renderer is None and c.render().shape == (48, 64, 3)
    c.close()
    e.close()


def test_scene_argument_sizes_the_panel_and_survives_pickle():
    import pickle

    env = gym.make("uvms_gym/ValveTurn-v1", spec="bluerov2_heavy_alpha5", scene="bluerov2_heavy_alpha5")
    sim = env.unwrapped.sim
    assert sim.scene.name == "bluerov2_heavy_alpha5"
    env.reset(seed=3)
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    twin = copy.deepcopy(env.unwrapped)
    assert clone.sim.scene == sim.scene == twin.sim.scene
    np.testing.assert_array_equal(clone.controller.kp_q, env.unwrapped.controller.kp_q)  # scaled gains travel
    a = np.full(env.action_space.shape, 0.3, dtype=np.float32)
    for _ in range(5):
        o1, *_ = env.unwrapped.step(a)
        o2, *_ = clone.step(a)
        o3, *_ = twin.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(o1, o3)
    with pytest.raises(ValueError, match="^scene: unknown scene 'nope'"):
        gym.make("uvms_gym/ValveTurn-v1", scene="nope")
