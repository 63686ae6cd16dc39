"""uvms_gym: optimal hovering configurations, planners and Gymnasium envs for UVMS."""

from .spec import SpecError, UVMSSpec, load_spec

__all__ = ["SpecError", "UVMSSpec", "load_spec"]
__version__ = "0.1.0"
