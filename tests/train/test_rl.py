"""rl-train / rl-eval end to end, the pickle-free agent export, and the expert's demonstrations."""

import json

import gymnasium as gym
import numpy as np
import pytest

import uvms_gym.envs  # noqa: F401
from uvms_gym.cli import main
from uvms_gym.policies.agent import NumpyAgent, export_agent
from uvms_gym.train.expert import collect_demos, make_expert
from uvms_gym.train.rl import evaluate, load_rl_hyperparams


def test_expert_demos_succeed():
    d = collect_demos("uvms_gym/ValveTurn-v1", 2, seed=50)
    assert d["success"].all() and d["obs"].shape[1] == 42 and d["action"].shape[1] == 8
    assert len(d["obs"]) == len(d["action"]) == len(d["next_obs"]) and d["done"].sum() == 2


def test_expert_refuses_an_env_without_the_setpoint_observation():
    with pytest.raises(ValueError, match="env: the expert needs ValveTurn-v1 in set-point mode"):
        make_expert(gym.make("uvms_gym/ValveTurn-v1", control="torque"))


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
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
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


def test_exported_agent_matches_the_sb3_actor_and_checks_its_hashes(tmp_path):
    from stable_baselines3 import SAC

    model = SAC(
        "MlpPolicy", gym.make("uvms_gym/ValveTurn-v1"), policy_kwargs={"net_arch": [16, 16]}, device="cpu", seed=0
    )
    card = export_agent(model, "sac", tmp_path / "agent", {"env": "uvms_gym/ValveTurn-v1"})
    agent = NumpyAgent.load(card)
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 42)).astype(np.float32)
    np.testing.assert_allclose(agent(obs), model.predict(obs, deterministic=True)[0], atol=1e-5)
    npz = tmp_path / "agent.npz"
    raw = bytearray(npz.read_bytes())
    raw[-20] ^= 1
    npz.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="weights_sha256"):
        NumpyAgent.load(card)
    edited = json.loads(card.read_text())
    edited["algo"] = "td3"
    card.write_text(json.dumps(edited))
    with pytest.raises(ValueError, match="card_sha256"):
        NumpyAgent.load(card)


def test_expert_evaluation_succeeds():
    out = evaluate("expert", episodes=3, seed=7)
    assert out["success_rate"] == 1.0 and out["mean_return"] > 20


@pytest.mark.parametrize("scene", ["bluerov2_heavy_alpha5", "valve_panel"])
def test_expert_turns_the_valve_on_the_second_platform(scene):
    """Its wrist turns the valve the other way round (turn_sign -1) and its roll is actuated."""
    kwargs = {"spec": "bluerov2_heavy_alpha5", "scene": scene}
    assert make_expert(gym.make("uvms_gym/ValveTurn-v1", **kwargs).unwrapped).turn_sign == -1.0
    out = evaluate("expert", episodes=3, seed=7, env_kwargs=kwargs)
    assert out["success_rate"] == 1.0 and out["mean_return"] > 20


def _no_unpickling(monkeypatch):
    import pickle

    def refuse(*args, **kwargs):
        raise AssertionError("the shipped agent must load without unpickling")

    for name in ("load", "loads", "Unpickler"):
        monkeypatch.setattr(pickle, name, refuse)


def test_shipped_agent_loads_without_unpickling_and_succeeds(monkeypatch):
    _no_unpickling(monkeypatch)
    agent = NumpyAgent.load("shipped")
    card = agent.card
    assert card["env"] == "uvms_gym/ValveTurn-v1" and card["algo"] in ("ppo", "sac", "td3")
    assert card["metrics"]["heldout_episodes"] == 100 and card["metrics"]["success_rate"] >= 0.9
    assert {"rl_steps", "seeds", "cpu_time_s", "demos"} <= set(card["training"])
    seed = card["metrics"]["heldout_seeds_from"]  # one short seeded held-out episode
    failures = set(card["metrics"].get("failed_seeds", []))
    seed = next(s for s in range(seed, seed + 100) if s not in failures)
    out = evaluate(agent, episodes=1, seed=seed)
    assert out["success_rate"] == 1.0 and out["episodes"][0]["length"] < 300


def test_shipped_agent_refuses_tampered_files(tmp_path):
    from importlib import resources

    src = resources.files("uvms_gym") / "data" / "policies"
    for name in ("valveturn_v1.json", "valveturn_v1.npz"):
        (tmp_path / name).write_bytes((src / name).read_bytes())
    card = tmp_path / "valveturn_v1.json"
    assert NumpyAgent.load(card).card["card_sha256"] == NumpyAgent.load("shipped").card["card_sha256"]
    raw = bytearray((tmp_path / "valveturn_v1.npz").read_bytes())
    raw[len(raw) // 2] ^= 0x10
    (tmp_path / "valveturn_v1.npz").write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="weights_sha256"):
        NumpyAgent.load(card)
    (tmp_path / "valveturn_v1.npz").write_bytes((src / "valveturn_v1.npz").read_bytes())
    edited = json.loads(card.read_text())
    edited["metrics"]["heldout_episodes"] += 900  # a card claiming more evaluation than was done
    card.write_text(json.dumps(edited))
    with pytest.raises(ValueError, match="card_sha256"):
        NumpyAgent.load(card)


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


def test_merge_keeps_both_runs_with_their_eval_settings_and_the_second_ship(tmp_path):
    from uvms_gym.train.baselines import merge_curves

    def doc(n_demos, freq, episodes, best):
        run = {"algo": "ppo", "seed": 0, "from_scratch": n_demos == 0, "demos": n_demos, "curve": []}
        return {
            "runs": [run],
            "conditions": [[n_demos, None, 10]],
            "eval": {"freq_env_steps": freq, "episodes": episodes, "seeds_from": "10_000 + seed"},
            "meta": {"command": f"c{n_demos}", "wall_time_s": 10.0},
            "best": {"run": best},
        }

    (tmp_path / "a.json").write_text(json.dumps(doc(0, 25000, 20, "scratch")))
    (tmp_path / "b.json").write_text(json.dumps(doc(20, 10000, 10, "demos")))
    m = merge_curves(tmp_path / "a.json", tmp_path / "b.json", tmp_path / "m.json")
    assert [(r["demos"], r["eval_freq"], r["eval_episodes"]) for r in m["runs"]] == [(0, 25000, 20), (20, 10000, 10)]
    assert m["best"]["run"] == "demos" and m["best_of_first"]["run"] == "scratch"
    assert m["meta"]["wall_time_s"] == 20.0 and len(m["meta"]["made_by"]) == 2
    assert json.loads((tmp_path / "m.json").read_text()) == m
