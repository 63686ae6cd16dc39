"""Valve and grasp physics for the closed loop: dry friction that sticks, and a grasp that transmits a twist.

Both are runtime settings of the env's public MuJoCo model (``ValveSim.model``); nothing is
recompiled and the env's own code is untouched. Measured on the valve-panel scene with the
default MuJoCo solver settings, neither holds what the statics assume:

* the hinge's ``frictionloss`` is a soft constraint: under 5 N m the valve creeps at 2.4 rad/s
  against 11 N m of friction, so "friction" only damps. MuJoCo's noslip post-processing
  (``opt.noslip_iterations``) removes the slip in friction dimensions: the valve then stays put
  below the friction moment and slides above it (Coulomb);
* the grasp weld (default solref 0.02 s, solimp 0.9-0.95) between two light bodies twists by
  0.04 rad per N m (0.4 rad at the wrist's 10 N m), so a wrist moment winds the weld up instead
  of turning the valve. A stiffer weld (time constant 2 physics steps, impedance 0.99-0.999)
  twists 0.0004 rad per N m.
"""

from __future__ import annotations

import math

from ..errors import UserInputError

__all__ = ["set_valve_friction", "stiffen_grasp"]

NOSLIP_ITERATIONS = 10
GRASP_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)


def set_valve_friction(sim, friction: float | None = None) -> float:
    """Coulomb stiction up to ``friction`` N m on the valve hinge (default: the scene's value); returns it."""
    if friction is not None:
        if not (isinstance(friction, (int, float)) and math.isfinite(friction) and friction >= 0):
            raise UserInputError(f"valve_friction: expected a finite non-negative number (N m), got {friction!r}")
        sim.model.dof_frictionloss[sim.valve_dadr] = float(friction)
    sim.model.opt.noslip_iterations = max(int(sim.model.opt.noslip_iterations), NOSLIP_ITERATIONS)
    return float(sim.model.dof_frictionloss[sim.valve_dadr])


def stiffen_grasp(sim) -> None:
    """A grasp weld stiff enough to carry the wrist's moment (see the module docstring)."""
    m = sim.model
    m.eq_solref[sim.eq_grasp] = (2.0 * float(m.opt.timestep), 1.0)  # MuJoCo's stable minimum
    m.eq_solimp[sim.eq_grasp] = GRASP_SOLIMP
