"""uvms_gym: optimal hovering configurations, planners and Gymnasium envs for UVMS.

One spec (``load_spec``) gives three agreeing models: CasADi (symbolic, for the NLP),
Pinocchio (``numeric_model``) and MuJoCo (dynamics, rendering).
"""

import os as _os

__version__ = "0.2.0"  # the one place the version is written: pyproject.toml reads it, CHANGELOG.md records it

# Offscreen rendering on a headless machine: OSMesa unless the user chose a backend.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "osmesa"

from . import (
    envs,  # noqa: E402,F401  (registers the Gymnasium envs; Gymnasium 1.x has no plugin hook)
    policies,  # noqa: E402,F401  (registers the named starts "policy" and "nearest")
)
from .models.pinocchio_model import numeric_model  # noqa: E402
from .optim import HoverProblem, Solution, verify  # noqa: E402
from .planning import Plan, ee_path, plan  # noqa: E402
from .spec import SpecError, UVMSSpec, load_spec  # noqa: E402

__all__ = [
    "HoverProblem",
    "Plan",
    "Solution",
    "SpecError",
    "UVMSSpec",
    "ee_path",
    "load_spec",
    "numeric_model",
    "plan",
    "verify",
]
