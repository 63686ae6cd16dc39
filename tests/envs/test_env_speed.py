"""Smoke test of the speed harness (the numbers themselves belong to the eval runs, not to unit tests)."""

from uvms_gym.eval import env_speed


def test_speed_functions_report_positive_numbers():
    h = env_speed.hover_config_speed(n_tasks=2, steps_per_task=5)
    assert h["median_cold_solve_s"] > 0 and h["median_env_step_s"] > 0 and h["solve_to_step_ratio"] > 0
    v = env_speed.valve_turn_speed("torque", n_env_steps=5, blocks=1)
    assert v["env_steps_per_s"] > 0 and v["raw_mj_steps_per_s"] > 0 and v["overhead_per_physics_step"] > 0


def test_main_prints_a_table(capsys, monkeypatch, tmp_path):
    monkeypatch.setattr(
        env_speed,
        "measure",
        lambda n_tasks, seed: {
            "hover_config": env_speed.hover_config_speed(n_tasks=1, steps_per_task=2),
            "valve_turn_setpoint": env_speed.valve_turn_speed("setpoint", n_env_steps=2, blocks=1),
            "valve_turn_torque": env_speed.valve_turn_speed("torque", n_env_steps=2, blocks=1),
        },
    )
    assert env_speed.main(["--tasks", "1", "--json", str(tmp_path / "speed.json")]) == 0
    out = capsys.readouterr().out
    assert "HoverConfig-v1" in out and "ValveTurn-v0" in out and "overhead" in out
    assert (tmp_path / "speed.json").exists()
