"""Input checks used by the models; they live in :mod:`uvms_gym.validation` (the bottom layer)."""

from ..validation import check_configuration, check_vector

__all__ = ["check_vector", "check_configuration"]
