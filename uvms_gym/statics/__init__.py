"""UVMS statics: tau = g(eta2, q) + J^T h_e (thesis eq. 3.2), actuator limits, wrench capacity.

This module holds the general forms (box limits, the wrench map, the fixed-configuration LP on a
general LP solver); :mod:`uvms_gym.statics.level` the fast level-vehicle statics and the
closed-form two-variable LP that the configuration env and the NLP starts use.

``h_e = [lam_f e_f; lam_mu e_mu]`` is the wrench the end effector applies to the environment,
with unit axes e_f = I_R_E a_f and e_mu = I_R_E a_mu fixed in the EE frame (thesis eq. 3.6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from ..models.pinocchio_model import PinocchioModel
from ..spec import UVMSSpec
from ..validation import TOLERANCE, check_vector

__all__ = [
    "TOLERANCE",
    "LevelStatics",
    "LevelState",
    "WrenchLP",
    "WrenchResult",
    "NORMS",
    "ACTUATORS",
    "box_limits",
    "wrench_norm",
    "wrench_map",
    "FixedWrench",
    "max_wrench",
]

NORMS = ("l1", "l2", "linf")
ACTUATORS = ("allocation", "box")


def box_limits(spec: UVMSSpec) -> tuple[np.ndarray, np.ndarray]:
    """Generalized-force box [tau_min, tau_max] (6+n each) implied by the thrust limits (thesis eq. 4.8).

    Each vehicle row takes the extreme of sum_k S_rk u_k over the thrust box, so an unactuated
    row (roll for the Girona500) gets [0, 0]; joint rows are the motor torque limits.
    """
    S, lo, hi = spec.thrusters.tcm, spec.thrusters.u_min, spec.thrusters.u_max
    tau_min = np.minimum(S * lo, S * hi).sum(axis=1)
    tau_max = np.maximum(S * lo, S * hi).sum(axis=1)
    t = spec.arm.torque_limits
    return np.concatenate([tau_min, -t]), np.concatenate([tau_max, t])


def wrench_norm(lam, w: float, norm: str = "l1") -> float:
    """The thesis's weighted norms of lam = [lam_f, lam_mu] (eqs. 3.7-3.9)."""
    lf, lm = abs(float(lam[0])), abs(float(lam[1]))
    if norm == "l1":
        return (1 - w) * lf + w * lm
    if norm == "l2":
        return float(np.sqrt((1 - w) * lf**2 + w * lm**2))
    if norm == "linf":
        return max(lf, lm)
    raise ValueError(f"norm: expected one of {NORMS}, got {norm!r}")


def wrench_map(J: np.ndarray, R_E: np.ndarray, force_axis, moment_axis) -> np.ndarray:
    """E = J^T [e_f 0; 0 e_mu] (thesis eq. 3.22), so that J^T h_e = E lam."""
    e_f = R_E @ np.asarray(force_axis, float)
    e_mu = R_E @ np.asarray(moment_axis, float)
    return np.column_stack([J[:3].T @ e_f, J[3:].T @ e_mu])


@dataclass(frozen=True)
class FixedWrench:
    """The best wrench a fixed configuration can hold."""

    objective: float  # the norm of lam (thesis eqs. 3.7-3.9)
    lam: np.ndarray  # (2,)
    thrust: np.ndarray | None  # (p,) for the allocation model
    joint_torque: np.ndarray  # (n,)
    feasible: bool  # False: the configuration cannot even hold lam = 0


def _lp(c, A_ub, b_ub, A_eq, b_eq, bounds):
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
    return res.x if res.status == 0 else None


def max_wrench(
    model: PinocchioModel,
    eta,
    q,
    w: float = 0.9,
    norm: str = "l1",
    actuators: str = "allocation",
    force_axis=(1.0, 0.0, 0.0),
    moment_axis=(1.0, 0.0, 0.0),
) -> FixedWrench:
    """Maximal wrench norm at a FIXED configuration: linear programs over lam (and the thrusts).

    Exact for every norm: l1 is one LP; linf is the better of two; l2 (convex in lam) is
    maximised at a vertex of the Pareto front of the feasible lam polygon, which is traced
    exactly by LPs along outward normals between known vertices.
    """
    if norm not in NORMS:
        raise ValueError(f"norm: expected one of {NORMS}, got {norm!r}")
    if actuators not in ACTUATORS:
        raise ValueError(f"actuators: expected one of {ACTUATORS}, got {actuators!r}")
    spec = model.spec
    eta, q = check_vector(eta, 6, "eta"), check_vector(q, spec.n_joints, "q")
    g = model.restoring(eta, q)
    _, R_E = model.fk(eta, q)
    E = wrench_map(model.jacobian(eta, q), R_E, force_axis, moment_axis)
    p, n = spec.n_thrusters, spec.n_joints
    t = spec.arm.torque_limits
    # Variables z = [lam (2), u (p) if allocation]; joint rows: -t <= g_m + E_m lam <= t.
    A_ub = np.vstack([E[6:], -E[6:]])
    b_ub = np.concatenate([t - g[6:], t + g[6:]])
    if actuators == "allocation":
        S = spec.thrusters.tcm
        A_ub = np.hstack([A_ub, np.zeros((2 * n, p))])
        A_eq, b_eq = np.hstack([-E[:6], S]), g[:6]  # S u = g_v + E_v lam
        bounds = [(0, None)] * 2 + list(zip(spec.thrusters.u_min, spec.thrusters.u_max, strict=True))
    else:
        lo, hi = box_limits(spec)
        A_ub = np.vstack([A_ub, E[:6], -E[:6]])
        b_ub = np.concatenate([b_ub, hi[:6] - g[:6], g[:6] - lo[:6]])
        A_eq = b_eq = None
        bounds = [(0, None)] * 2
    nz = len(bounds)

    def best_along(direction) -> np.ndarray | None:
        c = np.zeros(nz)
        c[:2] = -np.asarray(direction, float)
        return _lp(c, A_ub, b_ub, A_eq, b_eq, bounds)

    if norm == "l1":
        candidates = [best_along([1 - w, w])]
    elif norm == "linf":
        candidates = [best_along([1.0, 0.0]), best_along([0.0, 1.0])]
    else:
        candidates = _pareto_vertices(best_along)
    candidates = [z for z in candidates if z is not None]
    if not candidates:
        return FixedWrench(0.0, np.zeros(2), None, np.zeros(n), feasible=False)
    z = max(candidates, key=lambda z: wrench_norm(z[:2], w, norm))
    lam = np.maximum(z[:2], 0.0)
    torque = g[6:] + E[6:] @ lam
    thrust = z[2:] if actuators == "allocation" else None
    return FixedWrench(wrench_norm(lam, w, norm), lam, thrust, torque, feasible=True)


def _pareto_vertices(best_along, tol: float = 1e-9) -> list[np.ndarray]:
    """Vertices of the upper-right boundary of the feasible lam polygon (lam >= 0)."""
    a, b = best_along([1.0, 1e-9]), best_along([1e-9, 1.0])
    if a is None or b is None:
        return []
    found, stack = [a, b], [(a, b)]
    while stack and len(found) < 64:
        a, b = stack.pop()
        d = b[:2] - a[:2]
        normal = np.array([d[1], -d[0]])  # outward: d runs from max-lam_f to max-lam_mu
        if np.linalg.norm(normal) < tol:
            continue
        c = best_along(normal)
        if c is not None and normal @ c[:2] > normal @ a[:2] + tol * (1 + abs(normal @ a[:2])):
            found.append(c)
            stack += [(a, c), (c, b)]
    return found


from .level import LevelState, LevelStatics, WrenchLP, WrenchResult  # noqa: E402  (it uses the above)
