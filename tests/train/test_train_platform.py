"""Training for another platform in one command: `uvms-gym train --spec FILE --distribution FILE
--bc-data DATA --out DIR --steps 0` trains on that spec and box, records them in the card, and the
policy serves that spec only; data of another spec or box is refused (tiny runs, seconds)."""

import json
from importlib import resources

import pytest

from uvms_gym.cli import main
from uvms_gym.optim import HoverProblem
from uvms_gym.policies import NearestNeighbourStart, PolicyLoadError, WarmStart
from uvms_gym.spec import load_spec, spec_hash
from uvms_gym.tasks import load_distribution, sample_tasks

HP = (
    "uvms_gym/HoverConfig-v1:\n  n_timesteps: 100\n  policy: MlpPolicy\n  learning_rate: 0.001\n"
    "  learning_starts: 10\n  batch_size: 8\n  gamma: 0.0\n  policy_kwargs:\n    net_arch: [16, 16]\n"
    "  bc:\n    epochs: 5\n    batch_size: 8\n    learning_rate: 0.001\n"
)
DIST = "[tasks]\nx = [-0.6, -0.2]\ny = [-0.3, 0.3]\nz = [-0.2, 0.2]\nroll = [-0.3, 0.3]\npitch = [-0.2, 0.2]\nyaw = [-0.3, 0.3]\nw = [0.5, 0.9]\n"


@pytest.fixture(scope="module")
def platform(tmp_path_factory, spec):
    """A user's spec file (the spec under test, renamed: another content hash), a distribution file,
    and a 6-task dataset made for them."""
    d = tmp_path_factory.mktemp("platform")
    text = (resources.files("uvms_gym") / "data" / f"{spec.name}.toml").read_text()
    (d / "mine.toml").write_text(text.replace(f'name = "{spec.name}"', 'name = "mine"', 1))
    (d / "box.toml").write_text(DIST)
    (d / "hp.yml").write_text(HP)
    data = d / "expert.jsonl"
    argv = ["dataset", "--n", "6", "--seed", "2", "--multistart-k", "1", "--workers", "1", "--quiet"]
    assert main([*argv, "--spec", str(d / "mine.toml"), "--distribution", str(d / "box.toml"), "--out", str(data)]) == 0
    return d


def _train(d, *extra):
    argv = ["train", "--bc-data", str(d / "expert.jsonl"), "--hyperparams", str(d / "hp.yml"), "--quiet", *extra]
    return main(argv)


def test_train_for_a_spec_file_records_the_platform_and_serves_only_it(platform, spec):
    d = platform
    out = d / "policy"
    args = ["--spec", str(d / "mine.toml"), "--distribution", str(d / "box.toml"), "--steps", "0", "--out", str(out)]
    assert _train(d, *args) == 0
    card = json.loads((out / "warm_start.json").read_text())
    mine = load_spec(str(d / "mine.toml"))
    assert card["spec"] == {"name": "mine", "sha256": spec_hash(mine)}
    assert card["distribution"] == load_distribution(d / "box.toml").to_dict()
    assert card["training"]["rl_steps"] == 0 and card["metrics"]["selected"] == "bc"  # --steps 0: cloning only
    assert card["training"]["bc_data"]["settings"]["spec_hash"] == spec_hash(mine)
    policy = WarmStart.load(out / "warm_start", spec=mine)
    np_obs = policy.decoder(mine).observation(sample_tasks(1, distribution=d / "box.toml")[0])[0]
    assert abs(np_obs[:3]).max() <= 1.0
    problem = HoverProblem(mine)
    problem.policy = policy
    task = sample_tasks(1, seed=0, distribution=d / "box.toml")[0]
    assert problem.solve(task.pose, start="policy", w=task.w).status in ("success", "infeasible", "failed")
    NearestNeighbourStart.load(out / "warm_start", spec=mine)  # the memory comes with the card's spec
    with pytest.raises(PolicyLoadError, match=f"trained for spec 'mine'.*not for spec '{spec.name}'"):
        WarmStart.load(out / "warm_start", spec=spec)
    with pytest.raises(PolicyLoadError, match=f"trained for spec 'mine'.*not for spec '{spec.name}'"):
        NearestNeighbourStart.load(out / "warm_start", spec=spec)
    # the CLI benchmark takes --policy for that spec, and refuses it for another
    tasks = d / "tasks.json"
    assert main(["tasks", "--n", "2", "--distribution", str(d / "box.toml"), "--out", str(tasks)]) == 0
    bench = ["benchmark", "--tasks", str(tasks), "--starts", "cold,policy,nearest", "--policy", str(out / "warm_start")]
    assert main([*bench, "--spec", str(d / "mine.toml"), "--json", str(d / "b.json"), "--quiet"]) == 0
    assert json.loads((d / "b.json").read_text())["meta"]["spec_hash"] == spec_hash(mine)
    assert main([*bench, "--json", str(d / "b2.json"), "--quiet"]) == 2


def test_a_policy_shipped_in_its_own_directory_serves_its_spec(platform, spec, monkeypatch):
    # Shipping another platform's policy = copying its train output directory under data/policies/.
    import shutil

    from uvms_gym.policies import warm_start

    d = platform
    if not (d / "policy" / "warm_start.json").exists():
        pytest.skip("needs the policy trained by the test above")
    shipped = d / "shipped"
    shutil.copytree(resources.files("uvms_gym") / "data" / "policies", shipped)
    shutil.copytree(d / "policy", shipped / "mine", ignore=shutil.ignore_patterns("tb", "eval", "checkpoints"))
    monkeypatch.setattr(warm_start, "_shipped_dir", lambda: shipped)
    mine = load_spec(str(d / "mine.toml"))
    task = sample_tasks(1, seed=0, distribution=d / "box.toml")[0]
    for start in ("policy", "nearest"):
        problem = HoverProblem(mine)
        problem.solve(task.pose, start=start, w=task.w)
        assert problem.provider(start).card["spec"]["name"] == "mine"
    assert HoverProblem(spec).provider("policy").card["spec"]["name"] == spec.name  # the default's still


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([], "was made for spec 'mine'"),  # the default spec
        (["--spec", "{d}/mine.toml", "--distribution", "default"], "was made with distribution 'box', not 'default'"),
        (["--spec", "{d}/mine.toml", "--steps", "-1"], "steps: expected a non-negative integer"),
    ],
)
def test_train_refuses_data_of_another_platform(platform, args, message, capsys):
    d = platform
    args = [a.format(d=d) for a in args]
    assert _train(d, *args, "--out", str(d / "refused")) == 2
    assert message in capsys.readouterr().err


def test_dataset_rows_record_the_distribution_and_scene_and_refuse_others(platform, capsys):
    from uvms_gym.train.store import load_dataset

    d = platform
    rows = load_dataset(d / "expert.jsonl", successful_only=False)
    assert rows[0]["settings"]["distribution"] == load_distribution(d / "box.toml").to_dict()
    assert "scene" not in rows[0]["settings"]  # the default scene is implied
    argv = ["dataset", "--n", "6", "--seed", "2", "--multistart-k", "1", "--workers", "1", "--quiet"]
    argv += ["--spec", str(d / "mine.toml"), "--out", str(d / "expert.jsonl")]
    assert main(argv) == 2  # resumed with the default distribution
    assert ', not "default"' in capsys.readouterr().err  # names the file's table, not the default
    (d / "deep.toml").write_text('[scene]\nname = "deep"\nseabed_z = 3.0\n')
    out = d / "deep.jsonl"
    assert main([*argv[:-1], str(out), "--distribution", str(d / "box.toml"), "--scene", str(d / "deep.toml")]) == 0
    assert load_dataset(out, successful_only=False)[0]["settings"]["scene"]["seabed_z"] == 3.0
    resume = [*argv[:-1], str(out), "--distribution", str(d / "box.toml")]
    assert main(resume) == 2 and "scene=" in capsys.readouterr().err  # the default scene is not the file's
