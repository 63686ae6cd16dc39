"""Three solvers for the hovering NLP behind one call.

- ``ipopt``: interior point (CasADi's IPOPT), the default.
- ``sqp``: CasADi ``sqpmethod`` with qpOASES, an active-set QP: the closest open analogue of
  the thesis's fmincon active-set algorithm.
- ``slsqp``: scipy's SLSQP fed exact CasADi gradients and Jacobians: the MATLAB-like baseline.

All three run on the problem's scaled NLP (``problem.scaled``, :mod:`uvms_gym.optim.scaling`), so
their tolerances (IPOPT's ``tol`` and ``constr_viol_tol`` of 1e-9) apply to rows and variables in
the platform's own magnitudes; starts, bounds and dual starts go in, and points and multipliers
come out, in SI and CasADi's multiplier convention (``problem.nlp``'s).
"""

from __future__ import annotations

import contextlib
import os
import sys
import warnings
import weakref
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from ..validation import TOLERANCE

__all__ = ["SOLVERS", "SolverOutput", "run_solver"]

SOLVERS = ("ipopt", "sqp", "slsqp", "auto")  # "auto": HoverProblem.solve's route (optim/auto.py), not run_solver's

_IPOPT_BASE: dict[str, Any] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.tol": 1e-9,
    "ipopt.acceptable_iter": 0,  # no "acceptable" early exits: converge or say so
    "ipopt.bound_relax_factor": 0.0,  # bounds hold exactly, so verification sees no slack
}
# With a dual start, IPOPT keeps the start close to the boundary instead of pushing it inside.
_IPOPT_WARM: dict[str, Any] = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_bound_frac": 1e-9,
    "ipopt.warm_start_slack_bound_push": 1e-9,
    "ipopt.warm_start_slack_bound_frac": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
    "ipopt.mu_init": 1e-6,
}
# A primal-only warm start (a policy's guess, a neighbour's optimum): start the barrier small so
# IPOPT does not first walk away from a good point (fewer iterations than the default barrier).
_IPOPT_PRIMAL: dict[str, Any] = {"ipopt.mu_init": 1e-3}
_IPOPT_INFEASIBLE = {"Infeasible_Problem_Detected", "Restoration_Failed"}
# Constraint violation on the scaled rows: 1e-9 of the platform's magnitudes, and never more than a
# tenth of verification's absolute 1e-6 in SI (a large vehicle's force rows: see row_tolerance).
CONSTR_VIOL_TOL = 1e-9
PRIMAL_SI_TOL = 0.1 * TOLERANCE


@dataclass
class SolverOutput:
    x: np.ndarray
    lam_x: np.ndarray | None
    lam_g: np.ndarray | None
    iterations: int
    converged: bool
    infeasible: bool
    message: str


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level stdout (qpOASES prints a licence banner when a QP solver is created)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


# This module's IPOPT instances, per problem (weakly keyed: they go with the problem).
_IPOPT_INSTANCES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _casadi_solver(problem, solver: str, warm: str, max_iter: int):
    """IPOPT instances are cached per problem; sqpmethod is built afresh for every solve because it
    carries state (its quasi-Newton Hessian) from one call into the next, which made results depend
    on call history and poisoned later solves after a failed one. Building it is counted in the
    solve time."""
    key = (solver, warm, max_iter)  # warm: "cold", "primal" or "dual"
    cache = _IPOPT_INSTANCES.setdefault(problem, {})
    if solver == "sqp" or key not in cache:
        opts: dict[str, Any]
        if solver == "ipopt":
            opts = dict(_IPOPT_BASE, **{"ipopt.max_iter": max_iter})
            opts["ipopt.constr_viol_tol"] = problem.scaled.row_tolerance(CONSTR_VIOL_TOL, PRIMAL_SI_TOL)
            opts.update({"cold": {}, "primal": _IPOPT_PRIMAL, "dual": _IPOPT_WARM}[warm])
            cache[key] = ca.nlpsol("hover_ipopt", "ipopt", problem.nlp_source(), opts)
        else:
            opts = {
                "qpsol": "qpoases",
                # equalities always in the working set: with them left to the homotopy, qpOASES's
                # initial factorisation meets this NLP's degenerate linearisations (division by zero)
                "qpsol_options": {"printLevel": "none", "error_on_fail": False, "enableEqualities": True},
                # BFGS, as fmincon's active-set SQP; the exact (indefinite) Hessian stalls here.
                "hessian_approximation": "limited-memory",
                "max_iter": max_iter,
                "tol_pr": problem.scaled.row_tolerance(1e-10, PRIMAL_SI_TOL),
                "tol_du": 1e-6,
                "min_step_size": 1e-14,
                "print_header": False,
                "print_iteration": False,
                "print_status": False,
                "print_time": False,
                "error_on_fail": False,
            }
            with _quiet_stdout():
                return ca.nlpsol("hover_sqp", "sqpmethod", problem.scaled.nlp, opts)  # the library holds IPOPT's
    return cache[key]


def run_solver(problem, solver: str, x0, P, duals, max_iter: int, cold: bool = False) -> SolverOutput:
    """Run ``solver`` on ``problem`` from x0 (and optional duals (lam_x, lam_g)).

    ``cold`` marks the nominal guess, which gets IPOPT's default barrier start; any other primal
    start is treated as a warm start. x0, duals and the output are in SI (``problem.nlp``); the solver
    runs on ``problem.scaled``.
    """
    if solver == "auto":
        raise ValueError('run_solver: "auto" is a route of HoverProblem.solve, not a single solver')
    out = _run_scaled(problem, solver, x0, P, duals, max_iter, cold)
    return _to_si(problem, out)


def _to_si(problem, out: SolverOutput) -> SolverOutput:
    """A scaled solver's output in SI: x (clipped to the SI bounds, which the exact power-of-two
    scaling maps bit for bit) and the multipliers in ``problem.nlp``'s convention."""
    sc = problem.scaled.scaling
    out.x = np.clip(sc.x_to_si(out.x), problem.lbx, problem.ubx)
    if out.lam_x is not None and out.lam_g is not None:
        out.lam_x, out.lam_g = sc.duals_to_si(out.lam_x, out.lam_g)
    return out


def _run_scaled(problem, solver: str, x0, P, duals, max_iter: int, cold: bool) -> SolverOutput:
    """``solver`` on the scaled NLP from the SI start x0 (and SI duals); the output is scaled."""
    sp = problem.scaled
    x0 = np.clip(sp.scaling.x_to_scaled(x0), sp.lbx, sp.ubx)
    if solver == "slsqp":
        return _run_slsqp(sp, x0, P, max_iter)
    warm = "dual" if duals is not None else ("cold" if cold else "primal")
    nlp = _casadi_solver(problem, solver, warm if solver == "ipopt" else "cold", max_iter)
    args = dict(x0=x0, p=P, lbx=sp.lbx, ubx=sp.ubx, lbg=sp.lbg, ubg=sp.ubg)
    if duals is not None:
        args["lam_x0"], args["lam_g0"] = sp.scaling.duals_to_scaled(*duals)
    try:
        res = nlp(**args)
    except RuntimeError as exc:  # evaluation errors inside the solver: a failed solve, not a crash
        return SolverOutput(x0, None, None, 0, False, False, f"{solver} error: {exc}".splitlines()[0])
    stats = nlp.stats()
    status = str(stats.get("return_status", ""))
    iterations = int(stats.get("iter_count", 0))
    converged = bool(stats.get("success", False))
    if solver == "ipopt":
        # "Acceptable" is a converged point at IPOPT's looser tolerances; verification decides.
        converged = status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        infeasible = status in _IPOPT_INFEASIBLE
    else:
        infeasible = "infeasib" in status.lower()
    return SolverOutput(
        x=np.asarray(res["x"]).ravel(),
        lam_x=np.asarray(res["lam_x"]).ravel(),
        lam_g=np.asarray(res["lam_g"]).ravel(),
        iterations=iterations,
        converged=converged,
        infeasible=infeasible,
        message=status,
    )


def _run_slsqp(sp, x0, P, max_iter: int) -> SolverOutput:
    """scipy SLSQP on the scaled NLP ``sp`` with exact CasADi derivatives; two-sided rows split into one-sided ones."""
    lbg, ubg = sp.lbg, sp.ubg
    f_fun, g_fun, grad_f_fun, jac_g_fun = sp.functions()
    eq = np.flatnonzero(lbg == ubg)
    lo = np.flatnonzero((lbg != ubg) & np.isfinite(lbg))
    hi = np.flatnonzero((lbg != ubg) & np.isfinite(ubg))

    def g(x):
        return np.asarray(g_fun(x, P)).ravel()

    def jac(x):
        return np.asarray(ca.densify(jac_g_fun(x, P)))

    constraints = [
        {"type": "eq", "fun": lambda x: g(x)[eq] - lbg[eq], "jac": lambda x: jac(x)[eq]},
        {
            "type": "ineq",
            "fun": lambda x: np.concatenate([g(x)[lo] - lbg[lo], ubg[hi] - g(x)[hi]]),
            "jac": lambda x: np.vstack([jac(x)[lo], -jac(x)[hi]]),
        },
    ]
    finite = [(a if np.isfinite(a) else None) for a in np.concatenate([sp.lbx, sp.ubx])]
    bounds = list(zip(finite[: sp.nx], finite[sp.nx :], strict=True))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = minimize(
            lambda x: float(f_fun(x, P)),
            x0,
            jac=lambda x: np.asarray(grad_f_fun(x, P)).ravel(),
            method="SLSQP",
            bounds=bounds,
            constraints=constraints,
            options={"maxiter": max_iter, "ftol": 1e-12},
        )
    # SLSQP status 4: "Inequality constraints incompatible", 6: singular matrix in LSQ subproblem.
    return SolverOutput(
        x=np.asarray(res.x, float),
        lam_x=None,
        lam_g=None,
        iterations=int(res.nit),
        converged=bool(res.success),
        infeasible=res.status == 4,
        message=str(res.message),
    )
