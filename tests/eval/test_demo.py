"""The demo on every shipped spec: its platform's scene, distribution and case poses, its checks,
and a failed check's non-zero status."""

import numpy as np
import pytest

from uvms_gym.eval import demo
from uvms_gym.eval.case_studies import CASES, cases_for, platform_of, run_case_study
from uvms_gym.scene import VALVE_PANEL, get_scene
from uvms_gym.spec import load_spec
from uvms_gym.tasks import DEFAULT_DISTRIBUTION, get_distribution

SHIPPED = ["girona500_arm5e", "bluerov2_heavy_alpha5"]


def test_each_spec_runs_in_its_platforms_scene_and_distribution():
    assert platform_of(load_spec("girona500_arm5e")) == ("valve_panel", "default")
    assert platform_of(load_spec("bluerov2_heavy_alpha5")) == ("bluerov2_heavy_alpha5", "bluerov2_heavy_alpha5")


def test_the_thesis_poses_are_kept_for_the_girona500_and_derived_for_another_platform():
    assert cases_for(VALVE_PANEL, DEFAULT_DISTRIBUTION) is CASES
    scene, dist = get_scene("bluerov2_heavy_alpha5"), get_distribution("bluerov2_heavy_alpha5")
    derived = cases_for(scene, dist)
    lo, hi = dist.bounds[:, 0], dist.bounds[:, 1]
    for n, case in derived.items():
        thesis = CASES[n]
        np.testing.assert_allclose(case.start_pose[:3], 0.5 * np.array(thesis.start_pose[:3]))  # a half-size panel
        assert np.all(np.array(case.start_pose[3:]) >= lo[3:]) and np.all(np.array(case.start_pose[3:]) <= hi[3:])
        assert np.all(np.array(case.goal_pose) >= lo) and np.all(np.array(case.goal_pose) <= hi)
        assert (case.w, case.method) == (thesis.w, thesis.method) and "derived" in case.title
    assert derived[4].start_pose == derived[1].start_pose and derived[4].goal_pose == derived[1].goal_pose


def test_a_case_study_of_another_platform_is_planned_in_its_own_scene(tmp_path):
    data = run_case_study(1, tmp_path, n_steps=4, render=False, spec=load_spec("bluerov2_heavy_alpha5"))
    assert data["scene"] == "bluerov2_heavy_alpha5"
    assert data["start_pose"][0] == pytest.approx(0.5 * CASES[1].start_pose[0])
    assert data["summary"]["all_success"], data["summary"]["checks"]


@pytest.mark.parametrize("name", SHIPPED)
def test_the_quick_demo_passes_its_checks_on_every_shipped_spec(name, tmp_path, capsys):
    status = demo.run_demo(load_spec(name), tmp_path, n_steps=8, warm_tasks=2, render=False)
    captured = capsys.readouterr()
    text = captured.out
    assert "running case study 1 (8 poses)" in captured.err  # the long stage says what runs
    assert status == 0, text
    scene, distribution = platform_of(load_spec(name))
    assert f"scene {scene!r}, task distribution {distribution!r}" in text
    assert "FAIL" not in text and text.count("PASS") == 7  # 3 per case, and case 4 against case 1


def test_a_failed_check_gives_a_non_zero_status(tmp_path, monkeypatch, capsys):
    summary = {"exact_solves": 1, "median_step_time_s": 0.001, "final_objective": 1.0, "max_violation": 0.0}
    summary |= {"all_success": True, "checks": ["PASS: fine"]}
    monkeypatch.setattr(demo, "run_case_study", lambda n, out, **kw: {"summary": dict(summary)})
    monkeypatch.setattr(demo, "_warm_start_table", lambda *a, **kw: "")
    monkeypatch.setattr(demo, "compare_cases", lambda results: ["PASS: case 4 ends where case 1 ends"])
    assert demo.run_demo(load_spec(), tmp_path, render=False) == 0
    monkeypatch.setattr(demo, "compare_cases", lambda results: ["FAIL: case 4 ends where case 1 ends"])
    assert demo.run_demo(load_spec(), tmp_path, render=False) == 1
    assert "1 check(s) failed:\n  FAIL: case 4" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_the_full_demo_passes_on_every_shipped_spec(name, tmp_path, capsys, monkeypatch):
    from tests.models._render import gl_unavailable_reason

    render = gl_unavailable_reason() is None
    captions = []
    from uvms_gym.models import rendering

    original = rendering.save_snapshot
    monkeypatch.setattr(
        rendering, "save_snapshot", lambda img, cap, path: (captions.append(cap), original(img, cap, path))
    )
    assert demo.run_demo(load_spec(name), tmp_path, render=render) == 0, capsys.readouterr().out
    if render:
        assert (tmp_path / "uvms_valve_panel.png").stat().st_size > 0
        assert any("case 1 (resolve), step 20/99, t = " in c for c in captions), captions
