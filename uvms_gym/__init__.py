"""uvms_gym: optimal hovering configurations, planners and Gymnasium envs for UVMS.

One spec (``load_spec``) gives three agreeing models: CasADi (symbolic, for the NLP),
Pinocchio (``numeric_model``) and MuJoCo (dynamics, rendering).

Importing the package registers the Gymnasium envs and nothing heavier: the names below are
loaded on first use (so ``uvms-gym --help`` imports no solver or simulator).
"""

from __future__ import annotations

import importlib as _importlib
import os as _os
from typing import Any

__version__ = "0.3.0"  # the one place the version is written: pyproject.toml reads it, CHANGELOG.md records it

# Offscreen rendering on a headless machine: OSMesa unless the user chose a backend.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "osmesa"

from . import envs  # noqa: E402,F401  (registers the Gymnasium envs; Gymnasium 1.x has no plugin hook)

# Each public name and the module that defines it, imported when the name is first used.
_LAZY = {
    "HoverProblem": "optim",
    "Solution": "optim",
    "verify": "optim",
    "Plan": "planning",
    "ee_path": "planning",
    "plan": "planning",
    "SpecError": "spec",
    "UVMSSpec": "spec",
    "load_spec": "spec",
    "numeric_model": "models.pinocchio_model",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(_importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value  # (looked up once)
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
