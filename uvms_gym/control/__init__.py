"""The closed loop: whole-body control, thrust allocation and the valve intervention (above planning and envs)."""

from .allocation import Allocation, ThrustAllocator
from .whole_body import Command, Gains, Setpoint, WholeBodyController

__all__ = ["Allocation", "ThrustAllocator", "Command", "Gains", "Setpoint", "WholeBodyController"]
