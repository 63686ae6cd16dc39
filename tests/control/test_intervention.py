"""The controller loop: a seeded intervention, the grasp configurations, the CLI's one-line errors."""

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


@pytest.mark.parametrize("command", [["intervene", "--episodes", "1"], ["push-test"]])
def test_a_grasp_pose_without_optimum_exits_2_with_one_line(capsys, recwarn, heavy_spec_file, command):
    assert main([*command, "--spec", heavy_spec_file]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    assert err.startswith("uvms-gym: error: spec 'heavy_girona': no optimal configuration at the grasp pose")
    assert "nominal" in err  # what to try
    # The cold-start notice tells the truth: these commands have no --policy flag.
    notes = [str(w.message) for w in recwarn]
    assert any("no shipped warm-start policy was trained for spec 'heavy_girona'" in m for m in notes), notes
    assert not any("--policy" in m for m in notes), notes


def test_grasp_pose_error_is_a_value_error_naming_the_spec(heavy_spec_file):
    import warnings

    from uvms_gym.control.configurations import GraspPoseError, grasp_configuration
    from uvms_gym.spec import load_spec

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(GraspPoseError, match=r"^spec 'heavy_girona': no optimal configuration") as info:
            grasp_configuration(load_spec(heavy_spec_file), "optimal")
    assert isinstance(info.value, ValueError) and isinstance(info.value, RuntimeError)  # RuntimeError as before
