"""The closed loop: whole-body control, thrust allocation and the valve intervention (above planning and envs).

Nothing below this layer imports it. Modules: :mod:`.allocation` (limit-aware thrust allocation),
:mod:`.whole_body` (PID + statics feed-forward), :mod:`.configurations` (optimal / nominal grasp
configurations and their predicted margins), :mod:`.valve` (valve friction and grasp physics),
:mod:`.intervention` (the controller loop of one episode), :mod:`.experiments` (runs of episodes, valve
sweep, push test, plots and frames), :mod:`.report` (README tables).
"""

from .allocation import Allocation, ThrustAllocator
from .configurations import CONFIGURATIONS, GraspConfiguration, grasp_configuration
from .experiments import push_test, run_intervention, valve_sweep
from .intervention import Intervention, InterventionOptions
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
