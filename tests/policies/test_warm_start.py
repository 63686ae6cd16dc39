"""The warm-start policy: numpy export equals the SB3 actor, safe loading, verified starts."""

import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch

import uvms_gym  # noqa: F401
from uvms_gym.optim import HoverProblem, verify
from uvms_gym.policies import NearestNeighbourStart, PolicyLoadError, WarmStart
from uvms_gym.policies.agent import export_actor
from uvms_gym.policies.card import card_sha256
from uvms_gym.policies.warm_start import spec_record
from uvms_gym.tasks import sample_tasks
from uvms_gym.train.policy import _deterministic, load_hyperparams, make_model


@pytest.fixture(scope="module")
def env():
    return gym.make("uvms_gym/HoverConfig-v1")


@pytest.mark.parametrize("algo", ["td3", "sac", "ppo"])
def test_exported_actor_matches_sb3(env, algo):
    hp = load_hyperparams(algo)
    model = make_model(algo, env, hp, seed=0, log_dir=None)
    weights, act, out = export_actor(model, algo)
    sizes = [weights[0][0].shape[1]] + [W.shape[0] for W, _ in weights]
    policy = WarmStart(weights, {"architecture": {"layers": sizes, "activation": act, "output": out}})
    obs = np.random.default_rng(0).uniform(-1, 1, size=(32, env.observation_space.shape[0])).astype(np.float32)
    with torch.no_grad():
        expected = _deterministic(model, algo, torch.as_tensor(obs)).numpy()
    np.testing.assert_allclose(policy.predict(obs), expected, atol=1e-5)


def _tiny_policy(tmp_path, env):
    model = make_model("td3", env, load_hyperparams("td3"), seed=1, log_dir=None)
    weights, act, out = export_actor(model, "td3")
    sizes = [weights[0][0].shape[1]] + [W.shape[0] for W, _ in weights]
    card = {
        "architecture": {"layers": sizes, "activation": act, "output": out},
        "env_kwargs": {},
        "spec": spec_record(env.unwrapped.spec_uvms),
    }
    policy = WarmStart(weights, card)
    policy.save(tmp_path / "p")
    return policy


def test_roundtrip_and_bad_files(tmp_path, env):
    policy = _tiny_policy(tmp_path, env)
    loaded = WarmStart.load(tmp_path / "p")
    x = np.zeros(env.observation_space.shape[0])
    np.testing.assert_allclose(loaded.predict(x), policy.predict(x), atol=1e-6)  # float32 storage

    corrupt = tmp_path / "c"
    shutil.copy(tmp_path / "p.json", corrupt.with_suffix(".json"))
    raw = bytearray((tmp_path / "p.npz").read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    corrupt.with_suffix(".npz").write_bytes(bytes(raw))
    with pytest.raises(PolicyLoadError, match="does not match the card"):
        WarmStart.load(corrupt)

    # a card whose architecture does not match the weights (card hash updated to pass that check)
    card = json.loads((tmp_path / "p.json").read_text())
    card["architecture"]["layers"][1] += 1
    card["card_sha256"] = card_sha256(card)
    (tmp_path / "p.json").write_text(json.dumps(card))
    with pytest.raises(PolicyLoadError, match=r"array 'W0' declares shape \(64, 16\), expected \(65, 16\)"):
        WarmStart.load(tmp_path / "p")

    with pytest.raises(PolicyLoadError, match="missing"):
        WarmStart.load(tmp_path / "nothing")


def test_pickled_arrays_are_refused(tmp_path):
    np.savez(tmp_path / "evil.npz", obs=np.array([object()], dtype=object), actions=np.zeros((1, 5)))
    with pytest.raises(PolicyLoadError, match="unreadable memory: array 'obs' has dtype object"):
        NearestNeighbourStart.load(tmp_path / "evil.npz")


def test_a_policy_start_is_verified_like_any_other(tmp_path, env, spec):
    # Even an untrained (random) policy may only report success through verification: every
    # success re-verifies, and a pose behind the panel is never a success, whatever the start.
    problem = HoverProblem(spec)
    problem.policy = _tiny_policy(tmp_path, env)
    successes = 0
    for task in sample_tasks(6, seed=11):
        sol = problem.solve(task.pose, start="policy", w=task.w)
        assert sol.success == (sol.status == "success")
        if sol.success:
            report = verify(spec, sol, task.pose)
            assert report.ok and report.max_violation <= 1e-6
            successes += 1
    assert successes >= 1  # the check above was exercised
    behind = problem.solve([0.5, 0.0, 0.0, 0.0, 0.0, 0.0], start="policy")
    assert not behind.success and behind.status == "infeasible"


def test_shipped_default_policy_solves_a_task(spec):
    # The shipped starts reach a verified optimum in fewer IPOPT iterations than the cold start,
    # and at least as good a margin (here the cold start finds a worse local optimum).
    problem = HoverProblem(spec)
    task = sample_tasks(1, seed=5)[0]
    cold = problem.solve(task.pose, w=task.w)
    for start in ("policy", "nearest"):
        sol = problem.solve(task.pose, start=start, w=task.w)
        assert sol.success and sol.max_violation <= 1e-6, start
        assert sol.iterations < cold.iterations, start
        assert sol.objective >= cold.objective - 1e-6, start
    card = problem.policy.card
    assert card["training"]["cpu_time_s"] > 0 and "bc_data" in card["training"]


def test_inference_does_not_import_torch():
    import subprocess
    import sys

    code = (
        "import sys, uvms_gym\n"
        "from uvms_gym.tasks import sample_tasks\n"
        "p = uvms_gym.HoverProblem(uvms_gym.load_spec())\n"
        "t = sample_tasks(1, seed=3)[0]\n"
        "s = p.solve(t.pose, start='policy', w=t.w)\n"
        "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules, 'torch imported'\n"
        "print(s.status)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr


def test_decoding_an_optimum_recovers_its_wrench(spec, env):
    # At an exact optimum the force's roll lever is ~0: the start's banded decode must still
    # contain the optimum's wrench (so IPOPT starts near it).
    from uvms_gym.policies.warm_start import START_SLACK

    problem = HoverProblem(spec)
    hover = env.unwrapped
    checked = 0
    for task in sample_tasks(8, seed=13):
        sol = problem.solve(task.pose, start="policy", w=task.w)
        if not sol.success:
            continue
        hover.observe(task)
        _, _, lam, _ = hover.decode(hover.action_from_configuration(sol.eta, sol.q), slack=START_SLACK)
        c = np.array([1 - task.w, task.w])
        assert c @ lam >= sol.objective * (1 - 1e-6)
        checked += 1
    assert checked >= 4


def test_policy_start_is_the_decoded_prediction(spec):
    # WarmStart.start (the start="policy" route) is, bit for bit, the MLP formula on the task's
    # observation decoded through the full path (configuration, then the banded LP) and packed.
    from uvms_gym.optim.starts import START_SLACK, pack
    from uvms_gym.tasks import Task

    problem = HoverProblem(spec)
    policy = problem.provider("policy")
    dec = policy.decoder(spec, problem.numeric)
    rng = np.random.default_rng(8)
    for task in sample_tasks(25, seed=8):
        fa, ma = rng.normal(size=3), rng.normal(size=3)
        task = Task(task.pose, float(rng.uniform()), fa / np.linalg.norm(fa), ma / np.linalg.norm(ma))
        obs = dec.observation(task)[0]
        h = (obs.astype(np.float64) - policy.obs_mean) / policy.obs_std
        for W, b in policy.weights[:-1]:
            h = np.maximum(h @ W.T + b, 0.0)
        W, b = policy.weights[-1]
        a = np.tanh(h @ W.T + b)
        assert np.array_equal(policy.predict(obs), a)
        eta, q, st, _ = dec.configuration(task, np.clip(a, -1.0, 1.0))
        res = dec.wrench(task, eta, q, st, START_SLACK)
        want = pack(problem, eta, q, res.lam, np.clip(res.thrust, dec.u_lo, dec.u_hi))
        assert np.array_equal(policy.start(problem, task), want)
