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
ill-conditioned U) are detected and reported, never silently used: the thesis's formulas
assume a regular non-degenerate point (sec. 3.4.1, footnote 6).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..models._checks import check_vector

__all__ = [
    "ActiveSet",
    "Sensitivity",
    "Prediction",
    "kkt_functions",
    "active_set",
    "kkt_sensitivities",
    "sensitivities",
    "predict",
    "newton_correct",
    "estimate_multipliers",
    "constraint_name",
]

TOL_ACTIVE = 1e-6  # a constraint within this (relative to 1 + |bound|) of a bound is at it
TOL_MULT = 1e-6  # a multiplier above this (relative to max(1, |grad f|)) is nonzero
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
        self._kkt = _Buffered(self.kkt)
        # Constraint values and objective gradient alone (no Hessian) for identifying the active set.
        self.primal = ca.Function("uvms_kkt_primal", [x, P], [ca.densify(ca.vertcat(g, ca.gradient(f, x)))])
        self._primal = _Buffered(self.primal)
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


def _classify(values, lo, hi, mult, kind, problem, tol_active, tol_mult):
    """Active rows, held values, inequality flags, weak and inconsistent names for one kind (g or x)."""
    rows, held, ineq, weak, bad = [], [], [], [], []
    for i in range(values.size):
        v, a, b, m = values[i], lo[i], hi[i], mult[i]
        if a == b:  # equality or fixed variable: always active
            rows.append(i)
            held.append(a)
            ineq.append(False)
            continue
        at_lo = np.isfinite(a) and abs(v - a) <= tol_active * (1 + abs(a))
        at_hi = np.isfinite(b) and abs(v - b) <= tol_active * (1 + abs(b))
        if abs(m) > tol_mult:
            side_ok = at_hi if m > 0 else at_lo
            if not side_ok:
                bad.append(f"{kind}:{constraint_name(problem, kind, i)} (multiplier {m:.3g}, value {v:.6g})")
                continue
            rows.append(i)
            held.append(b if m > 0 else a)
            ineq.append(True)
        elif at_lo or at_hi:
            weak.append(f"{kind}:{constraint_name(problem, kind, i)} (multiplier {m:.3g})")
    return (np.array(rows, dtype=int), np.array(held, dtype=float), np.array(ineq, dtype=bool), weak, bad)


def _mult_tol(grad_f: np.ndarray, tol_mult: float) -> float:
    return tol_mult * max(1.0, float(np.max(np.abs(grad_f), initial=0.0)))


def active_set(
    problem, x, lam_x, lam_g, g, grad_f=None, tol_active: float = TOL_ACTIVE, tol_mult: float = TOL_MULT
) -> ActiveSet:
    """Identify J: equalities, and inequalities/bounds with nonzero multipliers (thesis eq. 3.40)."""
    tm = tol_mult if grad_f is None else _mult_tol(grad_f, tol_mult)
    gr, gv, gi, gw, gb = _classify(
        np.asarray(g, float), problem.lbg, problem.ubg, np.asarray(lam_g, float), "g", problem, tol_active, tm
    )
    xr, xv, xi, xw, xb = _classify(
        np.asarray(x, float), problem.lbx, problem.ubx, np.asarray(lam_x, float), "x", problem, tol_active, tm
    )
    return ActiveSet(gr, gv, gi, xr, xv, xi, tuple(gw + xw), tuple(gb + xb))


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
    d = np.ones(M.shape[0])
    for _ in range(iters):
        r = np.max(np.abs(M * d[:, None] * d[None, :]), axis=1)
        r[r == 0] = 1.0
        d /= np.sqrt(r)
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
