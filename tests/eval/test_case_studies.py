"""The thesis case studies (sec. 4.2-4.3): JSON schema, thesis observations, outputs."""

import json

import numpy as np
import pytest

from uvms_gym.eval.case_studies import CASES, case_summary_text, compare_cases, first_solution, run_case_study
from uvms_gym.optim import HoverProblem


@pytest.fixture(scope="module")
def problem(spec):
    return HoverProblem(spec, w=0.9)


STEP_KEYS = {"pose", "eta", "q", "lam", "thrust", "joint_torque", "status", "exact_solve", "time_s"}
SUMMARY_KEYS = {
    "exact_solves",
    "median_step_time_s",
    "final_objective",
    "final_lam",
    "max_violation",
    "all_success",
    "final_eta",
    "final_q",
    "checks",
}


def _check_schema(data, n, n_steps):
    assert data["case"] == n and data["method"] in ("resolve", "sensitivity")
    assert len(data["steps"]) == n_steps
    for step in data["steps"]:
        assert STEP_KEYS <= set(step)
        assert len(step["pose"]) == 6 and len(step["eta"]) == 6 and len(step["q"]) == 4
        assert len(step["lam"]) == 2 and len(step["thrust"]) == 5 and len(step["joint_torque"]) == 4
        assert isinstance(step["status"], str) and isinstance(step["exact_solve"], bool)
        assert isinstance(step["time_s"], float)
    assert SUMMARY_KEYS <= set(data["summary"])


def test_cases_table():
    assert set(CASES) == {1, 2, 3, 4}
    assert CASES[4].start_pose == CASES[1].start_pose and CASES[4].goal_pose == CASES[1].goal_pose
    assert CASES[4].method == "sensitivity" and all(CASES[n].method == "resolve" for n in (1, 2, 3))
    assert [CASES[n].w for n in (1, 2, 3, 4)] == [0.9, 0.9, 0.0, 0.9]


def test_short_case_1_writes_the_json_schema(tmp_path, problem):
    data = run_case_study(1, tmp_path, n_steps=10, render=False, problem=problem)
    on_disk = json.loads((tmp_path / "case-1.json").read_text())
    assert on_disk == json.loads(json.dumps(data))
    _check_schema(on_disk, 1, 10)
    s = on_disk["summary"]
    assert s["all_success"] and s["max_violation"] <= 1e-6
    assert all(c.startswith("PASS") for c in s["checks"]), s["checks"]
    text = case_summary_text(on_disk)
    assert "Case 1" in text and "PASS" in text


def test_first_pose_multistart(problem):
    sol = first_solution(problem, CASES[3].start_pose, w=0.0)
    assert sol.success
    np.testing.assert_allclose(sol.eta[3:5], 0.0, atol=1e-12)


def test_unknown_case_raises(tmp_path):
    with pytest.raises(ValueError, match="case"):
        run_case_study(7, tmp_path)


@pytest.mark.slow
def test_full_case_studies_reproduce_the_thesis_observations(tmp_path):
    results = {n: run_case_study(n, tmp_path, render=True) for n in (1, 2, 3, 4)}
    for n, data in results.items():
        _check_schema(data, n, 100)
        assert data["summary"]["all_success"], case_summary_text(data)
        assert all(c.startswith("PASS") for c in data["summary"]["checks"]), data["summary"]["checks"]
        for name in (f"case-{n}-vehicle.png", f"case-{n}-joints.png", f"case-{n}-lambda.png"):
            assert (tmp_path / name).stat().st_size > 0
        for k in (0, 20, 40, 60, 80, 99):
            assert (tmp_path / f"case-{n}-step-{k:03d}.png").stat().st_size > 0
    assert results[4]["summary"]["exact_solves"] < results[1]["summary"]["exact_solves"]
    checks = compare_cases(results)
    assert len(checks) == 2 and all(c.startswith("PASS") for c in checks), checks


def test_short_case_4_writes_plots_and_snapshots(tmp_path, problem, monkeypatch):
    from uvms_gym.models import rendering

    shown, original = [], rendering.Renderer.render

    def render(self, data):  # where the camera looked, and where the vehicle was
        image = original(self, data)
        shown.append((self.lookat(), data.xpos[self.model.body("vehicle").id].copy()))
        return image

    monkeypatch.setattr(rendering.Renderer, "render", render)
    captions, save = [], rendering.save_snapshot
    monkeypatch.setattr(rendering, "save_snapshot", lambda img, cap, path: (captions.append(cap), save(img, cap, path)))
    data = run_case_study(4, tmp_path, n_steps=3, render=True, problem=problem)
    assert [c.split(", t = ")[0] for c in captions] == [f"case 4 (sensitivity), step {k}/2" for k in (0, 2)]
    assert all(" s of planning" in c for c in captions)
    assert len(shown) == 2 and all(np.allclose(a, v) for a, v in shown)  # the camera follows the vehicle
    assert data["method"] == "sensitivity"
    files = data["files"]["plots"] + data["files"]["snapshots"]
    assert "case-4-step-000.png" in files and "case-4-step-002.png" in files
    import matplotlib.pyplot as plt

    img = plt.imread(tmp_path / "case-4-step-000.png")
    assert img.shape[:2] == (600, 800) and img.std() > 0.05  # not a blank frame
