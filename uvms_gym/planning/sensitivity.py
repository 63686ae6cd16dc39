"""First-order KKT sensitivities of the hovering NLP: the formulas (thesis sec. 3.4.1, eqs. 3.79-3.82).

At a KKT point (x*, multipliers) of ``min f(x, P) s.t. lbg <= g(x, P) <= ubg, lbx <= x <= ubx``
with active set J, differentiating stationarity and the active constraints gives

    U [dx; dmu] = -V dp,   U = [[H, A^T], [A, 0]],   V = [[H_xp], [A_p]]

with H the Hessian of the Lagrangian L = f + lam_g^T g in x, H_xp its derivative in P, and A, A_p
the Jacobians of the active rows (simple bounds are unit rows). CasADi's sign convention holds
throughout: grad f + J_g^T lam_g + lam_x = 0, a positive multiplier pushes on an upper bound and
a negative one on a lower bound. The l1 objective is linear in lam, so many optima are vertices
(as many active constraints as variables, the thesis's "case 1", eq. 3.58): then dx/dp comes from
the active constraints alone and H only enters the multiplier sensitivities (eq. 3.59).

This module holds the linear algebra of that system, shared with the tracker's factorisation
(:mod:`.linearization`): U and V (:func:`kkt_matrix`, :func:`parameter_matrix`), the
second-order check on the null space of A (:func:`reduced_hessian`) and S = -U^-1 V on the
equilibrated U (:func:`solve_kkt`); and on top of it the reported sensitivities
(:func:`kkt_sensitivities`, :func:`sensitivities`), the first-order prediction (:func:`predict`)
and a one-step Newton corrector (:func:`newton_correct`).

Degenerate points (weakly active constraints, LICQ failure, a singular reduced Hessian or an
ill-conditioned U) are detected and reported by :func:`kkt_sensitivities`, never silently used:
the thesis's formulas assume a regular non-degenerate point (sec. 3.4.1, footnote 6). The
tracker's :func:`~uvms_gym.planning.linearize` goes on where it safely can and says what it left
out; its steps are verified independently.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import UserInputError
from ..validation import check_vector
from .kkt import TOL_ACTIVE, TOL_MULT, ActiveSet, active_set, estimate_multipliers, kkt_functions

__all__ = [
    "COND_MAX",
    "RANK_TOL",
    "CURVATURE_TOL",
    "Sensitivity",
    "Prediction",
    "kkt_sensitivities",
    "sensitivities",
    "predict",
    "newton_correct",
    "equilibrate",
    "kkt_matrix",
    "parameter_matrix",
    "ReducedHessian",
    "reduced_hessian",
    "KKTSolve",
    "solve_kkt",
]

COND_MAX = 1e12  # condition number of the equilibrated U beyond which it counts as singular
RANK_TOL = 1e-9  # smallest singular value of the row-normalised active Jacobian (LICQ)
CURVATURE_TOL = 1e-8  # a reduced-Hessian eigenvalue at or below this (relative) leaves the optimum not isolated


# ---------------------------------------------------------------------------------------- results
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


# ---------------------------------------------------------------------------------------- U, V and S
def equilibrate(M: np.ndarray, iters: int = 4) -> np.ndarray:
    """Symmetric Ruiz scaling d so that diag(d) M diag(d) has rows of max-norm ~1."""
    absM, d = np.abs(M), np.ones(M.shape[0])
    for _ in range(iters):
        r = (absM * d).max(axis=1) * d  # row max-norms of the scaled matrix
        d /= np.sqrt(np.where(r > 0, r, 1.0))
    return d


def kkt_matrix(k, active: ActiveSet, nx: int) -> tuple[np.ndarray, np.ndarray]:
    """The active Jacobian A (m, nx) and U = [[H, A^T], [A, 0]] (eq. 3.80 without the dz row)."""
    A = active.jacobian(k["jac_g"])
    m = A.shape[0]
    U = np.zeros((nx + m, nx + m))
    U[:nx, :nx] = k["hess"]
    U[:nx, nx:] = A.T
    U[nx:, :nx] = A
    return A, U


def parameter_matrix(k, active: ActiveSet, n_p: int) -> np.ndarray:
    """V = [[H_xp], [A_p]] (eq. 3.81 up to its sign); the bounds on x do not depend on P."""
    Ap = np.vstack([k["jac_g_p"][active.g_rows], np.zeros((active.x_rows.size, n_p))])
    return np.vstack([k["hess_p"], Ap])


@dataclass(frozen=True)
class ReducedHessian:
    """The Lagrangian's curvature on the null space of the active Jacobian (second-order sufficiency)."""

    Z: np.ndarray  # orthonormal basis (nx, nx - rank A) of the null space of A
    eigenvalues: np.ndarray  # of Z^T H Z, ascending
    eigenvectors: np.ndarray | None  # of Z^T H Z (columns), when asked for
    scale: float  # max(1, max |H|): curvature thresholds are relative to it

    @property
    def min_eig(self) -> float:
        return float(self.eigenvalues[0])

    @property
    def free(self) -> int:
        """Dimension of the null space: the directions the active constraints leave free."""
        return int(self.Z.shape[1])

    def flat(self, tol: float) -> np.ndarray:
        """A basis (nx, k) of the free directions with curvature at most ``tol * scale``."""
        return self.Z @ self.eigenvectors[:, self.eigenvalues <= tol * self.scale]


def reduced_hessian(
    H: np.ndarray, A: np.ndarray, rank_tol: float | None = None, vectors: bool = False
) -> ReducedHessian | None:
    """Z^T H Z with Z a basis of null(A), or None when A has as many rows as x has entries or more.

    ``rank_tol``: singular values of A at or below ``rank_tol * max(1, sigma_max)`` count as zero
    (None: A has full row rank, as on an independent subset). ``vectors``: also the eigenvectors.
    """
    m, nx = A.shape
    if m >= nx:
        return None
    if m:
        _, s, Vt = np.linalg.svd(A)
        rank = m if rank_tol is None else int(np.sum(s > rank_tol * max(1.0, s[0])))
        Z = Vt[rank:].T
    else:
        Z = np.eye(nx)
    Hr = Z.T @ H @ Z
    Hr = 0.5 * (Hr + Hr.T)
    if vectors:
        ev, W = np.linalg.eigh(Hr)
    else:
        ev, W = np.linalg.eigvalsh(Hr), None
    return ReducedHessian(Z, ev, W, max(1.0, float(np.max(np.abs(H)))))


@dataclass(frozen=True)
class KKTSolve:
    """S = -U^-1 V on the symmetrically equilibrated U (thesis eq. 3.82)."""

    S: np.ndarray | None  # d[x; mu]/dP; None when U is exactly singular
    scaling: np.ndarray  # the equilibration d of U
    condition: float | None  # of diag(d) U diag(d); None when not estimated
    U_inv: np.ndarray | None = None  # the explicit inverse, when asked for (and U is not singular)

    def ill_conditioned(self, cond_max: float) -> bool:
        return not np.isfinite(self.condition) or self.condition > cond_max


def solve_kkt(
    U: np.ndarray, V: np.ndarray, scaling: np.ndarray | None = None, condition: bool = True, inverse: bool = False
) -> KKTSolve:
    """S = -U^-1 V, solved on diag(d) U diag(d) with d the Ruiz equilibration (or ``scaling``).

    ``condition``: estimate the condition number (an SVD, the costliest part). ``inverse``: form
    U^-1 explicitly (then S = -U^-1 V from it), for a caller that reuses it for many steps.
    """
    d = equilibrate(U) if scaling is None else scaling
    Us = U * d[:, None] * d[None, :]
    cond = float(np.linalg.cond(Us)) if condition else None
    U_inv = S = None
    with np.errstate(all="ignore"):
        try:
            if inverse:
                U_inv = d[:, None] * np.linalg.inv(Us) * d[None, :]
                S = -U_inv @ V
            else:
                S = -(d[:, None] * np.linalg.solve(Us, d[:, None] * V))
        except np.linalg.LinAlgError:
            pass
    return KKTSolve(S, d, cond, U_inv)


# ---------------------------------------------------------------------------------------- sensitivities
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
    A, U = kkt_matrix(k, active, nx)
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
    # Second-order sufficiency on the null space of A (of its numerical rank).
    red = reduced_hessian(k["hess"], A, rank_tol=RANK_TOL)
    red_min = None if red is None else red.min_eig
    if red is not None and red_min <= CURVATURE_TOL * red.scale:
        reasons.append(
            f"reduced Hessian not positive definite (min eig {red_min:.2e}): "
            f"the optimum is not isolated in {red.free} free direction(s)"
        )
    # S = U^-1 V with the thesis's V = -[...] (eqs. 3.81-3.82).
    V = parameter_matrix(k, active, P.size)
    sol = solve_kkt(U, V)
    condition = sol.condition
    if sol.ill_conditioned(cond_max):
        reasons.append(f"U singular or ill-conditioned (cond {condition:.2e})")
    S = sol.S
    if S is None:
        with np.errstate(all="ignore"):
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
        raise UserInputError("solution: has no decision vector x")
    lam_x, lam_g = solution.lam_x, solution.lam_g
    if lam_x is None or lam_g is None:
        lam_x, lam_g = estimate_multipliers(problem, solution.x, P)
    return kkt_sensitivities(problem, solution.x, lam_x, lam_g, P, **kwargs)


# ---------------------------------------------------------------------------------------- predictor, corrector
def predict(sens: Sensitivity, P_new=None, dp=None) -> Prediction:
    """First-order prediction at P_new = P + dp (thesis eq. 3.53).

    ``dp`` may have 14 entries or 6 (a pose change only); ``P_new`` has 14.
    """
    if (P_new is None) == (dp is None):
        raise UserInputError("predict: give exactly one of P_new and dp")
    n = sens.P.size
    if dp is None:
        P_new = np.asarray(P_new, float).ravel()
        if P_new.shape != (n,):
            raise UserInputError(f"P_new: expected {n} parameters, got shape {P_new.shape}")
        dp = P_new - sens.P
    else:
        dp = np.asarray(dp, float).ravel()
        if dp.shape == (6,):  # pose only
            dp = np.concatenate([dp, np.zeros(n - 6)])
        if dp.shape != (n,):
            raise UserInputError(f"dp: expected 6 or {n} entries, got shape {dp.shape}")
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
    A, U = kkt_matrix(k, active, nx)
    r = np.concatenate(
        [
            k["grad_f"] + A.T @ mu,
            k["g"][active.g_rows] - active.g_values,
            pred.x[active.x_rows] - active.x_values,
        ]
    )
    step = solve_kkt(U, r[:, None], condition=False).S
    if step is None:
        step = np.linalg.lstsq(U, -r, rcond=None)[0]
    else:
        step = step[:, 0]
    x = pred.x + step[:nx]
    x[active.x_rows] = active.x_values  # linear rows: exact after one step
    lam_x, lam_g = active.full_multipliers(mu + step[nx:], nx, ng)
    return Prediction(x=x, lam_x=lam_x, lam_g=lam_g, P=pred.P), float(np.max(np.abs(r)))
