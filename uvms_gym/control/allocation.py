"""Thrust allocation: the vehicle's generalized force tau_v onto thrusts u within [u_min, u_max].

The vehicle rows of the statics (thesis eq. 3.2) read S_v u = tau_v with the thruster
configuration matrix S_v (6 x p). Pseudo-inverse plus clipping discards exactly the margin the
optimiser found (clipping one thruster changes every row it feeds), so the allocation here is the
bounded least-squares problem

    min_u || S_v u - tau_v ||^2   subject to   u_min <= u <= u_max,

solved by ``scipy.optimize.lsq_linear``. Because S_v u always lies in range(S_v), the objective
splits into || S_v u - P tau_v ||^2 + || N^T tau_v ||^2 (P: projector onto range(S_v); N: an
orthonormal basis of its left null space, e.g. the Girona500's unactuated roll row). The second
term does not depend on u: the unactuated rows are reported separately (``unactuated``) and never
count as saturation. When the unconstrained least-squares solution S_v^+ tau_v lies within the
limits it is the exact answer (S_v u = P tau_v), returned without calling the solver.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from ..errors import UserInputError

__all__ = ["Allocation", "ThrustAllocator"]

_RANK_TOL = 1e-10


@dataclass(frozen=True)
class Allocation:
    """One allocation: thrusts and what they could not deliver."""

    thrust: np.ndarray  # (p,) within [u_min, u_max]
    residual: np.ndarray  # (6,) S_v u - P tau_v: the actuated shortfall (0 when exact)
    unactuated: np.ndarray  # (k,) N^T tau_v: demand in directions no thruster can produce
    exact: bool  # the actuated part of tau_v is delivered (|residual| <= tol)
    solver_used: bool  # False: the pseudo-inverse was already within limits


class ThrustAllocator:
    """Limit-aware allocation for any thruster layout (p thrusters, any rank of S_v)."""

    def __init__(self, tcm: np.ndarray, u_min: np.ndarray, u_max: np.ndarray, tol: float = 1e-6):
        S = np.asarray(tcm, dtype=float)
        lo, hi = np.asarray(u_min, dtype=float).ravel(), np.asarray(u_max, dtype=float).ravel()
        if S.ndim != 2 or S.shape[0] != 6 or S.shape[1] < 1:
            raise UserInputError(f"tcm: expected shape (6, p) with p >= 1, got {S.shape}")
        if lo.shape != (S.shape[1],) or hi.shape != (S.shape[1],):
            raise UserInputError(f"u_min, u_max: expected {S.shape[1]} values each, got {lo.shape} and {hi.shape}")
        if not (np.all(np.isfinite(S)) and np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise UserInputError("tcm, u_min, u_max: must be finite")
        if np.any(lo > 0) or np.any(hi < 0) or np.any(lo >= hi):
            raise UserInputError("u_min, u_max: need u_min <= 0 <= u_max and u_min < u_max for every thruster")
        self.tcm, self.u_min, self.u_max, self.tol = S, lo, hi, float(tol)
        U, s, _ = np.linalg.svd(S)
        rank = int(np.sum(s > _RANK_TOL * max(1.0, s[0])))
        self.rank = rank
        self.N = U[:, rank:].T.copy()  # (6 - rank, 6): unactuated directions
        self.P = U[:, :rank] @ U[:, :rank].T  # projector onto the achievable generalized forces
        self._pinv = np.linalg.pinv(S)

    @property
    def p(self) -> int:
        return self.tcm.shape[1]

    def allocate(self, tau_v) -> Allocation:
        """Thrusts for the body-frame generalized force ``tau_v`` (6,), within the limits."""
        tau = np.asarray(tau_v, dtype=float).ravel()
        if tau.shape != (6,) or not np.all(np.isfinite(tau)):
            raise UserInputError(f"tau_v: expected 6 finite numbers, got {tau_v!r}")
        target = self.P @ tau
        u = self._pinv @ tau
        used = False
        if np.any(u < self.u_min) or np.any(u > self.u_max):
            used = True
            res = lsq_linear(self.tcm, tau, bounds=(self.u_min, self.u_max), method="bvls", tol=1e-12)
            u = np.clip(res.x, self.u_min, self.u_max)
        residual = self.tcm @ u - target
        exact = bool(np.abs(residual).max() <= self.tol * (1.0 + np.abs(target).max()))
        return Allocation(thrust=u, residual=residual, unactuated=self.N @ tau, exact=exact, solver_used=used)
