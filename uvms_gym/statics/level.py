"""Fast level-vehicle statics (configuration env, NLP starts): one Pinocchio pass and a two-variable LP.

With the vehicle level (roll = pitch = 0) the statics of a UVMS depend on the joint angles only:
the restoring vector g(q) and the wrench map E(q) = J^T [e_f 0; 0 e_mu] are invariant under
the vehicle's position and yaw (gravity is vertical, and a yaw turns J and the EE axes
together). :class:`LevelStatics` therefore evaluates everything once at eta = 0, with one
``computeJointJacobians`` pass, and the env maps positions to {I} with a yaw rotation.

:class:`WrenchLP` solves the fixed-configuration LP of :func:`uvms_gym.statics.max_wrench`
exactly, without a general LP solver, when the thrusters have no redundancy (S_v has full
column rank, as for the Girona500). Then the allocation S_v u = g_v + E_v lam splits into

* equality rows N^T (g_v + E_v lam) = 0 (N: a basis of the left null space of S_v; for the
  Girona500 this is the unactuated roll row), and
* the thrusts u = S_v^+ (g_v + E_v lam), affine in lam,

so the whole LP lives in the plane of lam = [lam_f, lam_mu]: half-planes from the thrust and
joint-torque limits and lam >= 0, intersected with the equality rows (usually one line). The
equality holds to the verification's tolerance; where a bounded row is nearly parallel to the
line (at almost every optimum the force's roll lever vanishes and the line runs along
lam_mu ~ 0), the line is replaced by that strip.
Every objective norm of the library (l1, l2, linf) is convex in lam, so its maximum over the
feasible polygon (or segment) is attained at a vertex; the vertices are enumerated in closed
form. With redundant thrusters the class falls back to :func:`~uvms_gym.statics.max_wrench`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import UserInputError
from ..models.pinocchio_model import PinocchioModel
from ..validation import TOLERANCE
from . import NORMS, max_wrench, wrench_norm

__all__ = ["LevelStatics", "LevelState", "WrenchLP", "WrenchResult"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_FEAS_TOL = 1e-7  # N or N m: the feasibility tolerance of the LP rows (HiGHS' default primal tolerance)
_LAM_MAX = 1e6  # a box that keeps the polygon bounded even for a degenerate wrench map
_EQ_TOL = TOLERANCE  # N m: the unactuated rows hold as the verification checks them
_S_TOL = 1e-3  # N or N m along the equality line: a bound on it more uncertain than this is noise


@dataclass(frozen=True)
class LevelState:
    """Kinematics and statics of a level UVMS at joint angles q, computed at eta = 0.

    Positions are in {V} (equal to {I} at eta = 0); ``g`` and ``E``-building Jacobian ``J`` are
    in zeta coordinates and, for a level vehicle, valid at every position and yaw.
    """

    p_E: np.ndarray  # (3,) EE position in {V}
    R_E: np.ndarray  # (3, 3) {V}_R_E
    J: np.ndarray  # (6, 6+n) geometric Jacobian at eta = 0
    g: np.ndarray  # (6+n,) restoring vector
    origins: np.ndarray  # (n+1, 3) DH frame origins {0}..{n} in {V}


class LevelStatics:
    """One Pinocchio pass per configuration (no model construction after ``__init__``)."""

    def __init__(self, model: PinocchioModel):
        self.numeric = model
        spec = model.spec
        self.spec = spec
        self._m = model.model
        self._d = self._m.createData()  # private data: never disturbs model.data
        n = spec.n_joints
        self._ee = self._frame("ee")
        buoyancy = model.buoyancy_frames  # vehicle, links, and an arm base body if any
        self._cb = [self._frame(name) for name, _ in buoyancy]
        self._origins = [self._frame(f"frame{i}") for i in range(n + 1)]
        volumes = np.array([volume for _, volume in buoyancy])
        self._buoy = spec.fluid.rho * spec.fluid.g * volumes  # N, upward force at each CB
        self._qpin = np.zeros(self._m.nq)
        self._qpin[6] = 1.0  # identity quaternion (x, y, z, w)

    def _frame(self, name: str) -> int:
        if not self._m.existFrame(name):
            raise ValueError(f"the Pinocchio model has no frame '{name}'")
        return self._m.getFrameId(name)

    def at(self, q: np.ndarray) -> LevelState:
        p_E, R_E, J, g = self.statics(q)
        origins = np.array([self._d.oMf[f].translation for f in self._origins])
        return LevelState(p_E=p_E, R_E=R_E, J=J, g=g, origins=origins)

    def statics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(p_E, R_E, J, g) of :meth:`at` (the same numbers) without the frame origins: what a start needs."""
        m, d = self._m, self._d
        qpin = self._qpin.copy()
        qpin[7:] = q
        pin.computeJointJacobians(m, d, qpin)
        pin.updateFramePlacements(m, d)
        J = pin.getFrameJacobian(m, d, self._ee, _LWA)
        # Buoyancy -rho V g_I at each CB enters the left-hand side as +J_CB^T (rho V g e_z).
        g_buoy = sum(b * pin.getFrameJacobian(m, d, f, _LWA)[2] for b, f in zip(self._buoy, self._cb, strict=True))
        oMe = d.oMf[self._ee]
        p_E, R_E = oMe.translation.copy(), oMe.rotation.copy()
        g = pin.computeGeneralizedGravity(m, d, qpin) + g_buoy
        return p_E, R_E, J, g


@dataclass(frozen=True)
class WrenchResult:
    """The fixed-configuration LP's answer, as :class:`uvms_gym.statics.FixedWrench` plus diagnostics."""

    objective: float
    lam: np.ndarray
    thrust: np.ndarray  # (p,) the allocation at lam (least squares when infeasible)
    joint_torque: np.ndarray  # (n,)
    feasible: bool
    roll_imbalance: float  # N m: least-squares residual |N^T g_v| of the allocation at lam = 0
    thrust_excess: float  # N: sum of thrust-limit excesses of S^+ g_v (lam = 0)
    torque_excess: float  # N m: sum of joint-torque-limit excesses of g_m (lam = 0)


class WrenchLP:
    """Exact maximal wrench norm at a fixed configuration (see the module docstring)."""

    def __init__(self, spec, norm: str = "l1"):
        if norm not in NORMS:
            raise UserInputError(f"norm: expected one of {NORMS}, got {norm!r}")
        self.spec, self.norm = spec, norm
        S = spec.thrusters.tcm
        U, s, Vt = np.linalg.svd(S)
        rank = int(np.sum(s > 1e-10 * max(1.0, s[0])))
        self.redundant = rank < S.shape[1]  # thrusters with a null space: use the general LP
        self._S_pinv = np.linalg.pinv(S)
        self._N = U[:, rank:].T.copy()  # (6 - rank, 6): left null space rows
        self._u_min, self._u_max = spec.thrusters.u_min, spec.thrusters.u_max
        self._t = spec.arm.torque_limits
        # Two-sided rows lo <= base + M lam <= hi: p thrusts, n joint torques, then lam itself.
        p, n = S.shape[1], spec.n_joints
        self._p, self._n = p, n
        self._M = np.zeros((p + n + 2, 2))
        self._M[p + n :] = np.eye(2)
        self._base = np.zeros(p + n + 2)
        self._lo = np.concatenate([self._u_min, -self._t, [0.0, 0.0]])
        self._hi = np.concatenate([self._u_max, self._t, [_LAM_MAX, _LAM_MAX]])
        self._tol = _FEAS_TOL * (1.0 + np.maximum(np.abs(self._lo), np.abs(self._hi)))
        self._pairs: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # np.triu_indices(k, 1), per row count
        self._bands: dict[float, tuple] = {}  # slack -> the strip's (lo, hi, tol) rows (see _band_rows)
        k = self._N.shape[0]
        # The strip's rows [M; C] and [base; N^T g_v] in one buffer (the lam rows fixed, as in _M)
        self._MC = np.zeros((p + n + 2 + k, 2))
        self._MC[p + n : p + n + 2] = np.eye(2)
        self._bC = np.zeros(p + n + 2 + k)

    def solve(
        self, g: np.ndarray, E: np.ndarray, w: float, model=None, eta=None, q=None, axes=None, slack: float = 0.0
    ) -> WrenchResult:
        """Maximise wrench_norm(lam, w) subject to the allocation model at (g, E).

        ``model, eta, q, axes`` (the Pinocchio model, configuration and (force_axis, moment_axis))
        are only used by the fallback for redundant thrusters.

        ``slack`` > 0 relaxes the unactuated rows to |N^T (g_v + E_v lam)| <= slack (N or N m):
        not the exact LP, but a start for the NLP. At a configuration near an optimum the
        leftover roll lever caps lam_f below the thrust limits the optimum reaches; the band
        lets the start carry about the optimum's wrench.
        """
        g_v, g_m = g[:6], g[6:]
        u0 = self._S_pinv @ g_v
        Ng = self._N @ g_v
        roll = float(np.sqrt(Ng @ Ng))
        thrust_excess = float(np.maximum(0.0, np.maximum(u0 - self._u_max, self._u_min - u0)).sum())
        torque_excess = float(np.maximum(0.0, np.abs(g_m) - self._t).sum())
        diag = (roll, thrust_excess, torque_excess)
        if self.redundant:
            fw = max_wrench(model, eta, q, w=w, norm=self.norm, force_axis=axes[0], moment_axis=axes[1])
            thrust = fw.thrust if fw.thrust is not None else np.clip(u0, self._u_min, self._u_max)
            return WrenchResult(fw.objective, fw.lam, thrust, fw.joint_torque, fw.feasible, *diag)
        lam, Uq, C = self._optimum(g, E, w, u0, Ng, slack)
        if lam is None:
            return WrenchResult(0.0, np.zeros(2), u0, g_m.copy(), False, *diag)
        E_m = E[6:]
        # Within the band only: the exact rows may still be off (a start, not an LP answer).
        feasible = slack <= 0.0 or bool(np.all(np.abs(Ng + C @ lam) <= _FEAS_TOL * (1.0 + np.abs(Ng))))
        return WrenchResult(wrench_norm(lam, w, self.norm), lam, u0 + Uq @ lam, g_m + E_m @ lam, feasible, *diag)

    def lam_thrust(
        self, g: np.ndarray, E: np.ndarray, w: float, model=None, eta=None, q=None, axes=None, slack: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """(``lam``, ``thrust``) of :meth:`solve` with the same arguments (the same numbers), without
        its diagnostics: all a decoded start needs."""
        if self.redundant:
            res = self.solve(g, E, w, model, eta, q, axes, slack)
            return res.lam, res.thrust
        g_v = g[:6]
        u0 = self._S_pinv @ g_v
        lam, Uq, _ = self._optimum(g, E, w, u0, self._N @ g_v, slack)
        if lam is None:
            return np.zeros(2), u0
        return lam, u0 + Uq @ lam

    def _optimum(self, g, E, w, u0, Ng, slack) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """(the maximiser lam >= 0 or None if the LP is empty, Uq, C) for thrusters without redundancy."""
        g_m = g[6:]
        E_v, E_m = E[:6], E[6:]
        Uq = self._S_pinv @ E_v  # u = u0 + Uq lam
        # Two-sided rows lo <= base + M lam <= hi: thrusts, joint torques, 0 <= lam <= _LAM_MAX.
        p, n = self._p, self._n
        C = self._N @ E_v  # the unactuated rows: C lam = -N^T g_v
        if slack > 0.0 and len(Ng):
            # _strip_vertices(M, base, C, -Ng, band) on rows kept in one buffer: the same numbers
            MC, bC = self._MC, self._bC
            MC[:p], MC[p : p + n], MC[p + n + 2 :] = Uq, E_m, C
            bC[:p], bC[p : p + n], bC[p + n + 2 :] = u0, g_m, Ng
            pts = self._polygon_vertices(MC, bC, *self._band_rows(float(slack)))
            vertices = pts if len(pts) else None
        else:
            M, base = self._M, self._base
            M[:p], M[p : p + n] = Uq, E_m
            base[:p], base[p : p + n] = u0, g_m
            vertices = self._vertices(M, base, C, -Ng)
        if vertices is None:
            return None, Uq, C
        if len(vertices) == 1:
            lam = vertices[0]
        else:
            values = [wrench_norm(v, w, self.norm) for v in vertices]
            lam = vertices[values.index(max(values))]
        return np.maximum(lam, 0.0), Uq, C

    def _band_rows(self, slack: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lo, hi, tol) of the strip's rows for a band of half-width ``slack`` (cached per value)."""
        rows = self._bands.get(slack)
        if rows is None:
            band = np.full(self._N.shape[0], slack)
            lo, hi = np.concatenate([self._lo, -band]), np.concatenate([self._hi, band])
            rows = self._bands[slack] = (lo, hi, _FEAS_TOL * (1.0 + np.maximum(np.abs(lo), np.abs(hi))))
        return rows

    def _inside(self, M, base, pts, lo=None, hi=None, tol=None) -> np.ndarray:
        if lo is None:
            lo, hi, tol = self._lo, self._hi, self._tol
        elif tol is None:
            tol = _FEAS_TOL * (1.0 + np.maximum(np.abs(lo), np.abs(hi)))
        vals = pts @ M.T + base
        return ((vals >= lo - tol) & (vals <= hi + tol)).all(axis=-1)

    def _vertices(self, M, base, C, d) -> np.ndarray | None:
        """Candidate maximisers: the vertices of {lo <= base + M lam <= hi, C lam = d} (None if empty)."""
        k = C.shape[0]
        if k == 1:  # one equality row (the Girona500's roll): closed form
            c = C[0]
            cc = float(c @ c)
            rank = 1 if cc > 1e-24 else 0
            if rank:
                lam_p = c * (float(d[0]) / cc)
                v = np.array([-c[1], c[0]]) / math.sqrt(cc)
        elif k:
            _, s, Vt = np.linalg.svd(C)
            rank = int(np.sum(s > 1e-12))
            if rank:
                lam_p = np.linalg.lstsq(C, d, rcond=None)[0]
                v = Vt[-1]
        else:
            rank = 0
        if rank == 0:
            if k and np.abs(d).max() > _FEAS_TOL:
                return None
            pts = self._polygon_vertices(M, base)
            return pts if len(pts) else None
        if k > 1 and np.abs(C @ lam_p - d).max() > _FEAS_TOL:
            return None  # inconsistent equality rows
        if rank == 2:
            pts = lam_p[None, :]
            return pts if self._inside(M, base, pts)[0] else None
        # The line lam = lam_p + s v: each row lo <= x0 + slope s <= hi bounds s.
        x0, slope = base + M @ lam_p, M @ v
        if k == 1:
            # The equality holds to _EQ_TOL, so lam lives in a strip of half-width w around the
            # line. A row nearly parallel to the line (the lam_mu >= 0 row when the force's lever
            # about the unactuated axis vanishes, as at almost every optimum) then bounds s by
            # noise over noise: solve the strip itself instead.
            w = _EQ_TOL / math.sqrt(cc)
            if np.any(np.abs(slope) * _S_TOL < np.abs(M @ (c / math.sqrt(cc))) * w):
                return self._strip_vertices(M, base, C, d, np.array([_EQ_TOL]))
        lo, hi = self._lo - self._tol, self._hi + self._tol
        steep = np.abs(slope) > 1e-12
        flat = ~steep
        if flat.any() and ((x0[flat] < lo[flat]) | (x0[flat] > hi[flat])).any():
            return None
        sl = slope[steep]
        s1, s2 = (self._lo[steep] - x0[steep]) / sl, (self._hi[steep] - x0[steep]) / sl
        s_lo, s_hi = float(np.minimum(s1, s2).max()), float(np.maximum(s1, s2).min())
        if s_lo <= s_hi:
            return np.array([lam_p + s_lo * v, lam_p + s_hi * v])
        pts = (lam_p + 0.5 * (s_lo + s_hi) * v)[None, :]  # empty only within the tolerance: one point
        return pts if self._inside(M, base, pts)[0] else None

    def _strip_vertices(self, M, base, C, d, band) -> np.ndarray | None:
        """Vertices of {lo <= base + M lam <= hi, |C lam - d| <= band} (None if empty)."""
        rows = (np.vstack([M, C]), np.concatenate([base, -d]))
        pts = self._polygon_vertices(*rows, np.concatenate([self._lo, -band]), np.concatenate([self._hi, band]))
        return pts if len(pts) else None

    def _polygon_vertices(self, M, base, lo=None, hi=None, tol=None) -> np.ndarray:
        """Vertices of the polygon {lo <= base + M lam <= hi} (default: the LP's own rows): feasible
        pairwise intersections of its edges (``tol``: the rows' tolerance, computed if not given)."""
        if lo is None:
            lo, hi, tol = self._lo, self._hi, self._tol
        # the edges a . lam = b: rows of A = [M; -M], b = [hi - base; base - lo]
        r = M.shape[0]
        A = np.empty((2 * r, 2))
        A[:r] = M
        np.negative(M, out=A[r:])
        b = np.empty(2 * r)
        np.subtract(hi, base, out=b[:r])
        np.subtract(base, lo, out=b[r:])
        pairs = self._pairs.get(2 * r)
        if pairs is None:
            pairs = self._pairs[2 * r] = np.triu_indices(2 * r, k=1)
        i, j = pairs
        Ax, Ay = A[:, 0], A[:, 1]
        a1x, a1y, a2x, a2y = Ax[i], Ay[i], Ax[j], Ay[j]
        det = a1x * a2y - a1y * a2x
        ok = np.abs(det) > 1e-12
        i, j = i[ok], j[ok]
        a1x, a1y, a2x, a2y, det = a1x[ok], a1y[ok], a2x[ok], a2y[ok], det[ok]
        b1, b2 = b[i], b[j]
        pts = np.empty((det.size, 2))
        pts[:, 0] = (b1 * a2y - b2 * a1y) / det
        pts[:, 1] = (a1x * b2 - a2x * b1) / det
        return pts[self._inside(M, base, pts, lo, hi, tol)]
