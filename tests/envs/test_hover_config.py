"""HoverConfig-v1: spaces, determinism, robustness, the reward's physics and the NLP warm start."""

import math

import gymnasium as gym
import numpy as np
import pytest

import uvms_gym.envs  # noqa: F401  (registers the ids)
from uvms_gym.envs.hover_config import HoverConfigEnv
from uvms_gym.optim.verify import verify_configuration
from uvms_gym.statics import max_wrench
from uvms_gym.tasks import DEFAULT_BOUNDS, Task, sample_tasks

from .helpers import assert_finite_info

ENV_ID = "uvms_gym/HoverConfig-v1"


@pytest.fixture(scope="module")
def env(hover_env):
    return hover_env  # tests/envs/conftest.py


@pytest.fixture(scope="module")
def solved(env):
    """A default task and its cold-start optimum (task 0 of sample_tasks(10, seed=0))."""
    task = sample_tasks(10, seed=0)[0]
    sol = env.problem.solve(task.pose, w=task.w)
    assert sol.success, sol.message
    return task, sol


def test_spaces_are_bounded_float32(env):
    for space in (env.observation_space, env.action_space):
        assert space.dtype == np.float32
        assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    assert env.action_space.shape == (1 + env.n,)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert env.observation_space.shape == (16,)


def test_observation_encodes_the_task(env):
    task = Task(pose=np.array([-0.5, 0.0, 0.0, 0.3, -0.2, 0.1]), w=0.5, force_axis=np.array([0.0, 0.0, 1.0]))
    obs, _ = env.reset(options={"task": task})
    from uvms_gym.geometry import rpy_to_matrix

    R = rpy_to_matrix(task.pose[3:])
    assert np.allclose(obs[:3], [0.0, 0.0, 0.0], atol=1e-7)  # the centre of the default box
    assert np.allclose(obs[3:6], R[:, 0], atol=1e-6) and np.allclose(obs[6:9], R[:, 1], atol=1e-6)
    assert obs[9] == pytest.approx(0.5)
    assert np.allclose(obs[10:13], [0, 0, 1]) and np.allclose(obs[13:16], [1, 0, 0])
    # a pose outside the default box is accepted, its position observation clipped
    obs, info = env.reset(options={"pose": [-4.3, 2.5, -1.1, 0, -math.pi / 8, -math.pi / 5], "w": 0.9})
    assert info["obs_clipped"] and obs in env.observation_space and np.allclose(obs[:3], [-1, 1, -1])


def _random_episodes(env, n, seed):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    for _ in range(n):
        a = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
        obs2, r, term, trunc, info = env.step(a)
        assert term and not trunc
        assert obs2 in env.observation_space and np.all(np.isfinite(obs2))
        assert math.isfinite(r)
        assert_finite_info(info)
        obs, _ = env.reset()
        assert obs in env.observation_space


def test_ten_thousand_random_episodes_stay_finite(env):
    # Cheap enough for 10^4 resets + steps: the step is one Pinocchio pass and a closed-form LP.
    _random_episodes(env, 10_000, seed=0)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"pose": [0, 0, 0]}, r"options\['pose'\]: expected shape \(6,\)"),
        ({"pose": [0, 0, np.nan, 0, 0, 0]}, r"options\['pose'\]: non-finite"),
        ({"w": 1.5}, r"options\['w'\]: expected a number in \[0, 1\]"),
        ({"w": "x"}, r"options\['w'\]"),
        ({"force_axis": [0, 0, 0]}, r"options\['force_axis'\]: must be non-zero"),
        ({"pos": [0] * 6}, r"options: unknown key\(s\) \['pos'\]"),
        ({"task": "t"}, r"options\['task'\]: expected a uvms_gym.tasks.Task"),
    ],
)
def test_bad_options_raise(env, options, match):
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)


def test_step_before_reset_raises():
    e = HoverConfigEnv()
    with pytest.raises(RuntimeError, match="reset"):
        e.step(np.zeros(5))


def test_default_tasks_come_from_the_default_distribution(env):
    poses, ws = [], []
    env.reset(seed=3)
    for _ in range(300):
        _, info = env.reset()
        poses.append(info["task_pose"])
        ws.append(info["task_w"])
    poses = np.array(poses)
    assert np.all(poses >= DEFAULT_BOUNDS[:, 0]) and np.all(poses <= DEFAULT_BOUNDS[:, 1])
    assert set(ws) == {0.0, 0.5, 0.9}


def test_reward_terms_and_physics(env):
    env.reset(seed=11)
    rng = np.random.default_rng(5)
    for _ in range(40):
        _, r, _, _, info = env.step(rng.uniform(-1, 1, 5))
        parts = [info[k] for k in ("reward_margin", "reward_orientation", "reward_actuation", "reward_clearance")]
        assert r == pytest.approx(sum(parts))
        eta, q, pose = info["eta"], info["q"], info["task_pose"]
        # the EE position is matched exactly, with a level vehicle
        p, _ = env.problem.numeric.fk(eta, q)
        assert np.allclose(p, pose[:3], atol=1e-9) and eta[3] == 0 and eta[4] == 0
        # the margin is the general LP's objective, the penalties are verify_configuration's numbers
        ref = max_wrench(env.problem.numeric, eta, q, w=info["task_w"])
        assert info["feasible"] == ref.feasible
        assert info["margin"] == pytest.approx(ref.objective if ref.feasible else 0.0, rel=1e-7, abs=1e-7)
        rep = verify_configuration(env.problem.numeric, eta, q, np.zeros(2), pose, thrust=np.zeros(5))
        assert info["orientation_error"] == pytest.approx(rep.orientation_error, abs=1e-7)
        for k in ("panel", "seabed", "arm_hull"):
            assert info[f"{k}_violation"] == pytest.approx(rep.violations[k], abs=1e-9)
        if not info["feasible"]:
            assert info["actuation_infeasibility"] > 0
        # x0 is the HoverProblem start vector of this configuration
        assert np.array_equal(info["x0"], env.problem.pack(eta, q, info["lam"], info["thrust"]))


def test_action_roundtrip_and_warm_start_solves(env, solved):
    task, sol = solved
    env.reset(options={"task": task})
    a = env.action_from_configuration(sol.eta, sol.q)
    eta, q = env.configuration(a)
    assert np.allclose(eta, sol.eta, atol=1e-5) and np.allclose(q, sol.q, atol=1e-5)
    _, r, _, _, info = env.step(a)
    assert info["orientation_error"] < 1e-5 and info["clearance_violation"] < 1e-6
    assert info["margin"] == pytest.approx(sol.objective, rel=1e-4)
    # a policy-like action near the optimum seeds the exact solver
    noisy = np.clip(a + np.random.default_rng(0).normal(0.0, 0.03, a.shape), -1, 1).astype(np.float32)
    _, _, _, _, info = env.step(noisy)
    warm = env.problem.solve(info["task_pose"], start=info["x0"], w=info["task_w"])
    assert warm.success, warm.message
    assert warm.objective == pytest.approx(sol.objective, rel=1e-5)


def test_env_search_seeds_the_solver_to_success(env):
    # The warm-start gap the policy closes: the best of a few hundred random env actions
    # is a start from which IPOPT solves every task that is not proven infeasible.
    rng = np.random.default_rng(0)
    solved = 0
    for task in sample_tasks(8, seed=0):
        env.reset(options={"task": task})
        best = max((env.evaluate(rng.uniform(-1, 1, 5)) for _ in range(300)), key=lambda ri: ri[0])
        warm = env.problem.solve(task.pose, start=best[1]["x0"], w=task.w)
        assert warm.success or warm.proven_infeasible, warm.message
        solved += warm.success
    assert solved >= 6  # the draw is not all proven-infeasible tilts


def test_dynamics_check_holds_an_optimal_configuration(solved):
    task, sol = solved
    e = HoverConfigEnv(dynamics_check=True)
    e.reset(options={"task": task})
    _, _, _, _, info = e.step(e.action_from_configuration(sol.eta, sol.q))
    assert info["feasible"] and info["drift"] < 1e-5
    assert np.abs(info["drift_eta"]).max() < 1e-5 and np.abs(info["drift_q"]).max() < 1e-5
    # a configuration the LP finds infeasible (its best effort: clipped least-squares thrusts) drifts
    e.reset(options={"task": task})
    rng = np.random.default_rng(1)
    for _ in range(200):
        _, _, _, _, info = e.step(rng.uniform(-1, 1, 5))
        if not info["feasible"]:
            break
    assert not info["feasible"] and info["drift"] > 1e-3
    e.close()


def test_rgb_array_render():
    e = HoverConfigEnv(render_mode="rgb_array", width=160, height=120)
    e.reset(seed=0)
    before = e.render()
    e.step(e.action_space.sample())
    after = e.render()
    assert before.shape == after.shape == (120, 160, 3) and after.dtype == np.uint8
    assert not np.array_equal(before, after)
    e.close()
    e.close()  # closing twice is allowed


def test_make_vec_and_sb3_vec_env():
    from stable_baselines3.common.env_util import make_vec_env

    for mode in ("sync", "async"):
        v = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode)
        obs, _ = v.reset(seed=0)
        assert obs.shape == (2, 16)
        _, r, term, _, info = v.step(v.action_space.sample())
        assert r.shape == (2,) and term.all() and info["x0"].shape == (2, 17)
        v.close()
    venv = make_vec_env(ENV_ID, n_envs=2, seed=0)
    assert venv.reset().shape == (2, 16)
    _, r, done, _ = venv.step(np.zeros((2, 5), dtype=np.float32))
    assert done.all() and np.all(np.isfinite(r))
    venv.close()


def test_lean_decode_equals_evaluate():
    env = HoverConfigEnv()
    rng = np.random.default_rng(3)
    for task in sample_tasks(5, seed=21):
        obs_reset, _ = env.reset(options={"task": task})
        obs = env.observe(task)
        np.testing.assert_array_equal(obs, obs_reset)
        a = rng.uniform(-1, 1, env.action_space.shape)
        eta, q, lam, thrust = env.decode(a)
        _, info = env.evaluate(a)
        np.testing.assert_allclose(env.problem.pack(eta, q, lam, thrust), info["x0"], atol=1e-12)


def test_the_reward_at_an_exact_optimum_is_its_wrench_margin():
    # At an optimum the force's roll lever is ~0: the LP must still find the optimum's wrench
    # (the roll row holds to the verification tolerance), not report it infeasible.
    from uvms_gym.optim import HoverProblem

    env = HoverConfigEnv()
    problem = HoverProblem(env.problem.spec)
    checked = 0
    for task in sample_tasks(8, seed=17):
        sol = problem.solve(task.pose, start="policy", w=task.w)
        if not sol.success:
            continue
        env.reset(options={"task": task})
        _, info = env.evaluate(env.action_from_configuration(sol.eta, sol.q))
        assert info["feasible"]
        assert info["margin"] == pytest.approx(sol.objective, rel=1e-5)
        assert info["is_success"]  # a verified optimum is a hovering configuration for its task
        a = env.action_from_configuration(sol.eta, sol.q)
        a[1] += 0.05  # a joint off the optimum: the EE no longer has the task's orientation
        assert not env.evaluate(a)[1]["is_success"]
        checked += 1
    assert checked >= 5


def test_v1_penalises_an_arm_through_the_panel_and_v0_does_not():
    import gymnasium as gym

    v0, v1 = gym.make("uvms_gym/HoverConfig-v0").unwrapped, gym.make("uvms_gym/HoverConfig-v1").unwrapped
    task = Task(pose=np.array([0.14, 0.0, 0.0, 0.0, 0.0, 0.0]), w=0.5)
    found = 0
    for a in np.random.default_rng(3).uniform(-1, 1, (400, 5)):
        infos = []
        for env in (v0, v1):
            env.reset(options={"task": task})
            infos.append(env.evaluate(a)[1])
        if infos[1]["arm_panel_violation"] > 1e-3:
            found += 1
            assert infos[1]["reward_clearance"] < infos[0]["reward_clearance"]
            assert infos[0]["arm_panel_violation"] == 0.0
    assert found > 0  # the draw exercised the case


def test_a_pickle_holds_the_arguments_not_the_problem(env):
    import pickle

    env.reset(seed=5)
    assert len(pickle.dumps(env)) < 10_000  # the spec and kwargs, not the CasADi problem


ONE_JOINT_ARM = """
[arm]
mount_translation = [0.75, 0.0, 0.45]
mount_rpy = [0.0, 0.0, 0.0]
dh = [[0.0, 0.0, 0.5, 0.0]]
ee_translation = [0.0, 0.0, 0.0]
ee_rpy = [0.0, -1.5707963267948966, 0.0]
joint_lower = [-1.0]
joint_upper = [1.0]
link_mass = [2.0]
link_volume = [0.0015]
cg_fraction = [0.5]
cb_fraction = [0.5]
torque_limits = [30.0]
link_radius = [0.05]
joint_damping = [2.0]
"""


@pytest.fixture(scope="module")
def one_joint_spec(tmp_path_factory):
    """The Girona500 vehicle with a 1-joint arm (a 0.5 m link on a slew joint), written as a spec TOML."""
    from importlib import resources

    from uvms_gym.spec import load_spec

    text = (resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text()
    text = text[: text.index("[arm]")].replace('name = "girona500_arm5e"', 'name = "one_joint_arm"') + ONE_JOINT_ARM
    path = tmp_path_factory.mktemp("spec") / "one_joint_arm.toml"
    path.write_text(text)
    spec = load_spec(path)
    assert spec.n_joints == 1
    return spec


def test_a_one_joint_arm_steps_with_finite_rewards(one_joint_spec):
    """A 1-joint arm has no arm point beyond the mount frames: the arm-hull term is 0, as in the NLP."""
    e = HoverConfigEnv(spec=one_joint_spec)
    assert e.action_space.shape == (2,)
    for seed in range(10):
        obs, _ = e.reset(seed=seed)
        obs, reward, term, _, info = e.step(e.action_space.sample())
        assert term and math.isfinite(reward)
        assert_finite_info(info)
        assert info["arm_hull_violation"] == 0.0
        # Only the EE can pass the panel plane: the term is the task position beyond it.
        assert info["arm_panel_violation"] == max(0.0, info["task_pose"][0] - e.scene.panel_x)
        eta, q = e.configuration(e.action_from_configuration(info["eta"], info["q"]))
        np.testing.assert_allclose(q, info["q"], atol=1e-12)
    e.reset(options={"pose": [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]})  # the EE 0.35 m beyond the panel
    assert e.step(np.zeros(2))[4]["arm_panel_violation"] == pytest.approx(0.5 - e.scene.panel_x)
