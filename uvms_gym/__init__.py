"""uvms_gym: optimal hovering configurations, planners and Gymnasium envs for UVMS.

One spec (``load_spec``) gives three agreeing models: CasADi (symbolic, for the NLP),
Pinocchio (``numeric_model``) and MuJoCo (dynamics, rendering).
"""

import os as _os

# Offscreen rendering on a headless machine: OSMesa unless the user chose a backend.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "osmesa"

from . import envs  # noqa: E402,F401  (registers the Gymnasium envs; Gymnasium 1.x has no plugin hook)
from .models.pinocchio_model import numeric_model  # noqa: E402
from .spec import SpecError, UVMSSpec, load_spec  # noqa: E402

__all__ = ["SpecError", "UVMSSpec", "load_spec", "numeric_model"]
__version__ = "0.1.0"
