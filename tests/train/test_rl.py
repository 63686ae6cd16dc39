"""rl-train / rl-eval end to end: training with demonstrations, the learning curve, evaluation and its arguments."""

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest

import uvms_gym.envs  # noqa: F401
from uvms_gym.cli import main
from uvms_gym.policies.agent import NumpyAgent
from uvms_gym.train.rl import _resolve_agent, evaluate, load_rl_hyperparams


def test_hyperparameters_in_rl_zoo_layout():
    for algo in ("ppo", "sac", "td3"):
        hp = load_rl_hyperparams(algo, "uvms_gym/ValveTurn-v1")
        assert hp["gamma"] == 0.99 and "bc" in hp
    with pytest.raises(ValueError, match="algo"):
        load_rl_hyperparams("dqn", "uvms_gym/ValveTurn-v1")


@pytest.mark.parametrize("algo", ["sac", pytest.param("ppo", marks=pytest.mark.slow)])
def test_rl_train_and_eval_end_to_end(tmp_path, capsys, algo):
    out = tmp_path / algo
    argv = ["rl-train", "--algo", algo, "--steps", "300", "--seed", "0", "--n-envs", "2", "--demos", "2"]
    argv += ["--eval-freq", "150", "--eval-episodes", "1", "--no-progress", "--out", str(out)]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(argv) == 0
    assert not [w for w in caught if "not of the same type" in str(w.message)]  # (SB3's EvalCallback)
    printed = capsys.readouterr().out
    assert f"saved {out / 'model.zip'}" in printed and f"saved {out / 'best_model.zip'}" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["saved"]["best_model"] == str(out / "best_model.zip") and (out / "best_model.zip").is_file()
    assert (out / "model.zip").is_file() and (out / "bc_model.zip").is_file() and (out / "evaluations.npz").is_file()
    steps = [c["steps"] for c in summary["curve"]]
    assert steps[0] == 0 and len(steps) >= 2 and steps == sorted(steps)  # before RL, then the EvalCallback's
    assert all(c["success_rate"] is not None for c in summary["curve"])  # is_success reached the callback
    assert summary["demo_success_rate"] == 1.0 and not summary["from_scratch"]
    if algo == "sac":
        assert summary["demo_transitions_in_buffer"] > 0
    report = tmp_path / "eval.json"
    assert (
        main(["rl-eval", "--agent", str(out / "model.zip"), "--episodes", "2", "--seed", "3", "--json", str(report)])
        == 0
    )
    ev = json.loads(report.read_text())
    assert set(ev) >= {"success_rate", "mean_return", "episodes"} and [e["seed"] for e in ev["episodes"]] == [3, 4]
    capsys.readouterr()


def test_rl_eval_shipped(tmp_path, capsys):
    report = tmp_path / "eval.json"
    seed = NumpyAgent.load("shipped").card["metrics"]["heldout_seeds_from"]
    assert main(["rl-eval", "--agent", "shipped", "--episodes", "1", "--seed", str(seed), "--json", str(report)]) == 0
    assert json.loads(report.read_text())["episodes"][0]["seed"] == seed
    capsys.readouterr()


def test_report_block_and_learning_curve_figure(tmp_path):
    from uvms_gym.eval.report import markers, update_readme

    curve = [{"steps": t, "success_rate": r, "mean_return": 10 * r} for t, r in ((0, 0.0), (100, 0.5), (200, 0.6))]
    runs = [
        {"algo": "ppo", "seed": s, "from_scratch": d == 0, "demos": d, "curve": curve} for s in (0, 1) for d in (0, 5)
    ]
    runs[0] = runs[0] | {"curve": [*curve, {"steps": 300, "success_rate": 0.85}, {"steps": 400, "success_rate": 0.7}]}
    runs[0] |= {"eval_episodes": 20, "wall_time_s": 3000}
    data = {"env": "uvms_gym/ValveTurn-v1", "meta": {"command": "make rl-baselines", "wall_time_s": 60}, "runs": runs}
    (tmp_path / "c.json").write_text(json.dumps(data))
    readme = tmp_path / "README.md"
    begin, end = markers("rl")
    readme.write_text(f"a\n{begin}\nold\n{end}\nb\n")
    update_readme(tmp_path / "c.json", readme, "figs", block="rl")
    text = readme.read_text()
    assert "old" not in text and "make rl-baselines" in text and "| ppo | 5 demos (BC) | 1 | 200 |" in text
    # the first evaluation at >= 80%, the run's own eval size and its wall time
    assert "| ppo | from scratch | 0 | 400 | 0.0% | 85.0% | 70.0% | 300 steps | 20 | 50 min |" in text
    assert "| ppo | from scratch | 1 | 200 | 0.0% | 60.0% | 60.0% | never | ? | ? |" in text
    assert (
        "![RL learning curves](figs/learning_curves.png)" in text and (tmp_path / "figs/learning_curves.png").is_file()
    )


def test_ppo_critic_warmup_keeps_the_clone(tmp_path):
    """valveturn_ppo_finetune.yml: during vf_warmup_steps only the critic learns; the cloned actor is untouched."""
    from importlib import resources

    from stable_baselines3 import PPO

    from uvms_gym.train.rl import train

    yml = resources.files("uvms_gym") / "train" / "hyperparams" / "valveturn_ppo_finetune.yml"
    hp = load_rl_hyperparams("ppo", "uvms_gym/ValveTurn-v1", str(yml))
    assert hp["vf_warmup_steps"] > hp["n_steps"] and hp["learning_rate"] < 3e-4
    s = train(
        "uvms_gym/ValveTurn-v1", "ppo", 300, 0, tmp_path, demos=2, hyperparams=str(yml), eval_freq=10**6,
        eval_episodes=1, progress_bar=False,
    )  # fmt: skip
    assert s["steps"] == 300 and s["demos"] == 2
    before = PPO.load(tmp_path / "bc_model.zip", device="cpu").policy.state_dict()
    after = PPO.load(tmp_path / "model.zip", device="cpu").policy.state_dict()
    for k in before:
        same = bool((before[k] == after[k]).all())
        assert same == (not k.startswith(("mlp_extractor.value_net", "value_net"))), k


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"env_id": "nonexistent/Env-v0"}, r"^env: unknown environment id 'nonexistent/Env-v0'"),
        ({"env_id": "uvms_gym/NoSuchEnv-v0"}, r"^env: unknown environment id"),
        ({"seed": -5}, r"^seed: expected a non-negative integer, got -5"),
        ({"seed": 1.5}, r"^seed: expected a non-negative integer"),
        ({"seed": True}, r"^seed: expected a non-negative integer"),
    ],
)
def test_evaluate_names_a_bad_env_or_seed(kwargs, named):
    with pytest.raises(ValueError, match=named):
        evaluate("expert", episodes=1, **kwargs)


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--env", "nonexistent/Env-v0"], "uvms-gym: error: env: unknown environment id"),
        (["--seed", "-5"], "error: argument --seed: expected a non-negative integer"),  # (argparse's)
    ],
)
def test_rl_eval_cli_gives_a_one_line_error(capsys, argv, named):
    try:
        code = main(["rl-eval", "--agent", "expert", "--episodes", "1", *argv])
    except SystemExit as exc:  # argparse refuses with status 2
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err


def test_evaluate_resolves_an_sb3_zip_to_sb3s_own_predict(tmp_path):
    from stable_baselines3 import SAC

    env = gym.make("uvms_gym/ValveTurn-v1")
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [16]}, buffer_size=1, device="cpu", seed=0)
    model.save(tmp_path / "m.zip")
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 42)).astype(np.float32)
    np.testing.assert_array_equal(
        _resolve_agent(str(tmp_path / "m.zip"), env)(obs), model.predict(obs, deterministic=True)[0]
    )
    (tmp_path / "m.txt").write_text("not an agent")  # (a file that exists, of no agent type)
    with pytest.raises(ValueError, match="agent: expected 'shipped', 'expert', an agent card"):
        _resolve_agent(str(tmp_path / "m.txt"), env)
    env.close()


@pytest.mark.parametrize("agent", ["missing.zip", "missing.json", "missing"])
def test_rl_eval_says_a_missing_agent_file_does_not_exist(capsys, tmp_path, agent):
    assert main(["rl-eval", "--agent", str(tmp_path / agent), "--episodes", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / agent}' does not exist" in err and "Traceback" not in err


def test_rl_train_says_when_no_best_model_was_written(tmp_path, capsys, monkeypatch):
    from uvms_gym.train import rl

    out = tmp_path / "run"
    saved = {"model": str(out / "model.zip")}
    summary = {"algo": "ppo", "seed": 0, "steps": 10, "demos": 0, "wall_time_s": 1.0, "best": {}, "saved": saved}
    monkeypatch.setattr(rl, "train", lambda *a, **k: summary)
    assert main(["rl-train", "--steps", "10", "--eval-freq", "5000", "--quiet", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"saved {out / 'model.zip'}" in printed and "no best_model.zip" in printed and "--eval-freq 5000" in printed
