"""ValveTurn-v0: spaces, determinism, robustness, physics of the grasp and the controller, rendering."""

import math
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import uvms_gym.envs  # noqa: F401  (registers the ids)
from uvms_gym.envs._valve_sim import ValveSim
from uvms_gym.envs.valve_turn import DEFAULT_START, ValveTurnEnv

from .helpers import assert_finite_info

ENV_ID = "uvms_gym/ValveTurn-v0"


def scripted(obs, info, env):
    """Set-point policy: move the vehicle so the EE reaches the handle, then turn the wrist (q4)."""
    a = np.zeros(env.action_space.shape, dtype=np.float32)
    step = env.unwrapped.controller.step_size
    if not info["grasped"]:
        eta = env.unwrapped.sim.state()[0]
        want = eta[:3] + obs[env.unwrapped.observation_structure["handle_minus_ee"]]
        a[:3] = np.clip((want - info["setpoint"][:3]) / step[:3], -1, 1)
    else:
        a[7] = np.clip((info["target_angle"] + 0.1 - info["setpoint"][7]) / step[7], -1, 1)
    return a


def test_spaces(torque_env, setpoint_env):
    for e, nact in ((torque_env, 9), (setpoint_env, 8)):
        assert e.action_space.shape == (nact,) and e.observation_space.shape == (34,)
        for space in (e.action_space, e.observation_space):
            assert space.dtype == np.float32
            assert np.all(space.low == -1) and np.all(space.high == 1)
    assert torque_env.metadata["render_fps"] == 25 and torque_env.dt == pytest.approx(0.04)


def test_start_state_near_the_handle(setpoint_env):
    dists = []
    for seed in range(20):
        obs, info = setpoint_env.reset(seed=seed)
        assert obs in setpoint_env.observation_space
        dists.append(info["ee_distance"])
        assert not info["grasped"] and info["valve_angle"] == 0.0
        eta, q, zeta = setpoint_env.sim.state()
        assert abs(eta[3]) < 1e-9 and abs(eta[4]) < 1e-9 and np.all(zeta == 0)
        assert np.all(q >= setpoint_env.spec_uvms.arm.joint_lower) and np.all(
            q <= setpoint_env.spec_uvms.arm.joint_upper
        )
    assert min(dists) >= 0.1 - 1e-9 and max(dists) <= 0.3 + 1e-9 and np.std(dists) > 0.02


def test_default_start_is_a_hover_optimum(spec):
    """A verified local optimum at pose 0: a solve started there stays there (the cold start may find another)."""
    from uvms_gym.optim import HoverProblem

    problem = HoverProblem(spec)
    eta, q = DEFAULT_START["girona500_arm5e"]
    sol = problem.solve(np.zeros(6), start=problem.pack(eta, q), w=0.9)
    assert sol.success and np.allclose(sol.eta, eta, atol=1e-6) and np.allclose(sol.q, q, atol=1e-6)


def _random_steps(env, n, seed, scale=1.0):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    episodes = 0
    for k in range(n):
        a = (scale * rng.uniform(-1.0, 1.0, env.action_space.shape)).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        assert obs in env.observation_space and np.all(np.isfinite(obs)), k
        assert math.isfinite(r), k
        if k % 97 == 0:
            assert_finite_info(info)
        if term or trunc or k % 1000 == 999:  # also stand in for the TimeLimit
            obs, _ = env.reset()
            episodes += 1
    return episodes


def test_random_torque_steps_stay_finite(torque_env):
    assert _random_steps(torque_env, 1500, seed=0) >= 2  # full random thrust ends episodes within ~100 steps


def test_random_setpoint_steps_stay_finite(setpoint_env):
    _random_steps(setpoint_env, 1500, seed=1)


@pytest.mark.slow
def test_ten_thousand_random_torque_steps_stay_finite(torque_env):
    assert _random_steps(torque_env, 10_000, seed=0) >= 10


@pytest.mark.slow
def test_ten_thousand_random_setpoint_steps_stay_finite(setpoint_env):
    _random_steps(setpoint_env, 10_000, seed=1)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"target": 1.0}, r"options: unknown key\(s\) \['target'\]"),
        ({"current": [0.1, 0.0]}, r"options\['current'\]: expected shape \(3,\)"),
        ({"ee_offset": [0.1, np.nan, 0.0]}, r"options\['ee_offset'\]: non-finite"),
        ({"target_angle": "a"}, r"options\['target_angle'\]"),
    ],
)
def test_bad_options_raise(torque_env, options, match):
    with pytest.raises(ValueError, match=match):
        torque_env.reset(options=options)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"control": "velocity"}, "control: expected"),
        ({"frame_skip": 0}, "frame_skip"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"current_speed": (0.3, 0.1)}, "current_speed"),
        ({"turn_weight": -1.0}, "turn_weight"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ValveTurnEnv(**kwargs)


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        ValveTurnEnv().step(np.zeros(9))


# ------------------------------------------------------------------------------------ physics


def _reference_qfrc(sim, d):
    """Hydrostatics and damping written out with mj_applyFT at the CBs and the {V} origin (a reference)."""
    m, spec = sim.model, sim.spec
    qfrc = np.zeros(m.nv)
    rho_g = spec.fluid.rho * spec.fluid.g
    for body, vol, site in sim._buoyant:
        mujoco.mj_applyFT(m, d, np.array([0, 0, -rho_g * vol]), np.zeros(3), d.site_xpos[site].copy(), body, qfrc)
    vs, veh, vd = spec.vehicle, sim._vehicle, sim._vd
    R = d.xmat[veh].reshape(3, 3)
    nu_r = np.concatenate([R.T @ (d.qvel[vd : vd + 3] - sim.current), d.qvel[vd + 3 : vd + 6]])
    tau = -(vs.linear_damping + vs.quadratic_damping * np.abs(nu_r)) * nu_r
    mujoco.mj_applyFT(m, d, R @ tau[:3], R @ tau[3:], d.xpos[veh].copy(), veh, qfrc)
    return qfrc


def test_applied_forces_equal_a_plain_reference(spec):
    # MujocoModel applies hydrostatics and damping through xfrc_applied at each CoM with constant
    # parts precomputed; the same forces as generalized forces at the CBs and the {V} origin.
    sim = ValveSim(spec)
    rng = np.random.default_rng(0)
    for _ in range(10):
        eta = np.array([*rng.uniform([-3, -1, -1], [-1, 1, 1]), *rng.uniform(-0.4, 0.4, 2), rng.uniform(-3, 3)])
        q = rng.uniform(spec.arm.joint_lower, spec.arm.joint_upper)
        sim.current = rng.normal(size=3) * 0.3
        ctrl = rng.uniform(sim.ctrl_lo, sim.ctrl_hi)
        sim.set_state(eta, q, rng.normal(size=10) * 0.5)
        sim.accelerations(ctrl)
        fast = sim.data.qacc.copy()
        d = sim.data
        mujoco.mj_fwdPosition(sim.model, d)
        d.xfrc_applied[:] = 0.0
        d.qfrc_applied[:] = _reference_qfrc(sim, d)
        mujoco.mj_forward(sim.model, d)
        assert np.allclose(d.qacc, fast, atol=1e-9)
        g, R = sim.restoring_now()
        eta_now, q_now, _ = sim.state()
        assert np.allclose(g, sim.restoring(eta_now, q_now), atol=1e-9)


def test_step_and_advance_agree(spec):
    a, b = ValveSim(spec), ValveSim(spec)
    eta, q = DEFAULT_START["girona500_arm5e"]
    for sim in (a, b):
        sim.current = [0.1, -0.2, 0.05]
        sim.set_state(eta, q, np.full(10, 0.1))
    ctrl = np.linspace(-20, 20, a.nu)
    a.step(ctrl, n_steps=30)
    b.advance(ctrl, 30)
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    a.step(ctrl, ee_wrench=np.zeros(6), n_steps=5)  # the EE-wrench path, at zero wrench: the same physics
    b.advance(ctrl, 5)
    np.testing.assert_allclose(a.data.qpos, b.data.qpos, atol=1e-12)


def test_grasp_weld_attaches_without_a_snap(spec):
    sim = ValveSim(spec)
    eta, q = DEFAULT_START["girona500_arm5e"]
    sim.set_state(eta + np.array([-0.02, 0.01, 0.0, 0.0, 0.0, 0.05]), q)
    assert not sim.grasped
    sim.attach()
    mujoco.mj_forward(sim.model, sim.data)
    rows = sim.data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    assert rows.sum() == 6 and np.abs(sim.data.efc_pos[rows]).max() < 1e-12
    sim.release()
    assert not sim.grasped


def test_setpoint_controller_holds_against_the_current():
    e = ValveTurnEnv(control="setpoint", current_speed=(0.2, 0.2))
    obs, info = e.reset(seed=5)
    eta0 = e.sim.state()[0]
    for _ in range(100):  # 4 s
        obs, r, term, trunc, info = e.step(np.zeros(8, dtype=np.float32))
        assert not term
    eta = e.sim.state()[0]
    assert np.linalg.norm(eta[:3] - eta0[:3]) < 0.05 and abs(eta[5] - eta0[5]) < 0.05
    assert abs(eta[3]) < 0.05 and abs(eta[4]) < 0.05
    assert np.linalg.norm(info["current"]) > 0.1


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_scripted_reach_grasp_and_turn_succeeds(setpoint_env, seed):
    obs, info = setpoint_env.reset(seed=seed)
    total, grasp_rewards = 0.0, 0.0
    for _ in range(400):
        obs, r, term, trunc, info = setpoint_env.step(scripted(obs, info, setpoint_env))
        total += r
        grasp_rewards += info["reward_grasp"]
        if term:
            break
    assert info["success"] and not info["collision"] and info["grasped"]
    assert abs(info["valve_angle"] - info["target_angle"]) <= setpoint_env.angle_tolerance
    assert grasp_rewards == setpoint_env.weights["grasp_bonus"]
    assert info["reward_success"] == setpoint_env.weights["success_bonus"]


def test_reward_terms_sum(setpoint_env):
    obs, info = setpoint_env.reset(seed=1)
    for _ in range(30):
        obs, r, term, trunc, info = setpoint_env.step(scripted(obs, info, setpoint_env))
        keys = [k for k in info if k.startswith("reward_")]
        assert len(keys) == 7 and r == pytest.approx(sum(info[k] for k in keys))
        assert info["reward_distance"] == pytest.approx(-info["ee_distance"])


def test_effort_and_saturation(torque_env):
    for sign in (1.0, -1.0):
        torque_env.reset(seed=0)
        _, _, _, _, info = torque_env.step(np.full(9, sign, dtype=np.float32))
        assert info["effort"] == pytest.approx(1.0) and info["saturation"] == 1.0
        assert np.allclose(info["ctrl"], torque_env.sim.ctrl_hi if sign > 0 else torque_env.sim.ctrl_lo)
    torque_env.reset(seed=0)
    _, _, _, _, info = torque_env.step(np.full(9, -0.5, dtype=np.float32))
    assert info["effort"] == pytest.approx(0.25) and info["saturation"] == 0.0
    assert info["reward_effort"] == pytest.approx(-0.25 * torque_env.weights["effort_weight"])


def test_hull_collision_terminates(torque_env):
    torque_env.reset(seed=0)
    eta, q, _ = torque_env.sim.state()
    torque_env.sim.set_state(np.array([-0.55, 0.5, 0.0, 0.0, 0.0, 0.0]), q)  # the hull's nose inside the panel
    obs, r, term, trunc, info = torque_env.step(np.zeros(9, dtype=np.float32))
    assert term and info["collision"] and info["reward_failure"] < 0 and obs in torque_env.observation_space


def test_leaving_the_workspace_terminates(torque_env):
    torque_env.reset(seed=0)
    _, q, _ = torque_env.sim.state()
    torque_env.sim.set_state(np.array([-3.99, 0.0, 0.0, 0.0, 0.0, 0.0]), q, np.r_[-2.0, np.zeros(9)])
    for _ in range(10):
        _, _, term, _, info = torque_env.step(np.zeros(9, dtype=np.float32))
        if term:
            break
    assert term and info["out_of_workspace"] and not info["success"]


def test_truncation_by_the_registration():
    e = gym.make(ENV_ID, control="setpoint")
    assert e.spec.max_episode_steps == 1000
    e.reset(seed=0)
    for _ in range(1000):
        _, _, term, trunc, _ = e.step(np.zeros(8, dtype=np.float32))
        assert not term
    assert trunc
    e.close()


def test_options_set_target_current_and_offset(torque_env):
    obs, info = torque_env.reset(
        seed=0, options={"target_angle": -1.0, "current": [0.1, 0.0, 0.0], "ee_offset": [-0.2, 0, 0]}
    )
    assert info["target_angle"] == -1.0 and info["ee_distance"] == pytest.approx(0.2, abs=1e-9)
    assert np.allclose(torque_env.sim.current, [0.1, 0, 0], atol=0.2)
    (err,) = obs[torque_env.observation_structure["angle_error"]]
    assert err == pytest.approx(-1.0 / math.pi, abs=1e-6)


# ---------------------------------------------------------------------------------- rendering


def test_the_current_can_be_left_out_of_the_observation():
    e = ValveTurnEnv(observe_current=False)
    assert e.observation_space.shape == (31,)
    a, _ = e.reset(seed=3, options={"current": [0.2, 0.0, 0.0]})
    b, _ = e.reset(seed=3, options={"current": [0.0, -0.3, 0.0]})
    np.testing.assert_array_equal(a, b)  # same state, different currents: the agent cannot tell
    full = ValveTurnEnv()
    c, _ = full.reset(seed=3, options={"current": [0.2, 0.0, 0.0]})
    np.testing.assert_array_equal(c[:31], a)
    obs, *_ = e.step(e.action_space.sample())
    assert e.observation_space.contains(obs)


def test_rgb_array_render():
    e = ValveTurnEnv(render_mode="rgb_array", width=160, height=120)
    e.reset(seed=0)
    img = e.render()
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8 and img.std() > 5
    e.step(np.ones(9, dtype=np.float32))
    assert e.render().shape == (120, 160, 3)
    e.close()
    e.close()


def test_human_render_without_display_raises(monkeypatch):
    import uvms_gym.envs.valve_turn as vt

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(vt.sys, "platform", "linux")
    with pytest.raises(RuntimeError, match="needs a display"):
        ValveTurnEnv(render_mode="human")


def test_make_vec_and_sb3_vec_env():
    from stable_baselines3.common.env_util import make_vec_env

    v = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", control="setpoint")
    obs, _ = v.reset(seed=0)
    assert obs.shape == (2, 34)
    obs, r, term, trunc, info = v.step(np.zeros((2, 8), dtype=np.float32))
    assert r.shape == (2,) and info["valve_angle"].shape == (2,)
    v.close()
    v = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="async")
    v.reset(seed=0)
    v.step(v.action_space.sample())
    v.close()
    venv = make_vec_env(ENV_ID, n_envs=2, seed=0)
    assert venv.reset().shape == (2, 34)
    venv.step(np.zeros((2, 9), dtype=np.float32))
    venv.close()


def test_registration_is_idempotent():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        uvms_gym.envs.register_envs()
        uvms_gym.envs.register_envs()
    assert set(uvms_gym.envs.ENV_IDS) <= set(gym.registry)
    assert "uvms_gym/ValveTurn-v0" in uvms_gym.envs.ENV_IDS and "uvms_gym/ValveTurn-v1" in uvms_gym.envs.ENV_IDS


@pytest.mark.slow
def test_ppo_trains_a_few_thousand_steps():
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(ENV_ID, n_envs=2, seed=0, env_kwargs={"control": "setpoint"})
    model = PPO("MlpPolicy", venv, n_steps=512, batch_size=128, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=2048)
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (2, 8)
    venv.close()


def test_a_spec_that_cannot_hover_at_the_valve_is_a_one_line_value_error(tmp_path):
    """No start configuration: a ValueError naming the spec and the scene (still a RuntimeError too)."""
    from importlib import resources

    text = (resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text()
    text = text.replace('name = "girona500_arm5e"', 'name = "heavy_girona"').replace(
        "volume = 0.147543 ",
        "volume = 0.05 ",  # 950 N net weight against ~200 N of heave thrust
    )
    path = tmp_path / "heavy.toml"
    path.write_text(text)
    with pytest.raises(
        ValueError, match=r"^spec 'heavy_girona': no hovering configuration .* scene 'valve_panel'"
    ) as e:
        ValveTurnEnv(spec=str(path))
    from uvms_gym.envs.valve_turn import StartConfigurationError

    assert isinstance(e.value, StartConfigurationError) and isinstance(e.value, RuntimeError)
    assert "\n" not in str(e.value)
