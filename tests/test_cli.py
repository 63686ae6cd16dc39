"""The command line: one JSON object with --json, one-line errors with a nonzero exit."""

import json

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
    # DESIGN.md sec. 8: the names others script against
    import uvms_gym

    for name in ("load_spec", "numeric_model", "HoverProblem", "verify", "plan", "ee_path"):
        assert callable(getattr(uvms_gym, name))
    import gymnasium as gym

    assert {"uvms_gym/HoverConfig-v0", "uvms_gym/HoverConfig-v1", "uvms_gym/ValveTurn-v0"} <= set(gym.registry)


def test_build_reports_what_it_compiled(capsys):
    from uvms_gym.optim import _fastverify

    if not _fastverify.available():
        pytest.skip("the C++ verification is not built here; `uvms-gym build` would take a minute")
    assert main(["build"]) == 0  # cached: seconds
    out = capsys.readouterr().out
    assert "C++ verification:" in out and ".so" in out and "NLP and tracker functions" in out


def test_every_platform_command_takes_the_spec_and_the_platform_files():
    # Item 1 of issue #16: the platform is an argument of every command that builds a problem.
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
