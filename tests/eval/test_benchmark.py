"""Benchmark harness: schema, verified successes only, crashes recorded, README regeneration."""

import json

import pytest

from uvms_gym.cli import main
from uvms_gym.eval.benchmark import run_benchmark
from uvms_gym.eval.report import BEGIN, END, update_readme
from uvms_gym.tasks import Task, sample_tasks

KEYS = {
    "task",
    "start",
    "solver",
    "success",
    "status",
    "iterations",
    "solve_time_s",
    "objective",
    "max_violation",
    "eta",
    "q",
    "lam",
}


@pytest.fixture(scope="module")
def out():
    tasks = sample_tasks(3, seed=2) + [Task(pose=[0, 0, 5.0, 0, 0, 0], w=0.5)]
    return run_benchmark(tasks, starts=("cold", "multistart"), solvers=("ipopt",), multistart_k=2)


def test_schema_and_verified_success(out):
    assert len(out["results"]) == 4 * 2
    for r in out["results"]:
        assert KEYS <= set(r)
        if r["success"]:
            assert r["status"] == "success" and r["max_violation"] <= 1e-6
    unreachable = [r for r in out["results"] if r["task"] == 3]
    assert all(r["status"] == "infeasible" and not r["success"] for r in unreachable)
    for s in out["summary"].values():
        assert 0 <= s["success_rate"] <= 1 and s["n"] == 4


def test_a_crashing_solve_is_recorded_and_the_run_goes_on(monkeypatch):
    import uvms_gym.eval.benchmark as bm

    calls = {"n": 0}
    real = bm._solve_one

    def flaky(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 1:
            raise RuntimeError("boom")
        return real(*args, **kwargs)

    monkeypatch.setattr(bm, "_solve_one", flaky)
    res = run_benchmark(sample_tasks(2, seed=3), starts=("cold",), solvers=("ipopt",))
    assert res["results"][0]["status"] == "error" and "boom" in res["results"][0]["message"]
    assert res["results"][1]["status"] in {"success", "failed", "infeasible"}


def test_cli_and_readme_regeneration(tmp_path, capsys):
    tasks = tmp_path / "tasks.json"
    assert main(["tasks", "--n", "2", "--seed", "0", "--out", str(tasks)]) == 0
    res = tmp_path / "bench.json"
    assert (
        main(["benchmark", "--tasks", str(tasks), "--json", str(res), "--quiet", "--plots", str(tmp_path / "p")]) == 0
    )
    data = json.loads(res.read_text())
    assert data["meta"]["n_tasks"] == 2 and (tmp_path / "p" / "solve_time_cdf.png").exists()
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n{BEGIN}\nold\n{END}\ntail\n")
    update_readme(res, readme)
    text = readme.read_text()
    assert "\nold\n" not in text and "cold/ipopt" in text and text.endswith("tail\n")


def test_path_benchmark_smoke(tmp_path, capsys):
    out = tmp_path / "paths.json"
    assert main(["benchmark-paths", "--n", "1", "--steps", "6", "--no-cases", "--no-policy", "--quiet", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    row = data["paths"][0]
    assert row["n_steps"] == 6 and {"tracker_resolves", "max_gap", "tracker_max_violation"} <= set(row)
    if row["tracker_max_violation"] is not None:
        assert row["tracker_max_violation"] <= 1e-6
