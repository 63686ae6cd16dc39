"""Expert data and training commands end to end on a tiny problem."""

import json

import pytest

from uvms_gym.cli import main
from uvms_gym.policies import NearestNeighbourStart, WarmStart
from uvms_gym.train.store import load_dataset


def test_dataset_resumes_and_train_exports(tmp_path):
    data = tmp_path / "expert.jsonl"

    def dataset(n):
        argv = ["dataset", "--n", str(n), "--seed", "4", "--multistart-k", "1", "--workers", "1", "--out", str(data)]
        assert main([*argv, "--quiet"]) == 0

    dataset(4)
    rows = load_dataset(data, successful_only=False)
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    # a torn last line (a crash mid-write) is skipped with a warning and that task is redone on resume
    text = data.read_text().splitlines()
    data.write_text("\n".join(text[:3]) + "\n" + text[3][:40])
    dataset(4)
    with pytest.warns(UserWarning, match="line 4: not valid JSON"):
        assert [r["index"] for r in load_dataset(data, successful_only=False)] == [0, 1, 2, 3]

    hp = tmp_path / "hp.yml"
    hp.write_text(
        "uvms_gym/HoverConfig-v1:\n  n_timesteps: 0\n  policy: MlpPolicy\n  learning_rate: 0.001\n"
        "  learning_starts: 10\n  batch_size: 8\n  gamma: 0.0\n  policy_kwargs:\n    net_arch: [16, 16]\n"
        "  bc:\n    epochs: 5\n    batch_size: 8\n    learning_rate: 0.001\n"
    )
    out = tmp_path / "policy"
    argv = [
        "train",
        "--algo",
        "td3",
        "--steps",
        "0",
        "--bc-data",
        str(data),
        "--out",
        str(out),
        "--hyperparams",
        str(hp),
        "--quiet",
    ]
    with pytest.warns(UserWarning, match="line 4: not valid JSON"):  # the torn line is still there
        assert main(argv) == 0
    card = json.loads((out / "warm_start.json").read_text())
    assert card["training"]["bc_data"]["tasks_validation"] >= 1 and card["architecture"]["layers"][1] == 16
    # the new card covers itself, the weights and the expert memory, and records the data's settings
    assert len(card["card_sha256"]) == 64 and len(card["weights_sha256"]) == 64
    assert card["expert_memory"]["file"] == "expert_memory.npz"
    assert card["training"]["bc_data"]["settings"]["seed"] == 4
    NearestNeighbourStart.load(out / "expert_memory.npz", sha256=card["expert_memory"]["sha256"])
    assert WarmStart.load(out / "warm_start").predict([0.0] * 16).shape == (5,)


def test_solve_with_the_policy_start(capsys):
    assert main(["solve", "--pose", "-0.3", "0.2", "0.1", "0.3", "0.1", "-0.2", "--start", "policy", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["success"] and out["max_violation"] <= 1e-6


def test_relabel_keeps_verified_labels_within_the_tolerance(tmp_path, capsys):
    import numpy as np

    from uvms_gym import HoverProblem, load_spec
    from uvms_gym.tasks import parse_tasks

    data, relabelled = tmp_path / "expert.jsonl", tmp_path / "relabelled.jsonl"
    argv = ["dataset", "--n", "5", "--seed", "6", "--multistart-k", "2", "--workers", "1", "--out", str(data)]
    assert main([*argv, "--quiet"]) == 0
    assert main(["dataset-relabel", str(data), "--out", str(relabelled), "--tol", "0.01", "--quiet"]) == 0
    before, after = load_dataset(data, successful_only=False), load_dataset(relabelled, successful_only=False)
    assert [r["index"] for r in before] == [r["index"] for r in after]
    problem = HoverProblem(load_spec())
    changed = 0
    for old, new, task in zip(before, after, parse_tasks([r["task"] for r in after]), strict=True):
        assert new["success"] == old["success"]
        if not new["success"] or "best_objective" not in new:
            continue
        changed += 1
        assert new["best_objective"] >= old["objective"] - 1e-9
        assert new["objective"] >= 0.99 * new["best_objective"]
        # the new label is a verified optimum of its own task
        report = problem.verify_point(
            np.array(new["eta"]),
            np.array(new["q"]),
            np.array(new["lam"]),
            task.pose,
            np.array(new["thrust"]),
            task.force_axis,
            task.moment_axis,
        )
        assert report.ok
    assert changed >= 1
    assert main(["dataset-relabel", str(data), "--out", str(relabelled), "--tol", "1.5"]) != 0
    assert "tol" in capsys.readouterr().err


# ---------------------------------------------------------------- rl-baselines, rl-ship, rl-merge
def test_rl_baselines_passes_its_flags_and_the_command_line(tmp_path, capsys, monkeypatch):
    from uvms_gym.train import baselines

    calls = []

    def fake(*args, **kwargs):
        calls.append((args, kwargs))
        return {"best": {"run": "r"}, "meta": {"wall_time_s": 1.5}}

    monkeypatch.setattr(baselines, "baselines", fake)
    out = tmp_path / "rl"
    argv = ["rl-baselines", "--out", str(out), "--steps", "10", "--seeds", "3", "4", "--condition", "0"]
    argv += ["--condition", "5:hp.yml:7", "--curves-json", str(tmp_path / "c.json"), "--jobs", "2"]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out) == {"best": {"run": "r"}, "wall_time_s": 1.5}
    (args, kwargs) = calls[0]
    assert args == (str(out), "ppo", 10, (3, 4), 20, 5000, 10, 100, str(tmp_path / "c.json"), None, 2)
    assert kwargs == {"command": "uvms-gym " + " ".join(argv), "conditions": [(0, None, None), (5, "hp.yml", 7)]}
    assert out.is_dir()  # the output directory was checked (created) before the runs


@pytest.mark.parametrize("condition", ["x", "1:a:b", "1:2:3:4", ""])
def test_rl_baselines_refuses_a_bad_condition_in_one_line(tmp_path, capsys, condition):
    assert main(["rl-baselines", "--out", str(tmp_path / "rl"), "--condition", condition]) == 2
    err = capsys.readouterr().err
    assert err.startswith("uvms-gym: error: --condition: expected DEMOS[:YAML[:STEPS]]") and err.count("\n") == 1


def test_rl_ship_reads_the_run_summary(tmp_path, capsys, monkeypatch):
    from uvms_gym.train import baselines

    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_text(json.dumps(SUMMARY | {"algo": "sac"}))
    calls = []
    monkeypatch.setattr(
        baselines, "ship_agent", lambda *a: calls.append(a) or {"heldout_success_rate": 1.0, "heldout_failures": [3]}
    )
    assert main(["rl-ship", "--model", str(run / "best_model.zip"), "--out", str(tmp_path / "agent")]) == 0
    assert json.loads(capsys.readouterr().out) == {"heldout_success_rate": 1.0}
    model, algo, summary, episodes, ship = calls[0]
    assert (str(model), algo, summary["algo"], episodes, ship) == (
        str(run / "best_model.zip"),
        "sac",
        "sac",
        100,
        str(tmp_path / "agent"),
    )


SUMMARY = {"algo": "ppo", "env": "uvms_gym/ValveTurn-v1", "steps": 10, "curve": []}


@pytest.mark.parametrize(
    "summary, match",
    [
        (None, "cannot read summary"),
        ("{not json", "not valid JSON"),
        ('["ppo"]', "expected a JSON object"),
        *[(json.dumps({k: v for k, v in SUMMARY.items() if k != key}), f"{key}: missing") for key in SUMMARY],
        (json.dumps(SUMMARY | {"steps": "10"}), "steps: missing or not an integer"),
    ],
)
def test_rl_ship_refuses_a_bad_summary_in_one_line(tmp_path, capsys, summary, match):
    if summary is not None:
        (tmp_path / "summary.json").write_text(summary)
    assert main(["rl-ship", "--model", str(tmp_path / "model.zip"), "--out", str(tmp_path / "agent")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("uvms-gym: error:") and match in err and err.count("\n") == 1


def test_rl_merge_writes_one_curves_json(tmp_path, capsys):
    def doc(n_demos, best):
        run = {"algo": "ppo", "seed": 0, "from_scratch": n_demos == 0, "demos": n_demos, "curve": []}
        return {
            "runs": [run],
            "conditions": [[n_demos, None, 10]],
            "eval": {"freq_env_steps": 1000, "episodes": 5, "seeds_from": "10_000 + seed"},
            "meta": {"command": f"c{n_demos}", "wall_time_s": 1.0},
            "best": {"run": best},
        }

    (tmp_path / "a.json").write_text(json.dumps(doc(0, "scratch")))
    (tmp_path / "b.json").write_text(json.dumps(doc(20, "demos")))
    out = tmp_path / "merged" / "m.json"
    assert main(["rl-merge", str(tmp_path / "a.json"), str(tmp_path / "b.json"), "--out", str(out)]) == 0
    assert capsys.readouterr().out == f"{out}: 2 runs\n"
    assert [r["demos"] for r in json.loads(out.read_text())["runs"]] == [0, 20]
    assert main(["rl-merge", str(tmp_path / "a.json"), str(tmp_path / "nope.json"), "--out", str(out)]) == 2
    assert "nope.json" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["intervene", "--seed", "-1"], "--seed"),
        (["valve-sweep", "--seed", "-2"], "--seed"),
        (["train", "--seed", "-1"], "--seed"),
        (["rl-train", "--steps", "1", "--out", "o", "--seed", "-1"], "--seed"),
        (["rl-eval", "--seed", "-1"], "--seed"),
        (["rl-baselines", "--out", "o", "--seeds", "0", "-1"], "--seeds"),
        (["rl-baselines", "--out", "o", "--jobs", "0"], "--jobs"),
    ],
)
def test_a_negative_seed_or_no_jobs_is_refused_naming_the_flag(argv, flag, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and f"argument {flag}: expected a" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # refused before anything was written


@pytest.mark.parametrize(
    "command",
    [["rl-eval", "--agent", "expert", "--episodes", "1"], ["rl-train", "--steps", "10", "--out", "OUT"]],
)
def test_rl_commands_build_their_env_on_the_given_scene(tmp_path, capsys, command):
    """--scene reaches the env: a panel the arm cannot reach is the env's own one-line start error, naming it."""
    scene = tmp_path / "far.toml"
    scene.write_text('[scene]\nname = "far_panel"\npanel_x = -5.0\n')
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in command]
    assert main([*argv, "--quiet", "--scene", str(scene)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("uvms-gym: error: spec 'girona500_arm5e'") and "scene 'far_panel'" in err
    assert "no hovering configuration" in err
