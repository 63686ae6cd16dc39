"""First-order KKT sensitivities of the hovering NLP (thesis sec. 3.4.1, eqs. 3.79-3.82).

At a KKT point (x*, multipliers) of ``min f(x, P) s.t. lbg <= g(x, P) <= ubg, lbx <= x <= ubx``
with active set J, differentiating stationarity and the active constraints gives

    U [dx; dmu] = -V dp,   U = [[H, A^T], [A, 0]],   V = [[H_xp], [A_p]]

with H the Hessian of the Lagrangian L = f + lam_g^T g in x, H_xp its derivative in P, and A, A_p
the Jacobians of the active rows (simple bounds are unit rows). CasADi's sign convention holds
throughout: grad f + J_g^T lam_g + lam_x = 0, a positive multiplier pushes on an upper bound and
a negative one on a lower bound. The l1 objective is linear in lam, so many optima are vertices
(as many active constraints as variables, the thesis's "case 1", eq. 3.58): then dx/dp comes from
the active constraints alone and H only enters the multiplier sensitivities (eq. 3.59).

Degenerate points (weakly active constraints, LICQ failure, a singular reduced Hessian or an
ill-conditioned U) are detected and reported by :func:`kkt_sensitivities`, never silently used:
the thesis's formulas assume a regular non-degenerate point (sec. 3.4.1, footnote 6). The
tracker's :func:`linearize` goes on where it safely can (an independent subset of the active
rows, flat directions pinned) and says what it left out; its steps are verified independently.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..codegen import compiled
from ..models._checks import check_vector
from ._chord import chord_library

__all__ = [
    "ActiveSet",
    "Sensitivity",
    "Prediction",
    "kkt_functions",
    "active_set",
    "kkt_sensitivities",
    "linearize",
    "Linearization",
    "sensitivities",
    "predict",
    "newton_correct",
    "estimate_multipliers",
    "constraint_name",
]

TOL_ACTIVE = 1e-6  # a constraint within this (relative to 1 + |bound|) of a bound is at it
TOL_MULT = 1e-6  # a multiplier above this (relative to max(1, |grad f|)) is nonzero
TOL_COMPLEMENTARITY = 1e-7  # |multiplier| * slack below this is an interior-point residue, not a push
COND_MAX = 1e12  # condition number of the equilibrated U beyond which it counts as singular
RANK_TOL = 1e-9  # smallest singular value of the row-normalised active Jacobian (LICQ)


# ---------------------------------------------------------------------------------------- CasADi
class _Buffered:
    """A CasADi Function evaluated in place on numpy buffers (no DM conversion per call)."""

    def __init__(self, fun: ca.Function):
        self.fun = fun
        self.args = [np.zeros(fun.numel_in(i)) for i in range(fun.n_in())]
        self.out = np.zeros(fun.numel_out(0))
        self._buf, self._eval = fun.buffer()
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        self._buf.set_res(0, memoryview(self.out))

    def __call__(self, *args) -> np.ndarray:
        for buf, a in zip(self.args, args, strict=True):
            buf[:] = np.asarray(a, dtype=float).ravel()
        self._eval()
        return self.out.copy()

    def evaluate(self) -> None:
        """Evaluate on whatever ``args`` hold now; the result is in ``out`` (overwritten next time)."""
        self._eval()


class _KKTFunctions:
    """Compiled once per problem: one call returns every matrix of eqs. 3.79-3.81 at (x, P, lam_g).

    Outputs are packed into one dense vector, evaluated in place on numpy buffers, so that a
    tracker step does no symbolic work and no CasADi-to-numpy conversion (not thread-safe).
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
        self._kkt = _Buffered(compiled(self.kkt))
        # Constraint values and objective gradient alone (no Hessian) for identifying the active set.
        self.primal = ca.Function("uvms_kkt_primal", [x, P], [ca.densify(ca.vertcat(g, ca.gradient(f, x)))])
        self._primal = _Buffered(self.primal)
        # [grad L; g; x] with all multipliers as one input lam = [lam_g; lam_x] (~1/10 of the Hessian's
        # cost): the residual of the tracker's corrector, evaluated at every tracked step.
        lam = ca.SX.sym("lam", g.shape[0] + x.shape[0])
        lag = f + ca.dot(lam[: g.shape[0]], g) + ca.dot(lam[g.shape[0] :], x)
        self.residual_fun = ca.Function(
            "uvms_kkt_residual", [x, P, lam], [ca.densify(ca.vertcat(ca.gradient(lag, x), g, x))], {"cse": True}
        )
        # One library holds the compiled residual and the C corrector loop (planning/_chord.py).
        self.chord = chord_library(self.residual_fun)
        self.residual = _Buffered(self.chord.residual() if self.chord else compiled(self.residual_fun))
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


def kkt_functions(problem) -> _KKTFunctions:
    """The problem's compiled KKT functions, built on first use and cached on the problem."""
    cache = getattr(problem, "_sensitivity_cache", None)
    if cache is None:
        cache = {}
        problem._sensitivity_cache = cache
    if "kkt" not in cache:
        cache["kkt"] = _KKTFunctions(problem)
    return cache["kkt"]


# ---------------------------------------------------------------------------------------- active set
def constraint_name(problem, kind: str, i: int) -> str:
    """A readable name of constraint row ``i`` of ``g`` (kind "g") or of the bounds on x (kind "x")."""
    table = problem.blocks if kind == "g" else problem.idx
    for name, sl in table.items():
        if sl.start <= i < sl.stop:
            return f"{name}[{i - sl.start}]"
    return f"{kind}[{i}]"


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

    def names(self, problem) -> list[str]:
        return [f"g:{constraint_name(problem, 'g', i)}" for i in self.g_rows] + [
            f"x:{constraint_name(problem, 'x', i)}" for i in self.x_rows
        ]


def _active_rows(values, lo, hi, mult, tol_active: float, tol_mult: float):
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


def _mult_tol(grad_f: np.ndarray, tol_mult: float) -> float:
    return tol_mult * max(1.0, float(np.max(np.abs(grad_f), initial=0.0)))


def active_set(
    problem, x, lam_x, lam_g, g, grad_f=None, tol_active: float = TOL_ACTIVE, tol_mult: float = TOL_MULT
) -> ActiveSet:
    """Identify J: equalities, and inequalities/bounds with nonzero multipliers (thesis eq. 3.40)."""
    tm = tol_mult if grad_f is None else _mult_tol(grad_f, tol_mult)
    weak, bad, parts = [], [], []
    for kind, values, lo, hi, mult in (
        ("g", np.asarray(g, float), problem.lbg, problem.ubg, np.asarray(lam_g, float)),
        ("x", np.asarray(x, float), problem.lbx, problem.ubx, np.asarray(lam_x, float)),
    ):
        rows, held, sign, w_rows, b_rows = _active_rows(values, lo, hi, mult, tol_active, tm)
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
    k = {"g": g, "grad_f": grad_f, "jac_g": np.asarray(ca.densify(problem.jac_g_fun(x, P)))}
    rows_g, rows_x = [], []
    for vals, lo, hi, rows in ((k["g"], problem.lbg, problem.ubg, rows_g), (x, problem.lbx, problem.ubx, rows_x)):
        for i in range(len(vals)):
            near = [abs(vals[i] - b) <= tol_active * (1 + abs(b)) for b in (lo[i], hi[i]) if np.isfinite(b)]
            if any(near):
                rows.append(i)
    A = np.vstack([k["jac_g"][rows_g], np.eye(problem.nx)[rows_x]])
    mu = np.linalg.lstsq(A.T, -k["grad_f"], rcond=None)[0]
    lam_g, lam_x = np.zeros(problem.ng), np.zeros(problem.nx)
    lam_g[rows_g], lam_x[rows_x] = mu[: len(rows_g)], mu[len(rows_g) :]
    return lam_x, lam_g


# ---------------------------------------------------------------------------------------- sensitivities
@dataclass
class Prediction:
    """A first-order (or corrected) estimate of the optimum at new parameters P."""

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    P: np.ndarray


@dataclass
class Sensitivity:
    """Sensitivities of an optimum w.r.t. all 14 parameters (thesis eq. 3.82: S = U^-1 V).

    ``dx_dp`` (nx, 14), ``dlam_x_dp`` (nx, 14), ``dlam_g_dp`` (ng, 14): columns 0-5 are the pose,
    6-7 the objective weights, 8-13 the wrench axes. ``df_dp`` (14,) is the NLP objective's
    (eq. 3.37: F_x dx/dp + F_p). ``degenerate`` with ``reasons`` says why they must not be trusted.
    """

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    P: np.ndarray
    active: ActiveSet
    dx_dp: np.ndarray
    dlam_x_dp: np.ndarray
    dlam_g_dp: np.ndarray
    df_dp: np.ndarray
    degenerate: bool
    reasons: tuple[str, ...]
    condition: float  # of the equilibrated U
    licq_sigma: float  # smallest singular value of the row-normalised active Jacobian
    reduced_hessian_min_eig: float | None  # None when the active constraints fix x (vertex)
    stationarity: float  # max |grad f + J_g^T lam_g + lam_x| at the point
    constraint_residual: float  # max violation of the active rows and of all CasADi bounds
    g: np.ndarray | None = field(repr=False, default=None)  # constraint values at the point

    @property
    def dx_dpose(self) -> np.ndarray:
        return self.dx_dp[:, :6]

    def predict(self, P_new=None, dp=None) -> Prediction:
        """x(P + dp) = x* + dx/dp dp and the multipliers likewise (inactive ones stay 0)."""
        return predict(self, P_new=P_new, dp=dp)


def _equilibrate(M: np.ndarray, iters: int = 4) -> np.ndarray:
    """Symmetric Ruiz scaling d so that diag(d) M diag(d) has rows of max-norm ~1."""
    absM, d = np.abs(M), np.ones(M.shape[0])
    for _ in range(iters):
        r = (absM * d).max(axis=1) * d  # row max-norms of the scaled matrix
        d /= np.sqrt(np.where(r > 0, r, 1.0))
    return d


def _residuals(problem, k, x, lam_x, lam_g, active) -> tuple[float, float]:
    stat = k["grad_f"] + k["jac_g"].T @ lam_g + lam_x
    g = k["g"]
    viol = [
        np.max(np.abs(g[active.g_rows] - active.g_values), initial=0.0),
        np.max(np.abs(x[active.x_rows] - active.x_values), initial=0.0),
        np.max(np.maximum(0, np.maximum(problem.lbg - g, g - problem.ubg)), initial=0.0),
        np.max(np.maximum(0, np.maximum(problem.lbx - x, x - problem.ubx)), initial=0.0),
    ]
    return float(np.max(np.abs(stat))), float(max(viol))


def _kkt_matrix(k, active, nx) -> tuple[np.ndarray, np.ndarray]:
    """The active Jacobian A (m, nx) and U = [[H, A^T], [A, 0]] (eq. 3.80 without the dz row)."""
    A = np.vstack([k["jac_g"][active.g_rows], np.eye(nx)[active.x_rows]])
    m = A.shape[0]
    U = np.zeros((nx + m, nx + m))
    U[:nx, :nx] = k["hess"]
    U[:nx, nx:] = A.T
    U[nx:, :nx] = A
    return A, U


def kkt_sensitivities(
    problem,
    x,
    lam_x,
    lam_g,
    P,
    tol_active: float = TOL_ACTIVE,
    tol_mult: float = TOL_MULT,
    cond_max: float = COND_MAX,
    active: ActiveSet | None = None,
) -> Sensitivity:
    """Sensitivities at a KKT point (x, lam_x, lam_g) of the problem with parameters P.

    Args:
        problem: a :class:`~uvms_gym.optim.HoverProblem` (anything with ``nlp``, bounds, ``blocks``, ``idx``).
        x, lam_x, lam_g: primal point and CasADi multipliers (e.g. ``Solution.x``, ``.lam_x``, ``.lam_g``).
        P: the parameter vector (``problem.parameters(pose, w=...)``).
        tol_active, tol_mult: activity and nonzero-multiplier tolerances.
        cond_max: condition number of the equilibrated U beyond which it counts as singular.
        active: a given active set (else identified from the point).
    """
    nx, ng = problem.nx, problem.ng
    x, P = check_vector(x, nx, "x").copy(), check_vector(P, 14, "P").copy()
    lam_x, lam_g = check_vector(lam_x, nx, "lam_x").copy(), check_vector(lam_g, ng, "lam_g").copy()
    fn = kkt_functions(problem)
    k = fn(x, P, lam_g)
    if active is None:
        active = active_set(problem, x, lam_x, lam_g, k["g"], k["grad_f"], tol_active, tol_mult)
    # Multipliers of constraints outside J are zero by definition (IPOPT leaves ~1e-10 there);
    # the Hessian is linear in lam_g, so it is re-evaluated only if that changes anything.
    mu = active.multipliers(lam_x, lam_g)
    clean_x, clean_g = active.full_multipliers(mu, nx, ng)
    if np.any(clean_g != lam_g):
        k = fn(x, P, clean_g)
    lam_x, lam_g = clean_x, clean_g
    stationarity, cres = _residuals(problem, k, x, lam_x, lam_g, active)

    reasons: list[str] = []
    if active.inconsistent:
        reasons.append("not a KKT point: " + "; ".join(active.inconsistent))
    if active.weak:
        reasons.append("weakly active (zero multiplier): " + "; ".join(active.weak))
    A, U = _kkt_matrix(k, active, nx)
    m = A.shape[0]
    # LICQ: the active constraint gradients must be linearly independent.
    licq_sigma = 0.0
    if m:
        An = A / np.maximum(np.linalg.norm(A, axis=1, keepdims=True), 1e-300)
        sv = np.linalg.svd(An, compute_uv=False)
        licq_sigma = float(sv[-1]) if m <= nx else 0.0
    if m > nx:
        reasons.append(f"LICQ fails: {m} active constraints for {nx} variables")
    elif m and licq_sigma < RANK_TOL:
        reasons.append(f"LICQ fails: active constraint gradients dependent (sigma_min = {licq_sigma:.2e})")
    # Second-order sufficiency on the null space of A.
    red_min = None
    if m < nx:
        if m:
            _, s, Vt = np.linalg.svd(A)
            rank = int(np.sum(s > RANK_TOL * max(1.0, s[0])))
            Z = Vt[rank:].T
        else:
            rank, Z = 0, np.eye(nx)
        Hr = Z.T @ k["hess"] @ Z
        red_min = float(np.linalg.eigvalsh(0.5 * (Hr + Hr.T))[0])
        scale = max(1.0, float(np.max(np.abs(k["hess"]))))
        if red_min <= 1e-8 * scale:
            reasons.append(
                f"reduced Hessian not positive definite (min eig {red_min:.2e}): "
                f"the optimum is not isolated in {nx - rank} free direction(s)"
            )
    d = _equilibrate(U)
    Us = U * d[:, None] * d[None, :]
    condition = float(np.linalg.cond(Us))
    if not np.isfinite(condition) or condition > cond_max:
        reasons.append(f"U singular or ill-conditioned (cond {condition:.2e})")

    # V = [[H_xp], [A_p]] (eq. 3.81); S = U^-1 V with the thesis's V = -[...]; bounds do not depend on P.
    Ap = np.vstack([k["jac_g_p"][active.g_rows], np.zeros((active.x_rows.size, P.size))])
    V = np.vstack([k["hess_p"], Ap])
    with np.errstate(all="ignore"):
        try:
            S = -(d[:, None] * np.linalg.solve(Us, d[:, None] * V))
        except np.linalg.LinAlgError:
            S = np.linalg.lstsq(U, -V, rcond=None)[0]
            if not any(r.startswith("U singular") for r in reasons):
                reasons.append("U singular (LinAlgError)")
    dx_dp = S[:nx]
    dlam_x_dp, dlam_g_dp = np.zeros((nx, P.size)), np.zeros((ng, P.size))
    kg = active.g_rows.size
    dlam_g_dp[active.g_rows] = S[nx : nx + kg]
    dlam_x_dp[active.x_rows] = S[nx + kg :]
    df_dp = k["grad_f"] @ dx_dp + k["grad_f_p"]  # eq. 3.37 (thesis eq. 3.60 at a vertex)
    if not np.all(np.isfinite(S)):
        reasons.append("non-finite sensitivities")
    return Sensitivity(
        x=x,
        lam_x=lam_x,
        lam_g=lam_g,
        P=P,
        active=active,
        dx_dp=dx_dp,
        dlam_x_dp=dlam_x_dp,
        dlam_g_dp=dlam_g_dp,
        df_dp=df_dp,
        degenerate=bool(reasons),
        reasons=tuple(reasons),
        condition=condition,
        licq_sigma=licq_sigma,
        reduced_hessian_min_eig=red_min,
        stationarity=stationarity,
        constraint_residual=cres,
        g=k["g"],
    )


def sensitivities(problem, solution, pose, w=None, force_axis=None, moment_axis=None, **kwargs) -> Sensitivity:
    """Sensitivities of a :class:`~uvms_gym.optim.Solution` found at ``pose`` (and ``w``, axes).

    Solutions without multipliers (SLSQP) get least-squares estimates first.
    """
    P = problem.parameters(pose, w=w, force_axis=force_axis, moment_axis=moment_axis)
    if solution.x is None:
        raise ValueError("solution: has no decision vector x")
    lam_x, lam_g = solution.lam_x, solution.lam_g
    if lam_x is None or lam_g is None:
        lam_x, lam_g = estimate_multipliers(problem, solution.x, P)
    return kkt_sensitivities(problem, solution.x, lam_x, lam_g, P, **kwargs)


def predict(sens: Sensitivity, P_new=None, dp=None) -> Prediction:
    """First-order prediction at P_new = P + dp (thesis eq. 3.53).

    ``dp`` may have 14 entries or 6 (a pose change only); ``P_new`` has 14.
    """
    if (P_new is None) == (dp is None):
        raise ValueError("predict: give exactly one of P_new and dp")
    n = sens.P.size
    if dp is None:
        P_new = np.asarray(P_new, float).ravel()
        if P_new.shape != (n,):
            raise ValueError(f"P_new: expected {n} parameters, got shape {P_new.shape}")
        dp = P_new - sens.P
    else:
        dp = np.asarray(dp, float).ravel()
        if dp.shape == (6,):  # pose only
            dp = np.concatenate([dp, np.zeros(n - 6)])
        if dp.shape != (n,):
            raise ValueError(f"dp: expected 6 or {n} entries, got shape {dp.shape}")
        P_new = sens.P + dp
    return Prediction(
        x=sens.x + sens.dx_dp @ dp,
        lam_x=sens.lam_x + sens.dlam_x_dp @ dp,
        lam_g=sens.lam_g + sens.dlam_g_dp @ dp,
        P=P_new,
    )


def newton_correct(problem, active: ActiveSet, pred: Prediction) -> tuple[Prediction, float]:
    """One Newton step on the active-set KKT system at P (a corrector after the predictor).

    Solves U [dx; dmu] = -[grad f + A^T mu; a(x) - b] with the active set held fixed. Returns the
    corrected point and the residual before the step.
    """
    fn = kkt_functions(problem)
    nx, ng = problem.nx, problem.ng
    mu = active.multipliers(pred.lam_x, pred.lam_g)
    lam_x, lam_g = active.full_multipliers(mu, nx, ng)
    k = fn(pred.x, pred.P, lam_g)
    A, U = _kkt_matrix(k, active, nx)
    r = np.concatenate(
        [
            k["grad_f"] + A.T @ mu,
            k["g"][active.g_rows] - active.g_values,
            pred.x[active.x_rows] - active.x_values,
        ]
    )
    d = _equilibrate(U)
    try:
        step = -(d * np.linalg.solve(U * d[:, None] * d[None, :], d * r))
    except np.linalg.LinAlgError:
        step = np.linalg.lstsq(U, -r, rcond=None)[0]
    x = pred.x + step[:nx]
    x[active.x_rows] = active.x_values  # linear rows: exact after one step
    lam_x, lam_g = active.full_multipliers(mu + step[nx:], nx, ng)
    return Prediction(x=x, lam_x=lam_x, lam_g=lam_g, P=pred.P), float(np.max(np.abs(r)))


# ---------------------------------------------------------------------------------------- tracking
TOL_INDEPENDENT = 1e-8  # a normalised active row closer than this to the span of the others is dependent
FLAT_TOL = 1e-8  # reduced-Hessian eigenvalues within this (relative) of zero are flat directions
FLAT_PROXIMAL = 1e-3  # relative weight of the proximal term on flat directions


@dataclass
class Linearization:
    """The active-set KKT system at a KKT point, factorised once: a tracker's predictor and corrector.

    Where :func:`kkt_sensitivities` reports every degeneracy, this keeps what a tracker can still
    use: LICQ-dependent active rows are left out (``dropped``; the kept rows determine the same
    tangent space), weakly active constraints and interior-point residue multipliers count as
    inactive (``inactive_at_bound``), the multipliers are re-fitted on the kept rows, and
    zero-curvature directions of the reduced Hessian (a continuum of optima) are pinned by a
    proximal term, so predictions follow the optimum nearest the last point. Each
    tracked step is checked against all constraints and verified independently afterwards, so
    nothing here can make an unverified step count.

    Attributes:
        active: the kept active set J.
        x, mu, P: the point, the multipliers of J and the parameters.
        S: d[x; mu]/dP, shape (nx + |J|, 14) (thesis eq. 3.82: S = -U^-1 V).
        sign: +1/-1 for an inequality held at its upper/lower bound, 0 for an equality row.
        dropped, inactive_at_bound: names of the rows left out of J, for the record.
    """

    active: ActiveSet
    x: np.ndarray
    mu: np.ndarray
    P: np.ndarray
    S: np.ndarray
    sign: np.ndarray
    dropped: tuple[str, ...]
    inactive_at_bound: tuple[str, ...]
    flat: int  # zero-curvature directions pinned by a proximal term
    scaling: np.ndarray = field(repr=False)  # the symmetric equilibration of U
    _U_inv: np.ndarray = field(repr=False)
    _fn: _KKTFunctions = field(repr=False)
    _chord_ctx: tuple | None = field(default=None, init=False, repr=False)  # (tol, compiled buffers)

    def __post_init__(self):
        nx, kg = self.x.size, self.active.g_rows.size
        ng = self._fn.ng
        # z = [x; mu] -> the residual's multiplier input [lam_g; lam_x], and its output [grad L; g; x]
        # -> r = [grad L; g_J - b_g; x_J - b_x] (the active-set KKT system, eq. 3.79).
        self._mu_pos = np.concatenate([self.active.g_rows, ng + self.active.x_rows])
        self._sel = np.concatenate([np.arange(nx), nx + self.active.g_rows, nx + ng + self.active.x_rows])
        self._b = np.concatenate([np.zeros(nx), self.active.g_values, self.active.x_values])
        self._nx, self._ng, self._kg = nx, ng, kg

    @property
    def z(self) -> np.ndarray:
        return np.concatenate([self.x, self.mu])

    def newton_step(self, r: np.ndarray) -> np.ndarray:
        """dz = -U^-1 r with U factorised at this linearization's point (a chord step elsewhere)."""
        return -(self._U_inv @ r)

    def chord(self, z: np.ndarray, P: np.ndarray, tol: np.ndarray, kmin: int, kmax: int):
        """Chord-Newton steps from z: (k, z_k, g(z_k), max |r(z_k)| when k == -1, else 0).

        k >= kmin is the number of steps after which every |r_i| <= tol_i held; -1 if that had
        not happened after kmax steps, -2 on a non-finite residual. In compiled C when a compiler
        is available (one call per pose), else the same loop in numpy.
        """
        lib = self._fn.chord
        if lib is not None:
            ctx = self._chord_ctx
            if ctx is None or ctx[0] is not tol:
                ctx = self._chord_ctx = (tol, lib.context(self._mu_pos, self._sel, self._b, tol, self._U_inv))
            c = ctx[1]
            k = c.run(z, P, kmin, kmax)
            if k == -3:
                raise RuntimeError("the compiled KKT residual failed")
            rmax = float(np.max(np.abs(c.r))) if k == -1 else 0.0  # only a failure reports it
            return k, c.z.copy(), c.out[self._nx : self._nx + self._ng].copy(), rmax
        k = 0
        while True:
            r, g = self.residual(z, P)
            if k >= kmin and np.all(np.abs(r) <= tol):
                return k, z, g.copy(), 0.0
            if not np.all(np.isfinite(r)):
                return -2, z, g.copy(), float("inf")
            if k >= kmax:
                return -1, z, g.copy(), float(np.max(np.abs(r)))
            z = z + self.newton_step(r)
            k += 1

    def residual(self, z: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The active-set KKT residual r(z, P) and all constraint values g (a view, valid until the next call)."""
        fun, nx = self._fn.residual, self._nx
        x_in, p_in, lam_in = fun.args
        x_in[:] = z[:nx]
        p_in[:] = P
        lam_in[:] = 0.0
        lam_in[self._mu_pos] = z[nx:]
        fun.evaluate()
        out = fun.out
        return out[self._sel] - self._b, out[nx : nx + self._ng]

    def multipliers(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lam_x, lam_g) of z = [x; mu] in CasADi's layout (zeros off the active set)."""
        return self.active.full_multipliers(z[self._nx :], self._nx, self._ng)


def _independent(A: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Rows of A kept by greedy Gram-Schmidt in ``order`` (a maximal linearly independent subset)."""
    basis: list[np.ndarray] = []
    keep = []
    for i in order:
        a = A[i] / max(np.linalg.norm(A[i]), 1e-300)
        for b in basis:
            a = a - (b @ a) * b
        n = np.linalg.norm(a)
        if n > TOL_INDEPENDENT:
            basis.append(a / n)
            keep.append(i)
    return np.sort(np.array(keep, dtype=int))


def _candidates(problem, k, x, lam_x, lam_g, tol_active, tol_mult):
    """Independent active subsets to try, as (active, sign, dropped names); or a KKT failure string.

    Dependent rows are dropped greedily: first keeping equalities and then inequalities by
    decreasing |multiplier|; if that leaves a flat direction, keeping the inequalities first.
    """
    nx = problem.nx
    tm = _mult_tol(k["grad_f"], tol_mult)
    gr, gv, gs, gweak, gbad = _active_rows(k["g"], problem.lbg, problem.ubg, lam_g, tol_active, tm)
    xr, xv, xs, xweak, xbad = _active_rows(x, problem.lbx, problem.ubx, lam_x, tol_active, tm)
    if gbad.size or xbad.size:
        bad = [f"g:{constraint_name(problem, 'g', i)}" for i in gbad]
        return "not a KKT point: " + ", ".join(bad + [f"x:{constraint_name(problem, 'x', i)}" for i in xbad])
    weak = tuple(f"g:{constraint_name(problem, 'g', i)}" for i in gweak) + tuple(
        f"x:{constraint_name(problem, 'x', i)}" for i in xweak
    )
    A = np.vstack([k["jac_g"][gr], np.eye(nx)[xr]])
    sign_all = np.concatenate([gs, xs])
    size = np.abs(np.concatenate([np.asarray(lam_g, float)[gr], np.asarray(lam_x, float)[xr]]))
    kg, out, seen = gr.size, [], set()
    for order in (np.lexsort((-size, sign_all != 0)), np.lexsort((-size, sign_all == 0))):
        keep = _independent(A, order) if A.shape[0] else np.zeros(0, int)
        if tuple(keep) in seen:
            continue
        seen.add(tuple(keep))
        g_keep, x_keep = keep[keep < kg], keep[keep >= kg] - kg
        active = ActiveSet(gr[g_keep], gv[g_keep], gs[g_keep] != 0, xr[x_keep], xv[x_keep], xs[x_keep] != 0, weak, ())
        dropped = [i for i in range(A.shape[0]) if i not in set(keep)]
        names = tuple(
            f"g:{constraint_name(problem, 'g', gr[i])}" if i < kg else f"x:{constraint_name(problem, 'x', xr[i - kg])}"
            for i in dropped
        )
        out.append((active, sign_all[keep], names))
    return out


def linearize(
    problem,
    x,
    lam_x,
    lam_g,
    P,
    active: ActiveSet | None = None,
    sign: np.ndarray | None = None,
    tol_active: float = TOL_ACTIVE,
    tol_mult: float = TOL_MULT,
    cond_max: float = COND_MAX,
    scaling: np.ndarray | None = None,
) -> Linearization | str:
    """The tracker's linearization at a KKT point, or the reason it cannot be formed.

    With ``active`` (and its ``sign``, optionally the ``scaling`` of an earlier linearization)
    given, that active set is kept and ``lam_x``/``lam_g`` are taken as they are: a cheaper
    re-linearization along a tracked path, without the conditioning check.
    """
    nx, ng = problem.nx, problem.ng
    x, P = np.asarray(x, float).copy(), np.asarray(P, float)
    lam_x, lam_g = np.asarray(lam_x, float), np.asarray(lam_g, float)
    fn = kkt_functions(problem)
    k = fn(x, P, lam_g)
    if active is not None:  # a refresh along a tracked path: the active set was checked at its start
        return _factorise(problem, k, x, active.multipliers(lam_x, lam_g), P, active, sign, (), None, scaling)
    found = _candidates(problem, k, x, lam_x, lam_g, tol_active, tol_mult)
    if isinstance(found, str):
        return found
    reasons = []
    for active, sign, dropped in found:
        A = np.vstack([k["jac_g"][active.g_rows], np.eye(nx)[active.x_rows]])
        # Multipliers re-fitted on the kept rows (grad f + A^T mu = 0): unique once LICQ holds.
        mu = np.linalg.lstsq(A.T, -k["grad_f"], rcond=None)[0] if A.shape[0] else np.zeros(0)
        wrong = (sign != 0) & (mu * sign < -_mult_tol(k["grad_f"], tol_mult))
        if wrong.any():
            names = [n for n, f in zip(active.names(problem), wrong, strict=True) if f]
            reasons.append("no sign-consistent multipliers on an independent active subset: " + ", ".join(names))
            continue
        k_mu = fn(x, P, active.full_multipliers(mu, nx, ng)[1])
        lin = _factorise(problem, k_mu, x, mu, P, active, sign, dropped, cond_max)
        if not isinstance(lin, str):
            return lin
        reasons.append(lin)
    return reasons[0]


def _factorise(
    problem, k, x, mu, P, active, sign, dropped, cond_max: float | None, scaling: np.ndarray | None = None
) -> Linearization | str:
    """Second-order and conditioning checks, then U^-1 and S = -U^-1 V (eqs. 3.80-3.82).

    ``cond_max=None`` skips the condition estimate (an SVD, the costliest part); ``scaling``
    reuses an equilibration computed for the same active set.
    """
    nx = problem.nx
    A, U = _kkt_matrix(k, active, nx)
    m, flat = A.shape[0], 0
    if m > nx:
        return f"LICQ fails: {m} independent active rows for {nx} variables"
    if m < nx:  # second-order sufficiency on the null space of A
        Z = np.linalg.svd(A)[2][m:].T if m else np.eye(nx)
        scale = max(1.0, float(np.max(np.abs(k["hess"]))))
        ev, W = np.linalg.eigh(0.5 * (Z.T @ k["hess"] @ Z + (Z.T @ k["hess"] @ Z).T))
        if ev[0] < -FLAT_TOL * scale:
            return f"reduced Hessian not positive semidefinite (min eig {ev[0]:.2e}): not a strict local optimum"
        # Zero-curvature directions: the optima form a continuum there. A proximal term pins them, so
        # the tracker follows the optimum nearest to its last point.
        Zf = Z @ W[:, ev <= FLAT_TOL * scale]
        flat = Zf.shape[1]
        U[:nx, :nx] += FLAT_PROXIMAL * scale * (Zf @ Zf.T)
    d = _equilibrate(U) if scaling is None else scaling
    Us = U * d[:, None] * d[None, :]
    if cond_max is not None:
        condition = float(np.linalg.cond(Us))
        if not np.isfinite(condition) or condition > cond_max:
            return f"U singular or ill-conditioned (cond {condition:.2e})"
    # An explicit inverse of the equilibrated U: a corrector step is then one small matrix product.
    try:
        U_inv = d[:, None] * np.linalg.inv(Us) * d[None, :]
    except np.linalg.LinAlgError:
        return "U singular"
    Ap = np.vstack([k["jac_g_p"][active.g_rows], np.zeros((active.x_rows.size, P.size))])
    S = -U_inv @ np.vstack([k["hess_p"], Ap])
    return Linearization(
        active=active,
        x=x,
        mu=np.asarray(mu, float).copy(),
        P=P.copy(),
        S=S,
        sign=np.asarray(sign, float),
        dropped=tuple(dropped),
        inactive_at_bound=active.weak,
        flat=flat,
        scaling=d,
        _U_inv=U_inv,
        _fn=kkt_functions(problem),
    )
