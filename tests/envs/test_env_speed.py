"""The speed harness's bookkeeping (the numbers themselves belong to the eval runs, not to unit tests)."""

import json

import pytest

from uvms_gym.eval import env_speed


def test_hover_config_ratios_are_the_ratios_of_the_medians():
    h = env_speed.hover_config_speed(n_tasks=2, steps_per_task=5)
    assert h["n_tasks"] == 2 and 0.0 <= h["cold_solve_success_rate"] <= 1.0
    assert h["solve_to_step_ratio"] == pytest.approx(h["median_cold_solve_s"] / h["median_env_step_s"])
    assert h["solve_to_make_step_ratio"] == pytest.approx(h["median_cold_solve_s"] / h["median_make_env_step_s"])


@pytest.mark.parametrize("control", ["torque", "setpoint"])
def test_valve_turn_rates_are_consistent(control):
    v = env_speed.valve_turn_speed(control, n_env_steps=5, blocks=1)
    assert v["control"] == control and v["frame_skip"] == 20
    assert v["env_steps_per_s"] * v["frame_skip"] == pytest.approx(v["env_physics_steps_per_s"])
    assert v["overhead_per_physics_step"] == pytest.approx(v["raw_mj_steps_per_s"] / v["env_physics_steps_per_s"])
    assert v["overhead_per_physics_step_best"] > 0 and v["resets_during_timing"] >= 0


def test_the_env_speed_command_prints_and_writes_the_measured_numbers(capsys, monkeypatch, tmp_path):
    from uvms_gym.cli import main

    measured = {
        "hover_config": env_speed.hover_config_speed(n_tasks=1, steps_per_task=2),
        "valve_turn_setpoint": env_speed.valve_turn_speed("setpoint", n_env_steps=2, blocks=1),
        "valve_turn_torque": env_speed.valve_turn_speed("torque", n_env_steps=2, blocks=1),
    }
    calls = []
    monkeypatch.setattr(env_speed, "measure", lambda n_tasks, seed: calls.append((n_tasks, seed)) or measured)
    assert main(["env-speed", "--tasks", "1", "--seed", "3", "--json", str(tmp_path / "speed.json")]) == 0
    assert calls == [(1, 3)]
    out = capsys.readouterr().out
    assert "HoverConfig-v1" in out and "ValveTurn-v0" in out and "overhead" in out
    written = json.loads((tmp_path / "speed.json").read_text())
    for key, numbers in measured.items():
        assert written[key] == pytest.approx(numbers)


@pytest.mark.parametrize("argv", [["--tasks", "0"], ["--tasks", "x"], ["--seed", "-1"]])
def test_the_env_speed_command_refuses_bad_counts_naming_the_flag(argv, capsys):
    from uvms_gym.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["env-speed", *argv])
    assert exc.value.code == 2 and f"argument {argv[0]}: expected a" in capsys.readouterr().err
