"""The hovering NLP's KKT functions and its active set (thesis sec. 3.4.1, eq. 3.40).

Two things a sensitivity analysis needs before any formula: the derivatives at a point, and which
constraints are held there.

- :func:`kkt_functions`: every derivative of eqs. 3.42-3.49 (objective and constraint values,
  gradients, Jacobians and Hessians of the Lagrangian in x and in the parameters P) as one
  compiled CasADi function per problem, plus the cheaper primal-only function and the KKT
  residual the tracker's corrector evaluates. Built on first use and kept, in this module, for
  as long as the problem lives (nothing is written onto the problem).
- :func:`active_set`: the active set J of a KKT point from its multipliers, with weakly active
  rows and inconsistent multipliers named; :func:`estimate_multipliers` for a primal point
  without multipliers.

CasADi's sign convention holds throughout: grad f + J_g^T lam_g + lam_x = 0, a positive
multiplier pushes on an upper bound and a negative one on a lower bound.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..codegen import Buffered, compiled
from ._chord import chord_library

__all__ = [
    "TOL_ACTIVE",
    "TOL_MULT",
    "TOL_COMPLEMENTARITY",
    "KKTFunctions",
    "kkt_functions",
    "ActiveSet",
    "active_set",
    "active_rows",
    "mult_tol",
    "active_jacobian",
    "estimate_multipliers",
    "constraint_name",
]

TOL_ACTIVE = 1e-6  # a constraint within this (relative to 1 + |bound|) of a bound is at it
TOL_MULT = 1e-6  # a multiplier above this (relative to max(1, |grad f|)) is nonzero
TOL_COMPLEMENTARITY = 1e-7  # |multiplier| * slack below this is an interior-point residue, not a push


# ---------------------------------------------------------------------------------------- CasADi
class KKTFunctions:
    """Compiled once per problem: one call returns every matrix of eqs. 3.79-3.81 at (x, P, lam_g).

    Outputs are packed into one dense vector, evaluated in place on numpy buffers, so that a
    tracker step does no symbolic work and no CasADi-to-numpy conversion (not thread-safe).
    Holds no reference to the problem it was built from.
    """

    _NAMES = ("f", "g", "grad_f", "grad_f_p", "jac_g", "jac_g_p", "hess", "hess_p")

    def __init__(self, problem):
        x, P = problem.nlp["x"], problem.nlp["p"]
        f, g = problem.nlp["f"], problem.nlp["g"]
        lam_g = ca.SX.sym("lam_g", g.shape[0])
        grad_lag = ca.gradient(f + ca.dot(lam_g, g), x)  # Lagrangian without the (linear) bound terms
        exprs = [
            f,
            g,
            ca.gradient(f, x),  # F_x (eq. 3.42)
            ca.gradient(f, P),  # F_p (eq. 3.43)
            ca.jacobian(g, x),  # H_x, G_x (eqs. 3.46, 3.48)
            ca.jacobian(g, P),  # H_p, G_p (eqs. 3.47, 3.49)
            ca.jacobian(grad_lag, x),  # F_xx (eq. 3.44)
            ca.jacobian(grad_lag, P),  # F_xp (eq. 3.45)
        ]
        self.shapes = [e.shape for e in exprs]
        packed = ca.vertcat(*[ca.vec(ca.densify(e)) for e in exprs])
        self.kkt = ca.Function("uvms_kkt", [x, P, lam_g], [packed], ["x", "p", "lam_g"], ["kkt"], {"cse": True})
        self._kkt = Buffered(compiled(self.kkt))
        # Constraint values and objective gradient alone (no Hessian) for identifying the active set.
        self.primal = ca.Function("uvms_kkt_primal", [x, P], [ca.densify(ca.vertcat(g, ca.gradient(f, x)))])
        self._primal = Buffered(self.primal)
        # [grad L; g; x] with all multipliers as one input lam = [lam_g; lam_x] (far cheaper than the
        # Hessian): the residual of the tracker's corrector, evaluated at every tracked step.
        lam = ca.SX.sym("lam", g.shape[0] + x.shape[0])
        lag = f + ca.dot(lam[: g.shape[0]], g) + ca.dot(lam[g.shape[0] :], x)
        self.residual_fun = ca.Function(
            "uvms_kkt_residual", [x, P, lam], [ca.densify(ca.vertcat(ca.gradient(lag, x), g, x))], {"cse": True}
        )
        # One library holds the compiled residual and the C corrector loop (planning/_chord.py).
        self.chord = chord_library(self.residual_fun)
        self.residual = Buffered(self.chord.residual() if self.chord else compiled(self.residual_fun))
        self.ng = g.shape[0]

    def __call__(self, x, P, lam_g) -> dict[str, np.ndarray]:
        flat = self._kkt(x, P, lam_g)
        res, offset = {}, 0
        for name, (r, c) in zip(self._NAMES, self.shapes, strict=True):
            block = flat[offset : offset + r * c]
            offset += r * c
            res[name] = block.reshape((c, r)).T if c > 1 else block  # CasADi is column-major
        res["f"] = float(res["f"][0])
        return res

    def g_and_grad(self, x, P) -> tuple[np.ndarray, np.ndarray]:
        flat = self._primal(x, P)
        return flat[: self.ng], flat[self.ng :]


# Each problem's functions, for as long as the problem lives. The functions hold no reference to
# their problem, so an entry goes when its problem does.
_FUNCTIONS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def kkt_functions(problem) -> KKTFunctions:
    """The problem's compiled KKT functions, built on first use and then reused (one per problem)."""
    fn = _FUNCTIONS.get(problem)
    if fn is None:
        fn = _FUNCTIONS[problem] = KKTFunctions(problem)
    return fn


# ---------------------------------------------------------------------------------------- active set
def constraint_name(problem, kind: str, i: int) -> str:
    """A readable name of constraint row ``i`` of ``g`` (kind "g") or of the bounds on x (kind "x")."""
    table = problem.blocks if kind == "g" else problem.idx
    for name, sl in table.items():
        if sl.start <= i < sl.stop:
            return f"{name}[{i - sl.start}]"
    return f"{kind}[{i}]"


def active_jacobian(jac_g: np.ndarray, g_rows, x_rows) -> np.ndarray:
    """The Jacobian of the active rows: rows ``g_rows`` of ``jac_g``, then unit rows for the bounds on x."""
    return np.vstack([jac_g[g_rows], np.eye(jac_g.shape[1])[x_rows]])


@dataclass(frozen=True)
class ActiveSet:
    """The constraints held at a bound (the set J of thesis eq. 3.40 plus all equalities).

    ``g_rows``/``x_rows`` index g and x; ``*_values`` are the bounds they are held at;
    ``*_inequality`` marks inequality rows (False: an equality or a fixed variable), whose
    multipliers must keep their sign while tracking. ``weak`` lists constraints at a bound with
    a ~zero multiplier (degenerate, left out of J); ``inconsistent`` lists nonzero multipliers on
    constraints away from their bound or pushing the wrong way (not a KKT point).
    """

    g_rows: np.ndarray
    g_values: np.ndarray
    g_inequality: np.ndarray
    x_rows: np.ndarray
    x_values: np.ndarray
    x_inequality: np.ndarray
    weak: tuple[str, ...] = ()
    inconsistent: tuple[str, ...] = ()

    @property
    def size(self) -> int:
        return int(self.g_rows.size + self.x_rows.size)

    def multipliers(self, lam_x: np.ndarray, lam_g: np.ndarray) -> np.ndarray:
        """The active multipliers mu = [lam_g[g_rows]; lam_x[x_rows]]."""
        return np.concatenate([lam_g[self.g_rows], lam_x[self.x_rows]])

    def inequality_mask(self) -> np.ndarray:
        return np.concatenate([self.g_inequality, self.x_inequality])

    def full_multipliers(self, mu: np.ndarray, nx: int, ng: int) -> tuple[np.ndarray, np.ndarray]:
        """(lam_x, lam_g) with ``mu`` on the active rows and zeros elsewhere."""
        lam_g, lam_x = np.zeros(ng), np.zeros(nx)
        k = self.g_rows.size
        lam_g[self.g_rows], lam_x[self.x_rows] = mu[:k], mu[k:]
        return lam_x, lam_g

    def jacobian(self, jac_g: np.ndarray) -> np.ndarray:
        """A, the Jacobian of the active rows (m, nx), given the Jacobian of all of g."""
        return active_jacobian(jac_g, self.g_rows, self.x_rows)

    def names(self, problem) -> list[str]:
        return [f"g:{constraint_name(problem, 'g', i)}" for i in self.g_rows] + [
            f"x:{constraint_name(problem, 'x', i)}" for i in self.x_rows
        ]


def active_rows(values, lo, hi, mult, tol_active: float, tol_mult: float) -> tuple[np.ndarray, ...]:
    """Split rows of one kind (g or x) into the active set, weakly active rows and KKT failures.

    Active: equalities, and inequalities whose multiplier pushes on the bound they sit at. A
    multiplier on a row away from its bound is an interior-point residue (inactive) when
    |multiplier| * slack is below TOL_COMPLEMENTARITY, and a KKT failure otherwise. Weak: at a
    bound with a ~zero multiplier. Returns (rows, held values, sign, weak rows, bad rows); sign is
    0 for an equality and +1/-1 for an inequality held at its upper/lower bound.
    """
    values, mult = np.asarray(values, float), np.asarray(mult, float)
    eq = lo == hi
    pushed = np.where(mult > 0, hi, lo)
    finite = np.isfinite(pushed)
    slack = np.where(finite, np.abs(values - np.where(finite, pushed, 0.0)), np.inf)
    near = finite & (slack <= tol_active * (1 + np.abs(np.where(finite, pushed, 0.0))))
    big = np.abs(mult) > tol_mult
    active = ~eq & big & near
    residue = ~eq & big & ~near & (np.abs(mult) * np.where(finite, slack, 0.0) <= TOL_COMPLEMENTARITY) & finite
    bad = ~eq & big & ~near & ~residue
    at_bound = (np.isfinite(lo) & (np.abs(values - lo) <= tol_active * (1 + np.abs(lo)))) | (
        np.isfinite(hi) & (np.abs(values - hi) <= tol_active * (1 + np.abs(hi)))
    )
    weak = ~eq & ~active & ~bad & at_bound
    rows = np.flatnonzero(eq | active)
    held = np.where(eq, lo, pushed)[rows]
    sign = np.where(eq, 0.0, np.sign(mult))[rows]
    return rows, held, sign, np.flatnonzero(weak), np.flatnonzero(bad)


def mult_tol(grad_f: np.ndarray, tol_mult: float) -> float:
    """The nonzero-multiplier threshold at a point: ``tol_mult`` relative to max(1, |grad f|)."""
    return tol_mult * max(1.0, float(np.max(np.abs(grad_f), initial=0.0)))


def active_set(
    problem, x, lam_x, lam_g, g, grad_f=None, tol_active: float = TOL_ACTIVE, tol_mult: float = TOL_MULT
) -> ActiveSet:
    """Identify J: equalities, and inequalities/bounds with nonzero multipliers (thesis eq. 3.40)."""
    tm = tol_mult if grad_f is None else mult_tol(grad_f, tol_mult)
    weak, bad, parts = [], [], []
    for kind, values, lo, hi, mult in (
        ("g", np.asarray(g, float), problem.lbg, problem.ubg, np.asarray(lam_g, float)),
        ("x", np.asarray(x, float), problem.lbx, problem.ubx, np.asarray(lam_x, float)),
    ):
        rows, held, sign, w_rows, b_rows = active_rows(values, lo, hi, mult, tol_active, tm)
        parts.append((rows, held, sign != 0))
        weak += [f"{kind}:{constraint_name(problem, kind, i)} (multiplier {mult[i]:.3g})" for i in w_rows]
        bad += [
            f"{kind}:{constraint_name(problem, kind, i)} (multiplier {mult[i]:.3g}, value {values[i]:.6g})"
            for i in b_rows
        ]
    (gr, gv, gi), (xr, xv, xi) = parts
    return ActiveSet(gr, gv, gi, xr, xv, xi, tuple(weak), tuple(bad))


def estimate_multipliers(problem, x, P, tol_active: float = TOL_ACTIVE) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares multipliers at a primal point (for solvers that return none, e.g. SLSQP).

    The active set is taken from the primal values alone; mu solves A^T mu = -grad f.
    """
    fn = kkt_functions(problem)
    g, grad_f = fn.g_and_grad(x, P)
    jac_g = np.asarray(ca.densify(problem.jac_g_fun(x, P)))
    rows_g, rows_x = [], []
    for vals, lo, hi, rows in ((g, problem.lbg, problem.ubg, rows_g), (x, problem.lbx, problem.ubx, rows_x)):
        for i in range(len(vals)):
            near = [abs(vals[i] - b) <= tol_active * (1 + abs(b)) for b in (lo[i], hi[i]) if np.isfinite(b)]
            if any(near):
                rows.append(i)
    A = active_jacobian(jac_g, rows_g, rows_x)
    mu = np.linalg.lstsq(A.T, -grad_f, rcond=None)[0]
    lam_g, lam_x = np.zeros(problem.ng), np.zeros(problem.nx)
    lam_g[rows_g], lam_x[rows_x] = mu[: len(rows_g)], mu[len(rows_g) :]
    return lam_x, lam_g
