"""The command line: one JSON object with --json, one-line errors with a nonzero exit."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uvms_gym.cli import main


def test_solve_json(capsys):
    assert main(["solve", "--pose", "0", "0", "0", "0", "0", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "success" and out["success"] is True
    assert len(out["eta"]) == 6 and len(out["q"]) == 4 and len(out["thrust"]) == 5
    assert out["max_violation"] <= 1e-6


def test_solve_unreachable_is_reported_not_crashed(capsys):
    assert main(["solve", "--pose", "0", "0", "5", "0", "0", "0", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "infeasible" and not out["success"]


@pytest.mark.parametrize(
    "argv, match",
    [
        (["solve", "--pose", "0", "0", "nan", "0", "0", "0"], "pose: non-finite"),
        (["solve", "--pose", "0", "0", "0", "0", "0", "0", "--spec", "nope"], "no shipped spec"),
        (["solve", "--pose", "0", "0", "0", "0", "0", "0", "--w", "3"], "w: expected a number in"),
        (["benchmark", "--tasks", "/nonexistent.json", "--json", "/tmp/x.json"], "cannot read task file"),
    ],
)
def test_errors_are_one_line(capsys, argv, match):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("uvms-gym: error:") and match in err and "\n" not in err


def test_spec_json(capsys):
    assert main(["spec", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_joints"] == 4


def test_case_study_command(tmp_path, capsys):
    assert main(["case-study", "4", "--out", str(tmp_path), "--steps", "8", "--no-render", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["all_success"] and summary["exact_solves"] >= 1
    data = json.loads((tmp_path / "case-4.json").read_text())
    assert data["case"] == 4 and data["method"] == "sensitivity" and len(data["steps"]) == 8
    assert main(["case-study", "7"]) == 2


def test_public_interface_names():
    # the names others script against (README)
    import uvms_gym

    for name in ("load_spec", "numeric_model", "HoverProblem", "verify", "plan", "ee_path"):
        assert callable(getattr(uvms_gym, name))
    import gymnasium as gym

    assert {"uvms_gym/HoverConfig-v0", "uvms_gym/HoverConfig-v1", "uvms_gym/ValveTurn-v0"} <= set(gym.registry)


def test_build_reports_what_it_compiled(capsys):
    from uvms_gym.optim import fastverify

    if not fastverify.available():
        pytest.skip("the C++ verification is not built here; `uvms-gym build` would take a minute")
    assert main(["build"]) == 0  # (cached)
    out = capsys.readouterr().out
    assert "C++ verification:" in out and ".so" in out and "NLP and tracker functions" in out


def test_every_platform_command_takes_the_spec_and_the_platform_files():
    # The platform is an argument of every command that builds a problem.
    from uvms_gym.cli import build_parser

    parser = build_parser()
    required = {
        "dataset": ["--n", "1", "--out", "o"],
        "train": [],
        "tasks": ["--n", "1", "--out", "o"],
        "benchmark": ["--tasks", "t", "--json", "o"],
        "benchmark-paths": [],
        "case-study": ["1"],
        "demo": [],
        "solve": ["--pose", "0", "0", "0", "0", "0", "0"],
    }
    for command, argv in required.items():
        assert parser.parse_args([command, *argv, "--spec", "mine.toml"]).spec == "mine.toml", command
    for command in ("dataset", "train", "benchmark", "benchmark-paths", "solve"):
        assert parser.parse_args([command, *required[command], "--scene", "s.toml"]).scene == "s.toml", command
    for command in ("dataset", "train", "tasks", "benchmark-paths"):
        args = parser.parse_args([command, *required[command], "--distribution", "d.toml"])
        assert args.distribution == "d.toml", command
    for command in ("dataset", "benchmark"):
        args = parser.parse_args([command, *required[command], "--backend", "ray", "--ray-address", "h:6379"])
        assert (args.backend, args.ray_address) == ("ray", "h:6379"), command
    for command in ("solve", "benchmark", "benchmark-paths"):
        assert parser.parse_args([command, *required[command], "--policy", "p"]).policy == "p", command


CLOSED_LOOP_AND_RL = {
    "intervene": [],
    "valve-sweep": [],
    "push-test": [],
    "rl-eval": [],
    "rl-train": ["--steps", "1", "--out", "o"],
}


def test_the_closed_loop_and_rl_commands_take_spec_scene_and_policy():
    from uvms_gym.cli import build_parser

    parser = build_parser()
    for command, argv in CLOSED_LOOP_AND_RL.items():
        args = parser.parse_args([command, *argv, "--spec", "s.toml", "--scene", "f.toml", "--policy", "p"])
        assert (args.spec, args.scene, args.policy) == ("s.toml", "f.toml", "p"), command


@pytest.mark.parametrize("command", sorted(CLOSED_LOOP_AND_RL))
@pytest.mark.parametrize("flag, value, field", [("--spec", "nope", "spec"), ("--scene", "nope.toml", "scene")])
def test_a_bad_spec_or_scene_is_one_line_exit_2_before_any_work(tmp_path, capsys, command, flag, value, field):
    argv = [*CLOSED_LOOP_AND_RL[command], flag, value]
    argv = [a if a != "o" else str(tmp_path / "o") for a in argv]
    assert main([command, *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("uvms-gym: error:") and field in err and "Traceback" not in err


def test_the_flag_choices_are_the_libraries_own():
    """The parser spells its choices out (building it imports no solver); they agree with the libraries'."""
    from uvms_gym import cli
    from uvms_gym.optim import SOLVERS
    from uvms_gym.optim.starts import start_names
    from uvms_gym.policies.agent import RL_ALGOS
    from uvms_gym.statics import ACTUATORS, NORMS

    assert (cli.NORMS, cli.ACTUATORS, cli.SOLVERS, cli.RL_ALGOS) == (NORMS, ACTUATORS, SOLVERS, RL_ALGOS)
    assert set(cli.STARTS) == set(start_names())


def test_one_parser_in_the_package():
    """uvms_gym.cli is the only module that parses arguments."""
    import uvms_gym

    root = Path(uvms_gym.__file__).parent
    users = sorted(p.relative_to(root).as_posix() for p in root.rglob("*.py") if "argparse" in p.read_text())
    assert users == ["cli.py"]


@pytest.mark.parametrize(
    "bug",
    [
        lambda: np.ones(3) + np.ones(4),  # a broadcasting error is a ValueError too
        lambda: int("not a number"),
        lambda: {}["missing"],
    ],
)
def test_a_bug_keeps_its_traceback(monkeypatch, capsys, bug):
    from uvms_gym import cli

    def handler(args):
        bug()

    monkeypatch.setattr(cli, "_cmd_spec", handler)
    with pytest.raises((ValueError, KeyError)):
        main(["spec"])
    assert capsys.readouterr().err == ""  # not turned into a one-line error


def test_bad_input_is_one_line_exit_2(monkeypatch, capsys):
    from uvms_gym import cli
    from uvms_gym.errors import UserInputError

    def handler(args):
        raise UserInputError("pose: expected 6 numbers, got 5")

    monkeypatch.setattr(cli, "_cmd_spec", handler)
    assert main(["spec"]) == 2
    assert capsys.readouterr().err == "uvms-gym: error: pose: expected 6 numbers, got 5\n"
    assert issubclass(cli.CLIError, UserInputError)


_BUGGY_SPEC_COMMAND = """
import sys
import numpy as np
from uvms_gym import cli

def handler(args):
    return int(np.ones(3) + np.ones(4))

cli._cmd_spec = handler
sys.exit(cli.main(["spec"]))
"""


def test_a_bug_exits_1_with_its_traceback_from_the_console():
    proc = subprocess.run([sys.executable, "-c", _BUGGY_SPEC_COMMAND], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert "Traceback" in proc.stderr and "operands could not be broadcast together" in proc.stderr
    assert "uvms-gym: error:" not in proc.stderr


HEAVY = ("casadi", "mujoco", "torch", "pinocchio", "stable_baselines3")
_IMPORTS_OF_HELP = """
import contextlib, io, json, sys
import uvms_gym
before = set(sys.modules)
from uvms_gym import cli
for argv in (["--help"], *[[name, "--help"] for name in sys.argv[1:]]):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
        cli.main(argv)
print(json.dumps(sorted(m.split(".")[0] for m in set(sys.modules) - before)))
"""


def test_help_imports_no_solver_simulator_or_learner():
    """Importing uvms_gym.cli and ``uvms-gym [CMD] --help`` import nothing heavy beyond what ``import uvms_gym`` does."""
    from uvms_gym.cli import build_parser

    commands = list(build_parser()._subparsers._group_actions[0].choices)
    proc = subprocess.run(
        [sys.executable, "-c", _IMPORTS_OF_HELP, *commands], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert not set(json.loads(proc.stdout)) & set(HEAVY)


def _fake(module, name, result, calls):
    """Replace ``module.name`` by a stub that checks its arguments bind to the real function's."""
    import inspect

    real = inspect.signature(getattr(module, name))

    def stub(*args, **kwargs):
        real.bind(*args, **kwargs)
        calls.append((name, kwargs))
        return result

    return stub


def test_the_closed_loop_commands_pass_their_flags_and_write_their_outputs(tmp_path, capsys, monkeypatch):
    from uvms_gym import control
    from uvms_gym.control import experiments

    calls = []
    out = {"summary": {"success_rate": 1.0}, "configuration": "nominal", "predicted": 2.0, "measured_margin": 1.0}
    for name in ("run_intervention", "valve_sweep", "push_test"):
        monkeypatch.setattr(control, name, _fake(control, name, out, calls))
    monkeypatch.setattr(experiments, "sweep_plot", _fake(experiments, "sweep_plot", None, calls))

    argv = ["intervene", "--episodes", "2", "--valve-friction", "0.5", "--json", str(tmp_path / "i.json")]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out) == out["summary"]
    assert json.loads((tmp_path / "i.json").read_text()) == out
    name, kwargs = calls.pop()
    assert name == "run_intervention" and kwargs["episodes"] == 2 and kwargs["valve_friction"] == 0.5
    assert kwargs["command"] == "uvms-gym " + " ".join(argv) and kwargs["configuration"] == "optimal"

    assert main(["valve-sweep", "--frictions", "0.1, 0.2", "--plot", str(tmp_path / "s.png")]) == 0
    assert [c[0] for c in calls] == ["valve_sweep", "sweep_plot"] and calls[0][1]["frictions"] == [0.1, 0.2]
    calls.clear()

    assert main(["push-test", "--configuration", "nominal", "--w", "0.5"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1]) == {
        "configuration": "nominal",
        "predicted": 2.0,
        "measured_margin": 1.0,
    }
    assert calls[-1][1]["w"] == 0.5 and calls[-1][1]["configuration"] == "nominal"


POSE = ["--pose", "0", "0", "0", "0", "0", "0"]


def test_solve_policy_takes_the_apis_route_and_names_it(capsys):
    # No --solver: the API's choice (auto for the policy start), and the output names the route.
    assert main(["solve", *POSE, "--start", "policy", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["solver"] == "auto" and out["route"] in ("interior", "ipopt", "multistart")
    assert main(["solve", *POSE, "--start", "policy"]) == 0
    assert f"auto (route {out['route']})" in capsys.readouterr().out
    assert main(["solve", *POSE, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["solver"] == "ipopt"


@pytest.mark.parametrize("z", ["0", "5"])  # (5: proven infeasible before any solve)
def test_solve_reports_set_up_apart_from_the_solve(capsys, z):
    pose = ["--pose", "0", "0", z, "0", "0", "0"]
    main(["solve", *pose, "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["setup_ms"] >= 0 and out["solve_ms"] == pytest.approx(1e3 * out["solve_time_s"])
    main(["solve", *pose])
    text = capsys.readouterr().out
    assert "set-up " in text and ", solve " in text


def test_solve_says_on_stderr_when_it_compiles(capsys, monkeypatch):
    # An empty C cache is announced before the first solve; codegen's compile notices (INFO) reach stderr.
    import logging

    from uvms_gym import cli, codegen
    from uvms_gym.optim import HoverProblem

    monkeypatch.setattr(codegen, "compiler", lambda: "cc")
    monkeypatch.setattr(cli, "_library_count", lambda: 0)
    real = HoverProblem.solve

    def solve(self, *args, **kwargs):
        logging.getLogger("uvms_gym.codegen").info("compiling uvms_ip_loop.c")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(HoverProblem, "solve", solve)
    assert main(["solve", *POSE]) == 0
    err = capsys.readouterr().err
    assert "is empty: compiling" in err and "uvms-gym: compiling uvms_ip_loop.c" in err


def _subparsers():
    from uvms_gym.cli import build_parser

    parser = build_parser()
    return parser, parser._subparsers._group_actions[0].choices


def test_every_flag_has_help_and_shows_its_default():
    import argparse

    parser, commands = _subparsers()
    for name, sub in commands.items():
        text = sub.format_help()
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            assert action.help, f"{name} {action.dest}: no help"
            if action.option_strings and action.default not in (None, False):
                assert "default" in (action.help or "") or "(default: " in text, f"{name} {action.dest}"
        for flag in ("--pose", "--norm", "--n", "--seed", "--out", "--workers"):
            if flag in sub._option_string_actions:
                assert sub._option_string_actions[flag].help, f"{name} {flag}"
    assert "``" not in parser.format_help()  # (no reST in the description)


def test_the_benchmark_help_lists_every_start_and_solver():
    from uvms_gym import cli
    from uvms_gym.eval.benchmark import STARTS
    from uvms_gym.optim import SOLVERS

    assert cli.BENCHMARK_STARTS == STARTS
    text = " ".join(_subparsers()[1]["benchmark"].format_help().split())
    assert ",".join(STARTS) in text and ",".join(SOLVERS) in text


def test_a_mistyped_command_gets_a_suggestion(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["slove", *POSE])
    assert exc.value.code == 2
    assert "did you mean 'solve'?" in capsys.readouterr().err


def test_benchmark_paths_prints_the_readmes_percentages(capsys, monkeypatch):
    from uvms_gym.eval import paths

    summary = {
        "paths": 3,
        "resolve_success_rate": 2 / 3,
        "tracker_success_rate": 1.0,
        "median_resolve_step_s": 2e-4,
        "median_tracker_step_s": 1e-4,
        "speedup_at_tracked_steps": 2.0,
        "tracked_step_fraction": 0.9,
        "tracker_resolves_total": 4,
        "max_objective_gap": 1.66e-9,
        "paths_within_0p5pct": 1.0,
        "max_violation": 1e-12,
    }
    monkeypatch.setattr(paths, "run_path_benchmark", lambda *a, **k: {"paths": [], "summary": summary, "meta": {}})
    assert main(["benchmark-paths", "--n", "1", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "| max objective gap tracker vs re-solve | 1.66e-07 % |" in out and "90" in out and "0.00166" not in out


def test_the_long_commands_take_quiet_and_pass_a_progress_callback(tmp_path, capsys, monkeypatch):
    from uvms_gym import control

    calls = []
    out = {"summary": {"success_rate": 1.0}}

    def fake(name):
        def run(**kwargs):
            calls.append((name, kwargs))
            kwargs["progress"]({"episodes": 1})
            return out

        return run

    for name in ("run_intervention", "valve_sweep"):
        monkeypatch.setattr(control, name, fake(name))
    assert main(["intervene", "--episodes", "1", "--quiet"]) == 0
    assert main(["valve-sweep", "--episodes", "1", "--frictions", "0.1", "--quiet"]) == 0
    assert [c[0] for c in calls] == ["run_intervention", "valve_sweep"]
    _, commands = _subparsers()
    for name in ("benchmark", "benchmark-paths", "dataset", "intervene", "valve-sweep", "rl-eval", "rl-train", "train"):
        assert "--quiet" in commands[name]._option_string_actions, name
    capsys.readouterr()


def test_build_says_what_it_compiles_before_it_starts(capsys, monkeypatch):
    from uvms_gym import codegen

    def stop():
        raise KeyboardInterrupt

    monkeypatch.setattr(codegen, "damaged_libraries", stop)
    with pytest.raises(KeyboardInterrupt):
        main(["build"])
    assert "about a minute" in capsys.readouterr().out


@pytest.mark.slow
def test_an_interrupted_benchmark_leaves_a_valid_partial_json(tmp_path):
    import os
    import signal
    import time

    tasks, out = tmp_path / "tasks.json", tmp_path / "bench.json"
    assert main(["tasks", "--n", "400", "--seed", "0", "--out", str(tasks)]) == 0
    cmd = [sys.executable, "-m", "uvms_gym.cli", "benchmark", "--tasks", str(tasks), "--json", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not out.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    data = json.loads(out.read_text())
    assert data["partial"] is True and 1 <= data["tasks_done"] < 400 and "interrupted" in err
    assert len({r["task"] for r in data["results"]}) == data["tasks_done"] and "cold/ipopt" in data["summary"]


def test_demo_exits_non_zero_when_a_check_fails(tmp_path, monkeypatch):
    """The demo's status is the command's: a failed check is not exit 0."""
    import uvms_gym.eval.demo as demo

    monkeypatch.setattr(demo, "run_demo", lambda spec, out: 1)
    assert main(["demo", "--out", str(tmp_path / "d")]) == 1
    monkeypatch.setattr(demo, "run_demo", lambda spec, out: 0)
    assert main(["demo", "--out", str(tmp_path / "d")]) == 0
