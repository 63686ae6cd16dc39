"""Expert data and training commands end to end on a tiny problem (seconds, not minutes)."""

import json

import pytest

from uvms_gym.cli import main
from uvms_gym.policies import NearestNeighbourStart, WarmStart
from uvms_gym.train.dataset import load_dataset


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
