"""Reach-to-grasp planning: EE paths, KKT sensitivities and the two thesis planners (sec. 3.3-3.4)."""

from .path import ee_path, quintic, validate_poses
from .planner import METHODS, Plan, PlanStep, plan
from .sensitivity import (
    ActiveSet,
    Linearization,
    Prediction,
    Sensitivity,
    active_set,
    estimate_multipliers,
    kkt_functions,
    kkt_sensitivities,
    linearize,
    newton_correct,
    predict,
    sensitivities,
)

__all__ = [
    "ee_path",
    "plan",
    "Plan",
    "PlanStep",
    "METHODS",
    "quintic",
    "validate_poses",
    "ActiveSet",
    "Linearization",
    "Prediction",
    "Sensitivity",
    "active_set",
    "estimate_multipliers",
    "kkt_functions",
    "kkt_sensitivities",
    "linearize",
    "newton_correct",
    "predict",
    "sensitivities",
]
