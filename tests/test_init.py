"""The package imports lazily: ``import uvms_gym`` (and the CLI) registers the envs and loads no solver,
simulator or learning library, yet every public name and named start still works."""

import json
import subprocess
import sys

import pytest

HEAVY = ("casadi", "mujoco", "torch", "pinocchio", "scipy", "stable_baselines3")


def _run(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout


@pytest.mark.parametrize("module", ["uvms_gym", "uvms_gym.cli"])
def test_importing_loads_no_heavy_library(module):
    code = f"import json, sys, {module}; print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    assert json.loads(_run(code)) == []


def test_import_registers_the_envs():
    code = "import gymnasium, uvms_gym; print(all(i in gymnasium.registry for i in uvms_gym.envs.ENV_IDS))"
    assert _run(code).strip() == "True"


def test_every_public_name_resolves():
    import uvms_gym

    for name in uvms_gym.__all__:
        assert getattr(uvms_gym, name) is not None
    assert callable(uvms_gym.load_spec) and callable(uvms_gym.numeric_model) and callable(uvms_gym.ee_path)
    assert set(uvms_gym.__all__) <= set(dir(uvms_gym))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        uvms_gym.nope  # noqa: B018


def test_named_starts_resolve_without_importing_the_policies_first():
    # A fresh interpreter that never imports uvms_gym.policies: start="policy" still finds its provider.
    code = (
        "import sys\n"
        "from uvms_gym.optim.starts import start_names, start_provider\n"
        "assert 'uvms_gym.policies' not in sys.modules\n"
        "print(start_names())\n"
        "from uvms_gym import HoverProblem, load_spec\n"
        "p = HoverProblem(load_spec('girona500_arm5e'))\n"
        "print(type(start_provider('policy', p)).__name__, type(start_provider('nearest', p)).__name__)\n"
    )
    lines = _run(code).splitlines()
    assert lines[0] == "('cold', 'policy', 'nearest')"
    assert lines[1] == "WarmStart NearestNeighbourStart"


@pytest.mark.parametrize("argv", [["--help"], ["solve", "--help"]])
def test_help_exits_0(argv):
    out = subprocess.run([sys.executable, "-m", "uvms_gym.cli", *argv], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "usage: uvms-gym" in out.stdout
