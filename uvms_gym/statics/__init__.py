"""UVMS statics: tau = g(eta2, q) + J^T h_e (thesis eq. 3.2), actuator limits, wrench capacity.

This module holds the general forms (box limits, the wrench map, the fixed-configuration LP on a
general LP solver); :mod:`uvms_gym.statics.level` the fast level-vehicle statics and the
closed-form two-variable LP that the configuration env and the NLP starts use.

``h_e = [lam_f e_f; lam_mu e_mu]`` is the wrench the end effector applies to the environment,
with unit axes e_f = I_R_E a_f and e_mu = I_R_E a_mu fixed in the EE frame (thesis eq. 3.6).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy.optimize import linprog

from ..errors import UserInputError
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
    "ZonotopeLP",
    "reference_wrench",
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
    raise UserInputError(f"norm: expected one of {NORMS}, got {norm!r}")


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
        raise UserInputError(f"norm: expected one of {NORMS}, got {norm!r}")
    if actuators not in ACTUATORS:
        raise UserInputError(f"actuators: expected one of {ACTUATORS}, got {actuators!r}")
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
    A_eq: np.ndarray | None
    b_eq: np.ndarray | None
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
    zlp = ZonotopeLP.of(spec) if actuators == "allocation" else None
    fast = zlp.at(g, E) if zlp is not None else None

    def best_along(direction) -> np.ndarray | None:
        if fast is not None:
            z = fast.best_along(direction)
            if z is not None:
                return z
        c = np.zeros(nz)
        c[:2] = -np.asarray(direction, float)
        return _lp(c, A_ub, b_ub, A_eq, b_eq, bounds)

    found: list[np.ndarray | None]
    if norm == "l1":
        found = [best_along([1 - w, w])]
    elif norm == "linf":
        found = [best_along([1.0, 0.0]), best_along([0.0, 1.0])]
    else:
        found = list(_pareto_vertices(best_along))
    candidates = [z for z in found if z is not None]
    if not candidates:
        return FixedWrench(0.0, np.zeros(2), None, np.zeros(n), feasible=False)
    z = max(candidates, key=lambda z: wrench_norm(z[:2], w, norm))
    lam = np.maximum(z[:2], 0.0)
    torque = g[6:] + E[6:] @ lam
    thrust = z[2:] if actuators == "allocation" else None
    return FixedWrench(wrench_norm(lam, w, norm), lam, thrust, torque, feasible=True)


_Z_TOL = 1e-10  # relative: a polygon vertex must satisfy every row to this (rounding only)
_Z_LAM_MAX = 1e6  # a box that keeps the lam polygon bounded; an optimum on it goes to linprog


class ZonotopeLP:
    """The allocation LP of :func:`max_wrench` in closed form for redundant thrusters of full rank.

    With S (6 x p, rank 6, p > 6) the wrenches S u over the thrust box form a zonotope whose
    facets (normals n_k orthogonal to 5 independent columns, half-widths h_k = sum_i r_i |n_k s_i|
    about the centre c) depend on the spec only. The LP's feasible lam are then a polygon:
    |n_k (g_v + E_v lam - c)| <= h_k, the joint-torque rows and lam >= 0, whose vertices are
    enumerated exactly; a linear objective peaks at one. The thrusts at the optimal lam come from
    the active facets (their non-parallel columns sit at a bound) and a minimum-norm solve for
    the rest. ``best_along`` returns None whenever this is not conclusive (empty polygon,
    optimum on the artificial lam box, thrusts not recovered in the box): the caller then asks
    linprog, so infeasible and unbounded LPs are reported by linprog exactly as before.
    """

    _cache: dict = {}

    @classmethod
    def of(cls, spec: UVMSSpec) -> ZonotopeLP | None:
        """The (cached) solver for ``spec``, or None when its thrusters are not redundant of rank 6."""
        S, lo, hi, t = spec.thrusters.tcm, spec.thrusters.u_min, spec.thrusters.u_max, spec.arm.torque_limits
        key = (S.tobytes(), lo.tobytes(), hi.tobytes(), t.tobytes(), S.shape)
        if key not in cls._cache:
            ok = S.shape[0] == 6 and S.shape[1] > 6 and np.linalg.matrix_rank(S) == 6
            cls._cache[key] = cls(S, lo, hi, t) if ok else None
        return cls._cache[key]

    def __init__(self, S, u_min, u_max, t):
        self.S, self.u_min, self.u_max, self.t = S, np.asarray(u_min, float), np.asarray(u_max, float), t
        p = S.shape[1]
        self.mid, self.rad = 0.5 * (self.u_min + self.u_max), 0.5 * (self.u_max - self.u_min)
        self.c = S @ self.mid
        normals = []
        for sub in combinations(range(p), 5):
            _, s, Vt = np.linalg.svd(S[:, sub].T)
            if s[-1] <= 1e-9 * s[0]:
                continue
            nk = Vt[-1]
            nk = nk * np.sign(nk[np.argmax(np.abs(nk) > 1e-12)])
            if not any(abs(abs(nk @ m) - 1.0) < 1e-12 for m in normals):
                normals.append(nk)
        self.Nf = np.array(normals)  # (F, 6) unit facet normals
        self.NS = self.Nf @ S  # n_k . s_i
        self.NS[np.abs(self.NS) < 1e-12] = 0.0
        self.h = np.abs(self.NS) @ self.rad
        F, n = len(normals), len(t)
        self._F, self._n = F, n
        # two-sided rows lo <= base + M lam <= hi: facets, joint torques, lam
        self.lo = np.concatenate([-self.h, -t, [0.0, 0.0]])
        self.hi = np.concatenate([self.h, t, [_Z_LAM_MAX, _Z_LAM_MAX]])
        self.tol = _Z_TOL * (1.0 + np.maximum(np.abs(self.lo), np.abs(self.hi)))
        r = F + n + 2
        self.pairs = np.triu_indices(2 * r, k=1)

    def at(self, g, E) -> _ZonotopePolygon:
        return _ZonotopePolygon(self, np.asarray(g, float), np.asarray(E, float))


class _ZonotopePolygon:
    """The feasible lam polygon of one configuration (vertices computed on first use)."""

    def __init__(self, zlp: ZonotopeLP, g, E):
        self.z, self.g, self.E = zlp, g, E
        self._pts: np.ndarray | None = None

    def vertices(self) -> np.ndarray:
        if self._pts is None:
            z, g, E = self.z, self.g, self.E
            F, n = z._F, z._n
            M = np.zeros((F + n + 2, 2))
            base = np.zeros(F + n + 2)
            M[:F], base[:F] = z.Nf @ E[:6], z.Nf @ (g[:6] - z.c)
            M[F : F + n], base[F : F + n] = E[6:], g[6:]
            M[F + n :] = np.eye(2)
            A = np.vstack([M, -M])
            b = np.concatenate([z.hi - base, base - z.lo])
            i, j = z.pairs
            det = A[i, 0] * A[j, 1] - A[i, 1] * A[j, 0]
            scale = np.hypot(A[i, 0], A[i, 1]) * np.hypot(A[j, 0], A[j, 1])
            ok = np.abs(det) > 1e-12 * np.maximum(scale, 1e-300)
            i, j, det = i[ok], j[ok], det[ok]
            pts = np.empty((det.size, 2))
            pts[:, 0] = (b[i] * A[j, 1] - b[j] * A[i, 1]) / det
            pts[:, 1] = (A[i, 0] * b[j] - A[j, 0] * b[i]) / det
            vals = pts @ M.T + base
            inside = ((vals >= z.lo - z.tol) & (vals <= z.hi + z.tol)).all(axis=1)
            self._pts = pts[inside]
        return self._pts

    def best_along(self, direction) -> np.ndarray | None:
        """z = [lam, u] maximising direction . lam, or None (not conclusive: ask linprog)."""
        pts = self.vertices()
        if not len(pts):
            return None
        lam = pts[int(np.argmax(pts @ np.asarray(direction, float)))]
        if lam.max() >= 0.5 * _Z_LAM_MAX:
            return None
        lam = np.maximum(lam, 0.0)
        u = self.thrust(lam)
        return None if u is None else np.concatenate([lam, u])

    def thrust(self, lam) -> np.ndarray | None:
        """Thrusts u in the box with S u = g_v + E_v lam (None if not found to 1e-9)."""
        z = self.z
        x = self.g[:6] + self.E[:6] @ lam
        y = z.Nf @ (x - z.c)
        v = np.zeros(len(z.mid))  # u = mid + rad * v, |v| <= 1
        fixed = np.zeros(len(z.mid), bool)
        for k in np.flatnonzero(np.abs(y) >= z.h - _Z_TOL * (1.0 + z.h)):
            cols = z.NS[k] != 0.0
            v[cols] = np.sign(z.NS[k, cols]) * np.sign(y[k])
            fixed |= cols
        free = ~fixed
        rhs = x - z.c - z.S[:, fixed] @ (z.rad[fixed] * v[fixed])
        if free.any():
            A = z.S[:, free] * z.rad[free]
            vf = np.linalg.lstsq(A, rhs, rcond=None)[0]
            if np.abs(vf).max() > 1.0:
                vf = _into_box(vf, A)
                if vf is None:
                    return None
            v[free] = vf
        if np.abs(v).max() > 1.0 + 1e-12:
            return None
        u = np.clip(z.mid + z.rad * v, z.u_min, z.u_max)
        if np.abs(z.S @ u - x).max() > 1e-9 * (1.0 + np.abs(x).max()):
            return None
        return u


def _into_box(v0, A) -> np.ndarray | None:
    """A point of {v0 + Z y} (Z: a basis of A's null space, at most 2 columns) in [-1, 1]^m: the
    centre of that segment or polygon (None if it is empty or has more dimensions)."""
    _, s, Vt = np.linalg.svd(A)
    rank = int(np.sum(s > 1e-10 * max(1.0, s[0])))
    Z = Vt[rank:].T
    k = Z.shape[1]
    tol = 1e-12
    if k == 1:
        zc = Z[:, 0]
        steep = np.abs(zc) > 1e-12
        if np.any(np.abs(v0[~steep]) > 1.0 + tol):
            return None
        s1, s2 = (-1.0 - v0[steep]) / zc[steep], (1.0 - v0[steep]) / zc[steep]
        a, b = np.minimum(s1, s2).max(), np.maximum(s1, s2).min()
        return v0 + 0.5 * (a + b) * zc if a <= b + tol else None
    if k != 2:
        return None
    # the polygon |v0 + Z y| <= 1 in y: rows a . y <= b
    Ar = np.vstack([Z, -Z])
    b = np.concatenate([1.0 - v0, 1.0 + v0])
    i, j = np.triu_indices(len(b), k=1)
    det = Ar[i, 0] * Ar[j, 1] - Ar[i, 1] * Ar[j, 0]
    ok = np.abs(det) > 1e-12
    i, j, det = i[ok], j[ok], det[ok]
    y = np.column_stack([(b[i] * Ar[j, 1] - b[j] * Ar[i, 1]) / det, (Ar[i, 0] * b[j] - Ar[j, 0] * b[i]) / det])
    y = y[(y @ Ar.T <= b + tol).all(axis=1)]
    return v0 + Z @ y.mean(axis=0) if len(y) else None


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
from .reference import reference_wrench  # noqa: E402
