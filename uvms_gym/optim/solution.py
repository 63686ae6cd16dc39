"""The result of one hovering-configuration solve (what every solver, start and planner returns)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..validation import floats
from .verify import VerificationReport

__all__ = ["Solution"]


@dataclass
class Solution:
    """The result of one hovering-configuration solve."""

    status: str  # "success", "infeasible" or "failed"
    success: bool  # solver converged AND independent verification passed
    eta: np.ndarray
    q: np.ndarray
    lam: np.ndarray
    thrust: np.ndarray | None
    joint_torque: np.ndarray
    objective: float  # the wrench norm (thesis eqs. 3.7-3.9) of lam, or of lam / (F_ref, M_ref): objective_kind
    iterations: int
    solve_time_s: float
    max_violation: float
    solver: str = ""
    message: str = ""
    x: np.ndarray | None = field(default=None, repr=False)
    lam_x: np.ndarray | None = field(default=None, repr=False)
    lam_g: np.ndarray | None = field(default=None, repr=False)
    report: VerificationReport | None = field(default=None, repr=False)
    # Infeasibility proven before solving (seabed depth, or an EE tilt out of reach); an IPOPT
    # "infeasible" status is only a local verdict.
    proven_infeasible: bool = False
    route: str = ""  # solver "auto": the path that produced it ("interior", "ipopt", "multistart")
    # which objective ``objective`` is: "thesis" (the norm of lam in N and N m) or "normalised"
    # (the norm of lam / (F_ref, M_ref), dimensionless: HoverProblem(objective="normalised"))
    objective_kind: str = "thesis"

    def to_dict(self) -> dict:
        arr = floats
        return {
            "status": self.status,
            "success": bool(self.success),
            "eta": arr(self.eta),
            "q": arr(self.q),
            "lam": arr(self.lam),
            "thrust": arr(self.thrust),
            "joint_torque": arr(self.joint_torque),
            "objective": float(self.objective),
            "objective_kind": self.objective_kind,
            "iterations": int(self.iterations),
            "solve_time_s": float(self.solve_time_s),
            "max_violation": float(self.max_violation) if np.isfinite(self.max_violation) else None,
            "solver": self.solver,
            "message": self.message,
            "proven_infeasible": bool(self.proven_infeasible),
            "route": self.route,
        }
