"""The closed loop: a seeded intervention, the friction limit, the push test, the configurations, the CLI."""

import json
from pathlib import Path

import numpy as np
import pytest

from uvms_gym.cli import main
from uvms_gym.control.intervention import Intervention, push_test, valve_sweep
from uvms_gym.control.report import kind, render
from uvms_gym.geometry import so3_log
from uvms_gym.models.pinocchio_model import PinocchioModel


@pytest.fixture(scope="module")
def optimal(spec):
    return Intervention(spec, "optimal")


@pytest.fixture(scope="module")
def env(optimal):
    e = optimal.make_env()
    yield e
    e.close()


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


def test_sweep_schema_and_the_friction_limit(spec, optimal):
    """Below the predicted margin the valve turns; well above it (the wrist's 10 N m) it cannot."""
    m = optimal.grasp.predicted_margin
    out = valve_sweep(
        spec,
        episodes=1,
        seed=3,
        frictions=[0.3 * m, 1.3 * m],
        configurations=("optimal",),
        interventions={"optimal": optimal},
    )
    assert set(out) == {"rows", "summary", "meta"}
    for r in out["rows"]:
        assert {"configuration", "valve_friction", "episodes", "success_rate", "predicted_margin"} <= set(r)
        assert r["episodes"] == 1 and 0.0 <= r["success_rate"] <= 1.0
        assert r["max_thrust_fraction"] <= 1.0 and r["max_joint_torque_fraction"] <= 1.0
    low, high = out["rows"]
    assert low["success_rate"] == 1.0 and high["success_rate"] == 0.0
    assert "saturation" in high["stop_reasons"]  # the safe stop, not a crash into the panel
    assert out["summary"]["optimal"]["measured_margin"] == low["valve_friction"]
    json.dumps(out)  # serialisable as is
    lines = render(out, "sweep.json", Path("."), None)  # the README block of `uvms-gym report`
    assert kind(out) == "valve_sweep" and any(f"| {low['valve_friction']:.2f} | 100% |" in line for line in lines)


def test_push_test_matches_the_lp(spec, optimal):
    out = push_test(spec, intervention=optimal, ramp_time=20.0)
    assert out["prediction_used"] == "level" and out["predicted"] == pytest.approx(optimal.grasp.predicted_margin)
    assert 0.9 <= out["measured_over_predicted"] <= 1.1
    assert out["max_thrust_fraction"] <= 1.0 and out["max_joint_torque_fraction"] <= 1.0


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


# ------------------------------------------------------------------ issue #21: no traceback, atomic outputs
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


def _planted(tmp_path, name):
    """``tmp_path/out/name`` as a symlink to a victim file outside; returns (link, victim)."""
    out = tmp_path / "out"
    out.mkdir(exist_ok=True)
    victim = tmp_path / f"victim_{name}"
    victim.write_text("precious")
    (out / name).symlink_to(victim)
    return out / name, victim


def test_frames_and_gif_are_written_atomically_never_through_a_symlink(tmp_path):
    from PIL import Image

    from uvms_gym.control.intervention import _write_frames

    links = [_planted(tmp_path, n) for n in ("frame_0000.png", "frame_0001.png", "episode.gif")]
    frames = [np.full((8, 10, 3), 40 * i, np.uint8) for i in range(3)]
    info = _write_frames(frames, tmp_path / "out", fps=10.0)
    assert info["frames"] == 3 and info["gif"] == str(tmp_path / "out" / "episode.gif")
    for link, victim in links:
        assert victim.read_text() == "precious"  # the planted link was replaced, not followed
        assert link.is_file() and not link.is_symlink()
    assert Image.open(tmp_path / "out" / "frame_0002.png").getpixel((0, 0)) == (80, 80, 80)
    assert getattr(Image.open(tmp_path / "out" / "episode.gif"), "n_frames", 1) == 3
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.endswith(".tmp")]


def test_sweep_plot_is_written_atomically(tmp_path):
    from uvms_gym.control.intervention import sweep_plot

    row = {"configuration": "optimal", "valve_friction": 1.0, "success_rate": 1.0, "max_thrust_fraction": 0.5}
    out = {"rows": [row], "summary": {"optimal": {"predicted_margin": 2.0, "predicted_margin_free": 2.5}}}
    link, victim = _planted(tmp_path, "sweep.png")
    sweep_plot(out, link)
    assert victim.read_text() == "precious" and not link.is_symlink()
    assert link.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_push_test_refuses_a_current_beyond_5_m_s(spec):
    with pytest.raises(ValueError, match=r"^current: expected at most 5 m/s"):
        push_test(spec, current=(1e160, 0.0, 0.0))  # refused before any planning
