"""The closed loop: whole-body control, thrust allocation and the valve intervention (above planning and envs).

Nothing below this layer imports it. Modules: :mod:`.allocation` (limit-aware thrust allocation),
:mod:`.whole_body` (PID + statics feed-forward), :mod:`.configurations` (optimal / nominal grasp
configurations and their predicted margins), :mod:`.valve` (valve friction and grasp physics),
:mod:`.intervention` (episodes, valve sweep, push test), :mod:`.report` (README tables), :mod:`.cli`.
"""

from .allocation import Allocation, ThrustAllocator
from .configurations import CONFIGURATIONS, GraspConfiguration, grasp_configuration
from .intervention import Intervention, InterventionOptions, push_test, run_intervention, valve_sweep
from .whole_body import Command, Gains, Setpoint, WholeBodyController

__all__ = [
    "Allocation",
    "ThrustAllocator",
    "Command",
    "Gains",
    "Setpoint",
    "WholeBodyController",
    "CONFIGURATIONS",
    "GraspConfiguration",
    "grasp_configuration",
    "Intervention",
    "InterventionOptions",
    "run_intervention",
    "valve_sweep",
    "push_test",
]
