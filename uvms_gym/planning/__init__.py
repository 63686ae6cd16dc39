"""Reach-to-grasp planning: EE paths, KKT sensitivities and the two thesis planners (sec. 3.3-3.4).

Modules, each one subsystem; each imports only modules listed before it:

- :mod:`.path`: EE paths (straight-line position, slerp orientation, quintic time scaling).
- :mod:`._chord`: the tracker's chord-Newton corrector loop as compiled C.
- :mod:`.kkt`: the NLP's compiled KKT functions (the residual shares :mod:`._chord`'s library)
  and the active-set classifier.
- :mod:`.sensitivity`: the sensitivity formulas (eqs. 3.79-3.82) and the reported sensitivities.
- :mod:`.linearization`: the tracker's factorised active-set KKT system and its corrector.
- :mod:`.planner`: the re-solve and sensitivity-tracker planners.
"""

from .kkt import ActiveSet, active_set, estimate_multipliers, kkt_functions
from .linearization import Linearization, linearize
from .path import ee_path, quintic, validate_poses
from .planner import METHODS, Plan, PlanStep, plan
from .sensitivity import Prediction, Sensitivity, kkt_sensitivities, newton_correct, predict, sensitivities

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
