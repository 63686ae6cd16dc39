"""The ``auto`` route's last path: IPOPT from the geometric cold start after IPOPT from a learned start fails."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import uvms_gym
from uvms_gym.eval.report import route_table
from uvms_gym.optim import HoverProblem

ROOT = Path(__file__).resolve().parents[2]


def _task(i: int) -> dict:
    tasks = json.loads((ROOT / "docs/results/rexrov2_tasks_40.json").read_text())
    return (tasks["tasks"] if isinstance(tasks, dict) else tasks)[i]


def test_a_bad_learned_start_falls_back_to_the_cold_start():
    # Task 12 of the work-class ROV's held-out suite: its 200-example policy's start leads IPOPT
    # nowhere, the geometric cold start solves it (docs/results/rexrov2_warm_40.json).
    spec = uvms_gym.load_spec("rexrov2_oberon7")
    problem = HoverProblem(spec, scene="rexrov2_oberon7")
    task = _task(12)
    pose, w = np.array(task["pose"]), task["w"]
    assert not problem.solve(pose, start="policy", solver="ipopt", w=w).success
    sol = problem.solve(pose, start="policy", solver="auto", w=w)
    assert sol.success and sol.route == "cold" and sol.max_violation <= 1e-6
    cold = problem.solve(pose, start="cold", solver="ipopt", w=w)
    assert np.isclose(sol.objective, cold.objective, rtol=1e-9)  # the same path as start="cold"
    # A start that is the cold start itself gets no second try.
    again = problem.solve(pose, start="cold", solver="auto", w=w)
    assert again.route != "cold"


def test_the_route_table_counts_the_cold_path():
    out = {
        "summary": {
            "policy/auto": {
                "routes": {"interior": {"n": 3, "median_time_s": 1e-3}, "cold": {"n": 1, "median_time_s": 0.05}}
            }
        }
    }
    table = route_table(out)
    assert "IPOPT from the cold start" in table and "| policy/auto | 3 (1.0 ms) | 0 | 1 (50.0 ms) | 0 |" in table
