"""The `auto` route's fast path: a small dense primal-dual interior point from a good start.

On this small NLP most of an IPOPT call is overhead around a tiny linear system, per call and per
iteration. :class:`InteriorPoint` runs the same kind of method (a log-barrier on the inequalities
with slacks, Newton steps on the perturbed KKT conditions, fraction-to-the-boundary, a
backtracking l1 merit line search, IPOPT's monotone barrier update) on three CasADi functions of
the problem (the whole Newton system, f, g, grad f, J_g and the Lagrangian Hessian in one call;
the merit; the inequalities). From the learned start it converges in about as many iterations as
IPOPT does.

What runs where: the whole solve loop is C (``_ip_loop.c``, compiled together with the CasADi C
of those three functions into one library through :mod:`uvms_gym.codegen`'s checked cache): one
ctypes call per solve, with every buffer allocated once per :class:`InteriorPoint`. Without a C
compiler, with ``UVMS_GYM_CODEGEN=0``, or if that library fails to build or load, the same
algorithm runs in numpy around the compiled functions (:meth:`InteriorPoint._solve_numpy`, the
reference the C mirrors step for step; :attr:`InteriorPoint.native` says which). Both give the same
:class:`PolishResult`: same verdict and iteration count, points equal up to the rounding of their
dense solvers (~1e-9 relative; the numpy loop is equally sensitive to a 1e-15 change of its start).
The C loop is several times faster than the numpy one; the library (a large generated C file) is
built once per problem structure.

What it certifies (:attr:`PolishResult.certified`): a first-order KKT point of the NLP, as
IPOPT's ``Solve_Succeeded`` does: every equality and inequality row and every bound holds (bounds
exactly, rows to ``tol``), the multipliers of the inequalities have the right sign (>= 0 by
construction), and stationarity, complementarity (s_j v_j) and the constraint residual are all
below ``tol`` (1e-9, with IPOPT's dual scaling s_d). The loop runs on the problem's scaled NLP
(``problem.scaled``, :mod:`uvms_gym.optim.scaling`: thrusts, wrench and force/torque rows in the
platform's own magnitudes, the objective by its reference wrench), so ``tol`` is relative to the
platform's scale and means the same on a 20 kg and a 2 t vehicle. Starts go in, and points and
multipliers come out, in SI (CasADi's convention of ``problem.nlp``); :attr:`PolishResult.kkt_error`
is the scaled NLP's. The caller then runs the independent verification
(:func:`~uvms_gym.optim.verify.verify_configuration`, 1e-6 in SI) on the point; only both together
make a success. Second-order conditions are not checked (nor by IPOPT).

The KKT system of an NLP belongs to the NLP, so this lives in the optim layer and uses only
``problem.scaled`` (or, for an object without it, ``problem.nlp`` and its bounds unscaled); the
tracker's machinery (:mod:`uvms_gym.planning`) is not imported.
"""

from __future__ import annotations

import ctypes
import os
import weakref
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from ..codegen import Buffered, compiled, compiled_library
from .scaling import NLPScaling

__all__ = ["PolishResult", "InteriorPoint", "interior_point", "REASONS"]

TOL = 1e-9  # KKT error of the scaled NLP at which a point is certified (IPOPT's tol here)
MU_INIT = 1e-2  # the initial barrier: from the policy's start, no other tried needs fewer iterations
MAX_ITER = 30  # a good start converges well within this; beyond it the fallback is cheaper
BOUND_PUSH = 1e-2  # relative push of the start off its bounds (IPOPT's default)
# PolishResult.reason by code (the C loop returns the code: IPL_* in _ip_loop.c, same order)
REASONS = ("KKT point", "non-finite evaluation", "singular KKT matrix", "no KKT point after {max_iter} iterations")
REASON_KKT, REASON_NON_FINITE, REASON_SINGULAR, REASON_MAX_ITER = range(len(REASONS))
LOOP_SOURCE = Path(__file__).with_name("_ip_loop.c")


def _reason(code: int, max_iter: int) -> str:
    return REASONS[code].format(max_iter=max_iter)


@dataclass
class PolishResult:
    """The interior point's end point (SI, CasADi's multiplier convention) and its verdict."""

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    iterations: int
    certified: bool  # a KKT point to TOL (see the module docstring); verification is the caller's
    reason: str  # why not, or "KKT point"
    kkt_error: float


class InteriorPoint:
    """The interior point of one problem structure (functions compiled once, then reused).

    Inequalities, rows of g and bounds on x alike, are written c_j(x) = sgn_j (value_j - b_j) >= 0
    with a slack s_j > 0 and a multiplier v_j >= 0; equalities (lbg == ubg) have free multipliers
    y; variables with lbx == ubx are fixed. One compiled call assembles the whole Newton system.
    All of it is the scaled NLP's (``problem.scaled``); :meth:`solve`, :meth:`constraints` and
    :meth:`assemble` take x in SI, and y, v, s, mu are the loop's own (scaled) quantities.
    """

    def __init__(self, problem):
        sp = getattr(problem, "scaled", problem)  # an object without a scaled NLP runs unscaled
        x, P, f, g = (sp.nlp[k] for k in ("x", "p", "f", "g"))
        nx, ng = x.shape[0], g.shape[0]
        self.scaling: NLPScaling = getattr(sp, "scaling", None) or NLPScaling.identity(nx, ng)
        self.si_lbx, self.si_ubx = np.asarray(problem.lbx, float).copy(), np.asarray(problem.ubx, float).copy()
        lbx, ubx, lbg, ubg = sp.lbx, sp.ubx, sp.lbg, sp.ubg
        self.nx, self.ng, self.n_p = nx, ng, P.numel()
        self.lbx, self.ubx = lbx.copy(), ubx.copy()
        self.fixed = lbx == ubx
        self.free = np.flatnonzero(~self.fixed)
        self.eq = np.flatnonzero(lbg == ubg)
        rows, sgn, bnd = [], [], []  # rows index the stacked values [g; x]
        for i in range(ng):
            if lbg[i] != ubg[i]:
                for b, sg in ((lbg[i], 1.0), (ubg[i], -1.0)):
                    if np.isfinite(b):
                        rows, sgn, bnd = rows + [i], sgn + [sg], bnd + [b]
        for i in self.free:
            for b, sg in ((lbx[i], 1.0), (ubx[i], -1.0)):
                if np.isfinite(b):
                    rows, sgn, bnd = rows + [ng + i], sgn + [sg], bnd + [b]
        self.rows, self.sgn, self.bnd = np.array(rows), np.array(sgn), np.array(bnd)
        n, m, mi = self.free.size, self.eq.size, self.rows.size
        self.n, self.m, self.mi = n, m, mi
        # The multipliers in CasADi's convention: lam_[g; x] = E_y y - sum_j sgn_j v_j e_rows_j.
        Ey = np.zeros((ng + nx, m))
        Ey[self.eq, np.arange(m)] = 1.0
        Ev = np.zeros((ng + nx, mi))
        Ev[self.rows, np.arange(mi)] = -self.sgn
        self._Ey, self._Ev = Ey, Ev
        y, v, sl, mu = ca.SX.sym("y", m), ca.SX.sym("v", mi), ca.SX.sym("s", mi), ca.SX.sym("mu")
        lam = ca.DM(Ey[:ng]) @ y + ca.DM(Ev[:ng]) @ v
        F = [int(i) for i in self.free]
        stacked = ca.vertcat(g, x)
        c = ca.DM(self.sgn) * (stacked[[int(r) for r in self.rows]] - ca.DM(self.bnd))
        ceq = g[[int(i) for i in self.eq]] - ca.DM(lbg[self.eq])
        Jc = ca.jacobian(c, x)[:, F]
        Je = ca.jacobian(ceq, x)[:, F]
        grad = ca.gradient(f, x)[F]
        W = ca.hessian(f + ca.dot(lam, g), x)[0][F, F]
        sig = v / sl
        K = W + Jc.T @ ca.diag(sig) @ Jc
        rhs = ca.vertcat(-grad + Jc.T @ (mu / sl - sig * (c - sl)), -ceq)
        M = ca.vertcat(ca.horzcat(K, Je.T), ca.horzcat(Je, ca.SX.zeros(m, m)))
        r_d = grad + Je.T @ y - Jc.T @ v
        # the fixed variables' bound multipliers: lam_x = -(grad f + J_g^T lam_g) there
        fixed = [int(i) for i in np.flatnonzero(self.fixed)]
        r_fixed = ca.gradient(f, x)[fixed] + ca.jacobian(g, x)[:, fixed].T @ lam
        outs = [M, rhs, K + 1e4 * Je.T @ Je, Jc, c, ceq, r_d, grad, r_fixed]
        self._sizes = [(int(e.shape[0]), int(e.shape[1])) for e in outs]
        packed = ca.vertcat(*[ca.vec(ca.densify(e)) for e in outs])
        theta = ca.sum1(ca.fabs(ceq)) + ca.sum1(ca.fabs(c - sl))
        merit = ca.vertcat(f - mu * ca.sum1(ca.log(sl)), theta)
        # (name, inputs, output, options); "uvms_ip_*" for the numpy loop, "uvms_ipl_*" inside the C loop
        self._defs = [
            ("step", [x, P, y, v, sl, mu], packed, {"cse": True}),
            ("merit", [x, P, sl, mu], merit, {"cse": True}),
            ("c", [x, P], ca.densify(c), {}),
        ]
        self._numpy_funs = None  # (step, merit, c0), compiled on the numpy loop's first use
        self._native = _NativeLoop.build(self)  # None: the numpy loop

    @property
    def native(self) -> bool:
        """Whether :meth:`solve` runs the C loop (else the numpy loop)."""
        return self._native is not None

    def _functions(self, prefix: str) -> list[ca.Function]:
        return [ca.Function(f"{prefix}_{name}", args, [out], opts) for name, args, out, opts in self._defs]

    @property
    def _step(self) -> Buffered:
        return self._numpy()[0]

    @property
    def _merit(self) -> Buffered:
        return self._numpy()[1]

    def constraints(self, x, P) -> np.ndarray:
        """The scaled NLP's inequality rows c = sgn (value - bound), >= 0 where they hold, at the SI point x."""
        return self._constraints_s(self.scaling.x_to_scaled(x), P)

    def _constraints_s(self, x_s, P) -> np.ndarray:
        return self._numpy()[2](x_s, P)

    def loop_multipliers(self, lam_x, lam_g) -> np.ndarray:
        """SI multipliers (CasADi's convention) as the loop's stacked [lam_g; lam_x] of the scaled NLP
        (its y = lam[eq], v = -sgn lam[rows])."""
        lam_x_s, lam_g_s = self.scaling.duals_to_scaled(lam_x, lam_g)
        return np.concatenate([lam_g_s, lam_x_s])

    def _numpy(self) -> tuple[Buffered, Buffered, Buffered]:
        if self._numpy_funs is None:
            self._numpy_funs = tuple(Buffered(compiled(f)) for f in self._functions("uvms_ip"))
        return self._numpy_funs

    def assemble(self, x, P, y, v, s, mu) -> list[np.ndarray]:
        """The Newton system's blocks at the SI point x and the loop's (y, v, s, mu): [M, rhs, Kaug, Jc,
        c, ceq, r_d, grad, r_fixed] (M and rhs: the whole system, Kaug = K + 1e4 Je^T Je the inertia
        test's matrix), all of the scaled NLP."""
        return self._assemble_s(self.scaling.x_to_scaled(x), P, y, v, s, mu)

    def _assemble_s(self, x, P, y, v, s, mu) -> list[np.ndarray]:
        flat = self._step(x, P, y, v, s, mu)
        out, off = [], 0
        for r, c in self._sizes:
            block = flat[off : off + r * c]
            off += r * c
            out.append(block.reshape((c, r)).T if c > 1 else block)
        return out

    # ------------------------------------------------------------------ the method
    def solve(self, x0, P, tol: float = TOL, mu_init: float = MU_INIT, max_iter: int = MAX_ITER) -> PolishResult:
        """Run from x0 (a primal start) at parameters P; see the module docstring for the verdict.

        The C loop when it is built (:attr:`native`), else the same algorithm in numpy. x0 and the
        result's point and multipliers are in SI; the loop runs on the scaled NLP."""
        x0_s = self.scaling.x_to_scaled(x0)
        if self._native is not None:
            return self._to_si(self._native.solve(x0_s, P, tol, mu_init, max_iter))
        return self._to_si(self._numpy_loop(x0_s, P, tol, mu_init, max_iter))

    def _solve_numpy(self, x0, P, tol: float = TOL, mu_init: float = MU_INIT, max_iter: int = MAX_ITER) -> PolishResult:
        """:meth:`solve` on the numpy loop (the reference the C loop is held to)."""
        return self._to_si(self._numpy_loop(self.scaling.x_to_scaled(x0), P, tol, mu_init, max_iter))

    def _to_si(self, res: PolishResult) -> PolishResult:
        """A scaled result in SI: x clipped to the SI bounds (the power-of-two scaling maps them exactly)."""
        sc = self.scaling
        res.x = np.clip(sc.x_to_si(res.x), self.si_lbx, self.si_ubx)
        res.lam_x, res.lam_g = sc.duals_to_si(res.lam_x, res.lam_g)
        return res

    def _numpy_loop(self, x0, P, tol: float, mu_init: float, max_iter: int) -> PolishResult:
        """The loop in numpy around the compiled functions on the scaled NLP (``_ip_loop.c`` mirrors it)."""
        Fr, n, m = self.free, self.n, self.m
        x = self._pushed_start(x0)
        mu = mu_init
        y = np.zeros(m)
        c = self._constraints_s(x, P).copy()
        s = np.maximum(c, BOUND_PUSH * np.maximum(1.0, np.abs(self.bnd)))
        v = mu / s
        err, theta_max = np.inf, None
        for it in range(max_iter + 1):
            M, rhs, Kaug, Jc, c, ceq, r_d, grad, r_fixed = self._assemble_s(x, P, y, v, s, mu)
            if not np.all(np.isfinite(M)):
                return self._result(x, y, v, it, False, REASONS[REASON_NON_FINITE], np.inf)
            s_d = max(100.0, (np.abs(y).sum() + v.sum()) / (m + v.size)) / 100.0
            e_d = np.abs(r_d).max() / s_d
            primal = max(np.abs(ceq).max(initial=0.0), np.abs(c - s).max())
            sv = s * v
            err = max(e_d, primal, sv.max() / s_d)
            if err <= tol:
                return self._result(x, y, v, it, True, REASONS[REASON_KKT], err, r_fixed)
            if it == max_iter:
                break
            while mu > tol / 10 and max(e_d, primal, np.abs(sv - mu).max() / s_d) <= 10 * mu:
                mu = max(tol / 10, min(0.2 * mu, mu**1.5))  # IPOPT's monotone barrier update
                M, rhs, Kaug, Jc, c, ceq, r_d, grad, r_fixed = self._assemble_s(x, P, y, v, s, mu)
            sol = _newton_solve(M, rhs, Kaug, n, m)
            if sol is None:
                return self._result(x, y, v, it, False, REASONS[REASON_SINGULAR], err)
            dx_f, y_new = sol[:n], sol[n:]
            ds = Jc @ dx_f + (c - s)
            dv = mu / s - v - (v / s) * ds
            tau = max(0.99, 1.0 - mu)
            a_p, a_d = _max_step(s, ds, tau), _max_step(v, dv, tau)
            dx = np.zeros(self.nx)
            dx[Fr] = dx_f
            phi0, theta0 = self._merit(x, P, s, mu)
            if theta_max is None:
                theta_max = 1e4 * max(1.0, theta0)
            dphi = float(grad @ dx_f - mu * np.sum(ds / s))  # directional derivative of the barrier objective
            alpha = self._backtrack(x, P, s, mu, dx, ds, a_p, (phi0, theta0, dphi, theta_max))
            x = x + alpha * dx
            s = s + alpha * ds
            y = y + alpha * (y_new - y)
            v = v + a_d * dv
            v = np.clip(v, mu / (1e10 * s), 1e10 * mu / s)  # IPOPT's kappa_Sigma safeguard
        return self._result(x, y, v, max_iter, False, _reason(REASON_MAX_ITER, max_iter), err)

    def _pushed_start(self, x0) -> np.ndarray:
        """x0 clipped to its bounds, fixed variables at their value, free ones pushed off their bounds
        (IPOPT's bound_push)."""
        Fr = self.free
        x = np.clip(np.asarray(x0, float), self.lbx, self.ubx)
        x[self.fixed] = self.lbx[self.fixed]
        lo, hi = self.lbx[Fr], self.ubx[Fr]
        width = np.where(np.isfinite(hi - lo), hi - lo, np.inf)
        for b, sg in ((lo, 1.0), (hi, -1.0)):
            fin = np.isfinite(b)
            push = np.minimum(BOUND_PUSH * np.maximum(1.0, np.abs(np.where(fin, b, 0.0))), 0.25 * width)
            lim = np.where(fin, b + sg * push, -sg * np.inf)
            x[Fr] = np.maximum(x[Fr], lim) if sg > 0 else np.minimum(x[Fr], lim)
        return x

    def _backtrack(self, x, P, s, mu, dx, ds, alpha: float, merit: tuple) -> float:
        """The step length: halved from ``alpha`` (at most 10 times) until the filter's acceptance test
        against the current point passes. ``merit``: (phi0, theta0, dphi, theta_max) at the current point."""
        phi0, theta0, dphi, theta_max = merit
        for _ in range(10):
            phi, theta = self._merit(x + alpha * dx, P, s + alpha * ds, mu)
            if theta <= theta_max:
                if dphi < 0 and alpha * (-dphi) ** 2.3 > theta0**1.1:  # switching: Armijo on phi
                    if phi <= phi0 + 1e-4 * alpha * dphi:
                        break
                elif theta <= (1 - 1e-5) * theta0 or phi <= phi0 - 1e-5 * theta0:
                    break
            alpha *= 0.5
        return alpha

    def _result(self, x, y, v, it, ok, reason, err, r_fixed=None) -> PolishResult:
        # bounds hold exactly (as IPOPT's with bound_relax_factor 0): the slack's last ~1e-10 is clipped
        x = np.clip(x, self.lbx, self.ubx)
        lam = self._Ey @ y + self._Ev @ v
        if r_fixed is not None:
            lam[self.ng + np.flatnonzero(self.fixed)] = -r_fixed
        return PolishResult(x, lam[self.ng :], lam[: self.ng], int(it), bool(ok), reason, float(err))


def _pos_def(K: np.ndarray) -> bool:
    """Whether the symmetric K is positive definite (Cholesky on its unit-diagonal scaling)."""
    d = np.diag(K)
    if np.any(d <= 0):
        return False
    r = 1.0 / np.sqrt(d)
    try:
        np.linalg.cholesky(K * r[:, None] * r[None, :])
    except np.linalg.LinAlgError:
        return False
    return True


def _newton_solve(M: np.ndarray, rhs: np.ndarray, Kaug: np.ndarray, n: int, m: int) -> np.ndarray | None:
    """The Newton step M^-1 rhs after the inertia correction, or None if M stays singular (M is modified).

    Inertia: K must be positive definite on the null space of the equalities' Jacobian (sufficient
    test: K + 1e4 Je^T Je positive definite); else IPOPT's d I convexification. A singular M gets
    IPOPT's delta_c on the equality block (rank-deficient equalities) and one more try.
    """
    if not _pos_def(Kaug):
        eye = np.eye(n)
        delta = 1e-4  # IPOPT's first Hessian perturbation, then x10 until the inertia is right
        while delta < 1e8 and not _pos_def(Kaug + delta * eye):
            delta *= 10.0
        M[:n, :n] += delta * eye
    try:
        return np.linalg.solve(M, rhs)
    except np.linalg.LinAlgError:
        M[n:, n:] -= 1e-8 * np.eye(m)
        try:
            return np.linalg.solve(M, rhs)
        except np.linalg.LinAlgError:
            return None


def _max_step(z: np.ndarray, dz: np.ndarray, tau: float) -> float:
    """The largest alpha in (0, 1] with z + alpha dz >= (1 - tau) z (fraction to the boundary)."""
    neg = dz < 0
    if not np.any(neg):
        return 1.0
    return float(min(1.0, np.min(-tau * z[neg] / dz[neg])))


class _NativeLoop:
    """:meth:`InteriorPoint.solve` as one call of ``_ip_loop.c``, compiled together with the CasADi C
    of the problem's step, merit and constraint functions; every buffer is allocated here, once."""

    def __init__(self, lib: ctypes.CDLL, ip: InteriorPoint):
        self.lib, self.nx, self.ng = lib, ip.nx, ip.ng
        ints = [ip.nx, ip.ng, ip.n, ip.m, ip.mi, int(ip.fixed.sum())]
        ints += [*ip.free, *np.flatnonzero(ip.fixed), *ip.eq, *ip.rows]
        self.dims = np.array(ints, dtype=np.int64)
        self.data = np.concatenate([ip.lbx, ip.ubx, ip.bnd, ip.sgn]).astype(float)
        nw, niw = ctypes.c_longlong(), ctypes.c_longlong()
        lib.uvms_ipl_work.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        lib.uvms_ipl_work(self.dims.ctypes.data, ctypes.byref(nw), ctypes.byref(niw))
        self.w, self.iw = np.zeros(nw.value), np.zeros(niw.value, dtype=np.int64)
        self.x0, self.P = np.zeros(ip.nx), np.zeros(ip.n_p)
        self.out = np.zeros(2 * ip.nx + ip.ng + 2)  # x, lam_x, lam_g, kkt_error, iterations
        fn = lib.uvms_ipl_solve
        fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_double, ctypes.c_double, ctypes.c_longlong, ctypes.c_double]
        fn.argtypes += [ctypes.c_void_p] * 3
        fn.restype = ctypes.c_int
        self._fn = fn
        self._ptr = [a.ctypes.data for a in (self.dims, self.data, self.x0, self.P, self.out, self.w, self.iw)]

    @classmethod
    def build(cls, ip: InteriorPoint) -> _NativeLoop | None:
        """The compiled loop of ``ip``'s problem (from the checked cache), or None (no compiler,
        ``UVMS_GYM_CODEGEN=0``, or it failed to build or load: then one warning)."""
        funs = ip._functions("uvms_ipl")

        def write(tmp: str) -> Path:
            cg = ca.CodeGenerator("uvms_ip_loop.c", {"with_header": False})
            for f in funs:
                cg.add(f)
            cg.generate(tmp + os.sep)
            path = Path(tmp) / "uvms_ip_loop.c"
            with open(path, "a", encoding="utf-8") as out:
                out.write("\n" + LOOP_SOURCE.read_text(encoding="utf-8"))
            return path

        def load(path: str) -> ctypes.CDLL:
            lib = ctypes.CDLL(path)
            lib.uvms_ipl_solve, lib.uvms_ipl_work  # noqa: B018 (AttributeError if either is missing)
            return lib

        lib = compiled_library("uvms_ip_loop", write, load, fallback="the numpy loop")
        return None if lib is None else cls(lib, ip)

    def solve(self, x0, P, tol: float, mu_init: float, max_iter: int) -> PolishResult:
        self.x0[:] = x0
        self.P[:] = np.asarray(P, dtype=float).ravel()
        d, dat, x, p, out, w, iw = self._ptr
        code = self._fn(d, dat, x, p, tol, mu_init, int(max_iter), BOUND_PUSH, out, w, iw)
        o, nx, ng = self.out, self.nx, self.ng
        lam_x, lam_g = o[nx : 2 * nx].copy(), o[2 * nx : 2 * nx + ng].copy()
        return PolishResult(
            o[:nx].copy(), lam_x, lam_g, int(o[-1]), code == REASON_KKT, _reason(code, max_iter), float(o[-2])
        )


_INSTANCES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def interior_point(problem) -> InteriorPoint:
    """The problem's interior point, built (and its functions compiled) on first use."""
    ip = _INSTANCES.get(problem)
    if ip is None:
        ip = _INSTANCES[problem] = InteriorPoint(problem)
    return ip
