"""The controller loop: a seeded intervention, the grasp configurations, the CLI's one-line errors."""

import json

import numpy as np
import pytest

from uvms_gym.cli import main
from uvms_gym.control.intervention import Intervention
from uvms_gym.geometry import so3_log
from uvms_gym.models.pinocchio_model import PinocchioModel


def test_seeded_intervention_succeeds_deterministically(optimal, env):
    a = optimal.episode(env, 7)
    b = optimal.episode(env, 7)
    a.pop("_frames"), b.pop("_frames")
    assert a["success"] and a["grasped"] and not a["collision"] and a["stop_reason"] == "success"
    assert abs(a["valve_angle"] - env.target_angle_default) <= env.angle_tolerance
    assert a["max_thrust_fraction"] <= 1.0 and a["max_joint_torque_fraction"] <= 1.0
    a["approach_plan"].pop("plan_time_s"), b["approach_plan"].pop("plan_time_s")
    a["approach_plan"].pop("median_tracked_step_s"), b["approach_plan"].pop("median_tracked_step_s")
    assert a == b  # same seed, same episode (timings aside)
    assert a["approach_plan"]["failed_steps"] == 0


def test_configurations(spec, optimal):
    nominal = Intervention(spec, "nominal").grasp
    model = PinocchioModel(spec)
    for g in (optimal.grasp, nominal):
        p, R = model.fk(g.eta, g.q)
        assert np.linalg.norm(p) < 1e-6 and np.linalg.norm(so3_log(R)) < 1e-6  # EE at the handle, into the panel
        assert g.predicted_margin_free >= g.predicted_margin - 1e-9 >= -1e-9
    assert np.allclose(nominal.eta[3:], 0.0)  # level, facing the panel: yaw = EE yaw = 0
    assert optimal.grasp.predicted_margin >= nominal.predicted_margin


@pytest.mark.parametrize(
    "argv, field",
    [
        (["intervene", "--valve-friction", "-1"], "valve-friction"),
        (["intervene", "--configuration", "sideways"], "configuration"),
        (["intervene", "--w", "1.5"], "w"),
        (["push-test", "--w", "-0.1"], "w"),
        (["push-test", "--configuration", "x"], "configuration"),
        (["valve-sweep", "--frictions", "1,-2"], "frictions"),
        (["valve-sweep", "--episodes", "0"], "episodes"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(capsys, argv, field):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("uvms-gym: error: " + field)


# ------------------------------------------------------------------ no traceback for a spec without a grasp pose
@pytest.fixture(scope="module")
def heavy_spec_file(tmp_path_factory):
    """The Girona500 with a third of its volume: 950 N net weight against ~200 N of heave thrust, so
    no hovering configuration exists anywhere (the grasp pose has no optimum)."""
    from importlib import resources

    text = (resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text()
    text = text.replace('name = "girona500_arm5e"', 'name = "heavy_girona"')
    text = text.replace("volume = 0.147543 ", "volume = 0.05 ")
    assert "volume = 0.05 " in text
    path = tmp_path_factory.mktemp("spec") / "heavy_girona.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(
    "command, what",
    [
        (["intervene", "--episodes", "1"], "no optimal configuration at the grasp pose"),
        (["push-test"], "no optimal configuration at the grasp pose"),
        (["rl-eval", "--agent", "expert", "--episodes", "1"], "no hovering configuration with the EE at the valve"),
    ],
)
def test_a_start_that_cannot_be_found_exits_2_with_one_line_naming_spec_and_scene(
    capsys, recwarn, heavy_spec_file, command, what
):
    assert main([*command, "--spec", heavy_spec_file]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    assert err.startswith("uvms-gym: error: spec 'heavy_girona'") and what in err and "scene 'valve_panel'" in err
    # No bare cold solve and no flag that does not exist: the notices never say "pass --policy".
    notes = [str(w.message) for w in recwarn]
    assert not any("--policy" in m or "cold start" in m for m in notes), notes


def test_grasp_pose_error_is_a_value_error_naming_the_spec(heavy_spec_file):
    import warnings

    from uvms_gym.control.configurations import GraspPoseError, grasp_configuration
    from uvms_gym.spec import load_spec

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(GraspPoseError, match=r"^spec 'heavy_girona', scene 'valve_panel': no optimal") as info:
            grasp_configuration(load_spec(heavy_spec_file), "optimal")
    assert isinstance(info.value, ValueError) and isinstance(info.value, RuntimeError)  # RuntimeError as before


# ------------------------------------------------------------------ another platform, its scene and policy
@pytest.mark.slow
def test_intervene_on_another_platform_with_its_scene_runs_and_records_them(tmp_path, capsys):
    out = tmp_path / "i.json"
    argv = ["intervene", "--episodes", "1", "--quiet", "--json", str(out)]
    argv += ["--spec", "bluerov2_heavy_alpha5", "--scene", "bluerov2_heavy_alpha5"]
    assert main(argv) == 0
    assert "Traceback" not in capsys.readouterr().err
    res = json.loads(out.read_text())
    assert res["meta"]["spec"] == "bluerov2_heavy_alpha5" and res["meta"]["scene"] == "bluerov2_heavy_alpha5"
    assert res["episodes"][0]["valve_friction"] == 0.3  # the scene's valve, so the env got the scene
    assert res["meta"]["grasp"]["start"] == "policy"  # the spec's shipped policy seeded the plan
    assert res["summary"]["success_rate"] == 1.0 and not res["summary"]["limit_exceeded"]


@pytest.mark.slow
def test_intervene_passes_scene_and_policy_through_to_the_env_and_the_plan(tmp_path, capsys):
    from importlib import resources

    scene = tmp_path / "stiff_valve.toml"
    scene.write_text('[scene]\nname = "stiff_valve"\nvalve_friction = 1.25\n')
    policy = str(resources.files("uvms_gym") / "data" / "policies" / "warm_start")
    out = tmp_path / "i.json"
    argv = ["intervene", "--episodes", "1", "--quiet", "--json", str(out), "--scene", str(scene), "--policy", policy]
    assert main(argv) == 0
    res = json.loads(out.read_text())
    assert res["meta"]["scene"] == "stiff_valve" and res["meta"]["policy"] == policy
    assert res["episodes"][0]["valve_friction"] == 1.25  # the env was built on the given scene
    assert res["meta"]["grasp"]["start"] == "policy"
    assert res["summary"]["success_rate"] == 1.0


def test_set_point_rates_are_the_plans_motion_and_ignore_a_re_solve_step():
    """The fed-forward rates of a plan: its linear, angular ({I}, at any roll and pitch) and joint velocity;
    a one-step jump of the set-point (an exact re-solve) is not a velocity."""
    from uvms_gym.control.intervention import _rates
    from uvms_gym.geometry import matrix_to_rpy, rpy_to_matrix

    dt, n = 0.02, 60
    v, w, qd = np.array([0.1, -0.05, 0.02]), np.array([0.1, -0.2, 0.3]), np.array([0.4, -0.1])
    R0 = rpy_to_matrix([0.3, -0.4, 1.0])
    xs = []
    for k in range(n):
        t = k * dt
        th = np.linalg.norm(w) * t
        a = w / np.linalg.norm(w)
        K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        R = (np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K) @ R0  # rotating at w in {I}
        xs.append(np.concatenate([v * t, matrix_to_rpy(R), qd * t]))
    xs = np.array(xs)
    xs[30:, 6:] += 0.05  # a re-solve steps the joints within one control step
    r = _rates(xs, dt)
    inner = slice(3, n - 3)
    np.testing.assert_allclose(r[inner, :3], np.broadcast_to(v, (n - 6, 3)), atol=1e-9)
    np.testing.assert_allclose(r[inner, 3:6], np.broadcast_to(w, (n - 6, 3)), atol=1e-6)
    away = np.r_[3:27, 34 : n - 3]  # the joints away from the step: their rate exactly
    np.testing.assert_allclose(r[away, 6:], np.broadcast_to(qd, (away.size, 2)), atol=1e-9)
    assert np.all(np.abs(r[:, 6:]) <= np.abs(qd) + 1e-9)  # at the step no more than the plan's rate: no spike
    np.testing.assert_array_equal(r[-1], 0.0)  # the plan ends at rest
