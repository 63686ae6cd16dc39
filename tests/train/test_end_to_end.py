"""The issue's done-criterion on a small scale: a user's spec file and task-distribution file go
tasks -> dataset -> train -> benchmark --starts cold,policy, and the policy start solves >= 97 % of
the tasks any start solves, faster (median time) than the cold start. Slow: about 4 minutes on 2 cores.

The user's spec is derived from the spec under test (every thrust limit scaled by 0.8, renamed), so
no shipped policy serves it and nothing here depends on the default platform's numbers."""

import json
import re
from importlib import resources

import pytest

from uvms_gym.cli import main


@pytest.mark.slow
def test_a_users_spec_and_distribution_train_a_policy_that_beats_cold(tmp_path, spec):
    text = (resources.files("uvms_gym") / "data" / f"{spec.name}.toml").read_text()
    text = text.replace(f'name = "{spec.name}"', 'name = "user_weak_thrusters"', 1)
    for key in ("u_min", "u_max"):
        values = getattr(spec.thrusters, key) * 0.8
        text = re.sub(rf"^{key} = \[.*?\]", f"{key} = {[float(v) for v in values]}", text, count=1, flags=re.M | re.S)
    (tmp_path / "user.toml").write_text(text)
    (tmp_path / "box.toml").write_text(
        "[tasks]\nx = [-0.8, -0.1]\ny = [-0.6, 0.6]\nz = [-0.4, 0.4]\nroll = [-1.0, 1.0]\n"
        "pitch = [-0.4, 0.4]\nyaw = [-0.6, 0.6]\nw = [0.0, 0.5, 0.9]\n"
    )
    platform = ["--spec", str(tmp_path / "user.toml")]
    box = ["--distribution", str(tmp_path / "box.toml")]
    data, out, tasks = tmp_path / "expert.jsonl", tmp_path / "policy", tmp_path / "tasks.json"
    assert main(["dataset", "--n", "200", "--seed", "1", "--multistart-k", "4", "--workers", "2", "--quiet",
                 *platform, *box, "--out", str(data)]) == 0  # fmt: skip
    assert main(["train", "--steps", "0", *platform, *box, "--bc-data", str(data), "--out", str(out), "--quiet"]) == 0
    assert main(["tasks", "--n", "60", "--seed", "2026", *platform, *box, "--out", str(tasks)]) == 0
    bench = tmp_path / "bench.json"
    assert main(["benchmark", "--tasks", str(tasks), "--starts", "cold,policy", "--policy", str(out / "warm_start"),
                 "--workers", "2", *platform, "--json", str(bench), "--quiet"]) == 0  # fmt: skip
    summary = json.loads(bench.read_text())["summary"]
    cold, policy = summary["cold/ipopt"], summary["policy/ipopt"]
    assert policy["solvable_success_rate"] >= 0.97, summary
    assert policy["median_time_s"] < cold["median_time_s"], summary
