"""The closed-loop experiments: the valve sweep and its friction limit, the push test, atomic plot and frame outputs."""

import json
from pathlib import Path

import numpy as np
import pytest

from uvms_gym.control.experiments import push_test, valve_sweep
from uvms_gym.control.report import kind, render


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

    from uvms_gym.control.experiments import _write_frames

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
    from uvms_gym.control.experiments import sweep_plot

    row = {"configuration": "optimal", "valve_friction": 1.0, "success_rate": 1.0, "max_thrust_fraction": 0.5}
    out = {"rows": [row], "summary": {"optimal": {"predicted_margin": 2.0, "predicted_margin_free": 2.5}}}
    link, victim = _planted(tmp_path, "sweep.png")
    sweep_plot(out, link)
    assert victim.read_text() == "precious" and not link.is_symlink()
    assert link.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_push_test_refuses_a_current_beyond_5_m_s(spec):
    with pytest.raises(ValueError, match=r"^current: expected at most 5 m/s"):
        push_test(spec, current=(1e160, 0.0, 0.0))  # refused before any planning
