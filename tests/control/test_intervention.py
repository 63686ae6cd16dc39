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
