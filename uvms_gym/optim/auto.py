"""The ``auto`` route: the fastest certified path from a start, with IPOPT (then a multistart) behind it.

Paths, tried in order from the given start (one start for all of them):

1. ``interior``: the small dense interior point of :mod:`uvms_gym.optim.polish`. Its point counts
   only if it is a certified KKT point (constraints, multiplier signs, stationarity and
   complementarity to 1e-9) **and** it passes the same independent verification as every other
   solve (:func:`~uvms_gym.optim.verify.verify_configuration`, 1e-6).
2. ``ipopt``: otherwise IPOPT from the same start (and duals, if given), exactly as
   ``solver="ipopt"`` would run it: same options, same optimum.
3. ``cold``: if IPOPT from that start did not succeed either and the start was not the cold start
   itself (a policy's guess far from any optimum), IPOPT from the geometric cold start
   (:func:`~uvms_gym.optim.starts.cold_start`), as ``solver="ipopt", start="cold"`` runs it. So a
   bad learned start never solves fewer tasks than the cold start would; the benchmark's route
   table shows how often this path serves.
4. ``multistart``: if asked (:func:`solve` with ``multistart=k``) and IPOPT did not succeed either,
   the best of ``k`` random IPOPT starts.

A solution says which path produced it: ``solution.solver`` is ``"auto"`` and ``solution.route`` the path.
Its iterations and time include every path tried.

The planners' exact solves use this route by default. How often each path serves the benchmark
tasks, and at what cost, is in the README and ``docs/results/auto_200.json``. Other fast paths
were considered and not kept (an active-set Newton presolve, docs/notes/policy-presolve.md) or not
built (continuation from the expert memory, a predicted active set, CasADi's SQP): with its loop in
C the interior point costs about as much as the policy's inference and decoding, which bounds what
any of them could gain.
"""

from __future__ import annotations

import time

import numpy as np

from .polish import interior_point
from .solution import Solution
from .solvers import SolverOutput, run_solver

__all__ = ["ROUTES", "route", "solve_weight_set", "solve"]

ROUTES = ("interior", "ipopt", "cold", "multistart")


def route(solution: Solution) -> str:
    """The path of an ``auto`` solution ("interior", "ipopt", "cold", "multistart"), "" for any other solve."""
    return solution.route if solution.solver == "auto" else ""


def solve_weight_set(problem, x0, P, duals, max_iter: int, cold: bool, finish, cold_start=None) -> Solution:
    """One weight set of ``HoverProblem.solve(solver="auto")``: the interior point, else IPOPT, else
    (``cold_start``: a callable returning the geometric cold start) IPOPT from the cold start.

    ``finish(out, solver)`` turns a :class:`SolverOutput` into a verified :class:`Solution`
    (``HoverProblem._finish`` with the task bound).
    """
    res = interior_point(problem).solve(x0, P)
    if res.certified:
        out = SolverOutput(res.x, res.lam_x, res.lam_g, res.iterations, True, False, "interior point: KKT point")
        sol = finish(out, "auto")
        if sol.success:
            sol.route = "interior"
            return sol
        note = f"interior point: {sol.message}"
    else:
        note = f"interior point: {res.reason} (KKT error {res.kkt_error:.1e})"
    out = run_solver(problem, "ipopt", x0, P, duals, max_iter, cold=cold)
    sol = finish(out, "auto")
    sol.route = "ipopt"
    sol.message = f"{sol.message}; after {note}"
    sol.iterations = out.iterations + res.iterations  # the fallback's record shows all the work
    if sol.success or cold_start is None:
        return sol
    out = run_solver(problem, "ipopt", cold_start(), P, None, max_iter, cold=True)
    from_cold = finish(out, "auto")
    if not from_cold.success:
        return sol
    from_cold.route = "cold"
    from_cold.message = f"{from_cold.message}; after IPOPT from the start: {sol.message}"
    from_cold.iterations = out.iterations + sol.iterations
    return from_cold


def solve(problem, pose, start="policy", multistart: int = 0, seed: int = 0, **kwargs) -> Solution:
    """``problem.solve(pose, start, solver="auto", **kwargs)``, then, when that fails on a task not
    proven infeasible and ``multistart`` > 0, the best of ``multistart`` random IPOPT starts
    (route "multistart"; its time and iterations include the failed attempt)."""
    t0 = time.perf_counter()
    sol = problem.solve(pose, start=start, solver="auto", **kwargs)
    if sol.success or sol.proven_infeasible or multistart <= 0:
        return sol
    rng = np.random.default_rng(seed)
    iterations, best = sol.iterations, None
    for _ in range(int(multistart)):
        cand = problem.solve(pose, start=problem.random_start(pose, rng), solver="ipopt", **kwargs)
        iterations += cand.iterations
        if best is None or (cand.success, cand.objective) > (best.success, best.objective):
            best = cand
    if best is not None and best.success:
        best.solver, best.route = "auto", "multistart"
        sol = best
    sol.iterations = iterations
    sol.solve_time_s = time.perf_counter() - t0
    return sol
