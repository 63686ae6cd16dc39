"""The hovering NLP's scaling (optim layer): what the solvers see, in the platform's own magnitudes.

``HoverProblem.nlp`` (and its bounds, functions and multipliers) is in SI. The solvers (IPOPT, SQP,
SLSQP and the interior point) run on a scaled copy of it instead, so that their tolerances mean the
same on a 20 kg and a 2 t vehicle:

- variables x = D x_s: each thrust u_k by max(|u_min,k|, |u_max,k|); lam_f by F_ref and lam_mu by
  M_ref (:func:`uvms_gym.statics.reference.reference_wrench`); the vehicle pose and the joint angles
  by 1 (they are in m and rad, O(1) for any platform that fits the scene);
- rows g = s_g g_s: each allocation (or wrench box) row of the vehicle by the thrust capacity along
  it, C_i = sum_k |S_ik| u_max,k (a row the thrusters cannot push, as the Girona500's roll, takes
  the largest capacity of its kind: force or moment); each joint-torque row by its torque limit;
  the geometric rows (position, orientation, clearances, in m and rad) by 1;
- the objective f = s_f f_s: the thesis objective by max(F_ref, M_ref) (squared for l2), the
  normalised one (already dimensionless) by 1.

Every factor is rounded to a power of two, so the conversions are exact in floating point: a bound
or a start maps to the scaled NLP and back bit for bit, and scaling a platform's forces by 2^k
leaves the scaled NLP the same. Multipliers convert as lam_g = lam_g_s s_f / s_g and
lam_x = lam_x_s s_f / D (CasADi's convention on both sides).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..statics.reference import thrust_capacity

__all__ = ["NLPScaling", "ScaledNLP", "hover_scaling", "power_of_two"]


def power_of_two(values) -> np.ndarray:
    """Each value rounded to the nearest power of two (in log scale); 1 where it is not positive and finite."""
    v = np.atleast_1d(np.asarray(values, float))
    ok = np.isfinite(v) & (v > 0)
    out = np.ones_like(v)
    out[ok] = np.exp2(np.round(np.log2(v[ok])))
    return out


@dataclass(frozen=True)
class NLPScaling:
    """x = D x_s, g = s_g g_s, f = s_f f_s (D, s_g powers of two); converts points, bounds and multipliers."""

    D: np.ndarray  # (nx,)
    s_g: np.ndarray  # (ng,)
    s_f: float

    @classmethod
    def identity(cls, nx: int, ng: int) -> NLPScaling:
        return cls(np.ones(nx), np.ones(ng), 1.0)

    @property
    def is_identity(self) -> bool:
        return bool(np.all(self.D == 1.0) and np.all(self.s_g == 1.0) and self.s_f == 1.0)

    def x_to_scaled(self, x) -> np.ndarray:
        return np.asarray(x, float) / self.D

    def x_to_si(self, x_s) -> np.ndarray:
        return np.asarray(x_s, float) * self.D

    def g_to_scaled(self, g) -> np.ndarray:
        return np.asarray(g, float) / self.s_g

    def duals_to_si(self, lam_x_s, lam_g_s) -> tuple[np.ndarray, np.ndarray]:
        """(lam_x, lam_g) of the SI NLP from the scaled NLP's."""
        return np.asarray(lam_x_s, float) * self.s_f / self.D, np.asarray(lam_g_s, float) * self.s_f / self.s_g

    def duals_to_scaled(self, lam_x, lam_g) -> tuple[np.ndarray, np.ndarray]:
        """(lam_x_s, lam_g_s) of the scaled NLP from the SI NLP's."""
        return np.asarray(lam_x, float) * self.D / self.s_f, np.asarray(lam_g, float) * self.s_g / self.s_f

    def nlp(self, nlp: dict) -> dict:
        """The scaled symbolic NLP {x: x_s, p, f: f_s, g: g_s} of an SI one."""
        if self.is_identity:
            return nlp
        x, P = nlp["x"], nlp["p"]
        x_s = ca.SX.sym("x", x.shape[0])
        f, g = ca.substitute([nlp["f"], nlp["g"]], [x], [ca.DM(self.D) * x_s])
        return {"x": x_s, "p": P, "f": f / self.s_f, "g": g / ca.DM(self.s_g)}


@dataclass
class ScaledNLP:
    """What the solvers run on: the scaled NLP and its bounds (the shape :class:`InteriorPoint` reads)."""

    nlp: dict
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    scaling: NLPScaling
    _funs: tuple | None = field(default=None, repr=False)

    @classmethod
    def of(cls, nlp: dict, lbx, ubx, lbg, ubg, scaling: NLPScaling) -> ScaledNLP:
        return cls(scaling.nlp(nlp), lbx / scaling.D, ubx / scaling.D, lbg / scaling.s_g, ubg / scaling.s_g, scaling)

    def row_tolerance(self, relative: float, absolute: float) -> float:
        """A solver's tolerance on the scaled rows: ``relative`` (of the platform's own magnitudes),
        tightened where needed so that every row also holds to ``absolute`` in SI (row i's SI
        violation is s_g,i times its scaled one)."""
        return float(min(relative, absolute / self.scaling.s_g.max(initial=1.0)))

    @property
    def nx(self) -> int:
        return int(self.nlp["x"].shape[0])

    def functions(self) -> tuple[ca.Function, ca.Function, ca.Function, ca.Function]:
        """(f, g, grad f, jac g) of the scaled NLP as CasADi Functions of (x_s, P), built on first use."""
        if self._funs is None:
            x, P, f, g = (self.nlp[k] for k in ("x", "p", "f", "g"))
            self._funs = (
                ca.Function("f_s", [x, P], [f]),
                ca.Function("g_s", [x, P], [g]),
                ca.Function("grad_f_s", [x, P], [ca.gradient(f, x)]),
                ca.Function("jac_g_s", [x, P], [ca.jacobian(g, x)]),
            )
        return self._funs


def _group_fallback(cap: np.ndarray) -> np.ndarray:
    """Capacities with an unactuated row (0) given the largest capacity of its kind (force rows 0-2, moment 3-5)."""
    out = np.asarray(cap, float).copy()
    for rows in (slice(0, 3), slice(3, 6)):
        part = out[rows]
        part[part <= 0] = part.max(initial=0.0)
    return out


def hover_scaling(problem) -> NLPScaling:
    """The :class:`NLPScaling` of a :class:`~uvms_gym.optim.HoverProblem` (module docstring)."""
    spec, idx = problem.spec, problem.idx
    f_ref, m_ref = problem.reference
    D = np.ones(problem.nx)
    D[idx["lam"]] = power_of_two([f_ref, m_ref])
    thr = spec.thrusters
    D[idx["u"]] = power_of_two(np.maximum(np.abs(thr.u_min), np.abs(thr.u_max)))[: D[idx["u"]].size]
    s_g = np.ones(problem.ng)
    vehicle_rows = power_of_two(_group_fallback(thrust_capacity(spec)))
    torque_rows = power_of_two(spec.arm.torque_limits)
    for name, rows in problem.blocks.items():
        if name == "allocation":
            s_g[rows] = vehicle_rows
        elif name == "joint_torque":
            s_g[rows] = torque_rows
        elif name == "wrench_box":
            s_g[rows] = np.concatenate([vehicle_rows, torque_rows])
    if problem.objective == "normalised":
        s_f = 1.0
    else:
        s_f = float(power_of_two(max(f_ref, m_ref))[0])
        if problem.norm == "l2":
            s_f *= s_f
    return NLPScaling(D, s_g, s_f)
