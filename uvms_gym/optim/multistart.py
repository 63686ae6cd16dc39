"""Several starts for one pose (optim layer): the best of a list of starts (the case studies, the
benchmark's multistart row, the expert data), and the first that solves (:func:`find_configuration`,
the start configuration every command uses).

:func:`find_configuration` tries, in this order, and returns the first verified success:

1. ``policy``: the warm-start policy's start, if a policy is given (a start provider, or the name
   ``"policy"`` for the shipped one of the problem's spec), solved with ``solver="auto"`` unless
   another solver is asked;
2. ``cold``: ``start="cold"``, the geometric cold start at the pose
   (:func:`~uvms_gym.optim.starts.geometric_start`: the level vehicle behind the EE goal, its hull
   clear of the panel and the seabed), exactly the benchmark's ``cold`` row;
3. ``multistart``: ``k`` seeded random starts (:func:`~uvms_gym.optim.starts.random_start` with
   ``clear=True``: hulls through the panel or the seabed moved back and up), in draw order.

The solution's ``route`` says which of them produced it ("policy", "cold" or "multistart"). An
``auto`` solve's own path (interior point or IPOPT) then moves from ``route`` into the message,
which starts with ``"auto route <path>: "``. Its ``iterations`` and ``solve_time_s`` count every
attempt. When none succeeds it returns the failed attempt with the smallest constraint violation
(never a success), with the same route label and totals; a pose proven infeasible stops at once.
The order and the seeds make it deterministic.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence

import numpy as np

from ..errors import UserInputError
from . import starts as _starts
from .solution import Solution

__all__ = ["ROUTES", "best_of", "find_configuration"]

ROUTES = ("policy", "cold", "multistart")  # find_configuration's ``route`` labels, in the order tried


def best_of(problem, pose, starts: Iterable, **kwargs) -> tuple[Solution, list[Solution]]:
    """Solve ``pose`` from each start in turn (``kwargs`` go to :meth:`HoverProblem.solve`).

    Returns the best verified optimum (the largest objective; ties keep the earlier start), or the
    first start's result when none succeeds, and every solution in start order.
    """
    sols = [problem.solve(pose, start=start, **kwargs) for start in starts]
    if not sols:
        raise UserInputError("starts: expected at least one start")
    ok = [s for s in sols if s.success]
    return (max(ok, key=lambda s: s.objective) if ok else sols[0]), sols  # max() keeps the first of equals


def _attempts(problem, pose, policy, k: int, seed):
    """(route, start, default solver) in the order :func:`find_configuration` tries them, made lazily."""
    if policy is not None:
        if isinstance(policy, str) and policy != "policy":
            raise UserInputError(f"policy: expected a start provider or 'policy', got {policy!r}")
        yield "policy", policy, "auto"
    yield "cold", "cold", "ipopt"  # (HoverProblem.solve's cold start: the geometric one, at the pose)
    rng = np.random.default_rng(seed)
    for _ in range(k):
        yield "multistart", _starts.random_start(problem, pose, rng, clear=True), "ipopt"


def find_configuration(
    problem,
    pose,
    *,
    w: float | None = None,
    policy=None,
    k: int = 8,
    seed: int | Sequence[int] = 0,
    **solve_kwargs,
) -> Solution:
    """The first verified configuration at ``pose`` from the policy, geometric cold and seeded random
    starts (module docstring); ``solve_kwargs`` (``solver``, ``force_axis``, ``moment_axis``,
    ``max_iter``) go to :meth:`HoverProblem.solve`, ``seed`` to :func:`numpy.random.default_rng`."""
    if not (isinstance(k, int | np.integer) and not isinstance(k, bool) and k >= 0):
        raise UserInputError(f"k: expected a non-negative integer, got {k!r}")
    t0 = time.perf_counter()
    solver = solve_kwargs.pop("solver", None)
    iterations, best = 0, None
    for label, start, default in _attempts(problem, pose, policy, k, seed):
        sol = problem.solve(pose, start=start, solver=solver or default, w=w, **solve_kwargs)
        iterations += sol.iterations
        if sol.solver == "auto" and sol.route:
            sol.message = f"auto route {sol.route}: {sol.message}"
        sol.route = label
        if sol.success or sol.proven_infeasible:
            best = sol
            break
        if best is None or sol.max_violation < best.max_violation:  # (the first of equals)
            best = sol
    assert best is not None  # (the cold start is always tried)
    best.iterations = iterations
    best.solve_time_s = time.perf_counter() - t0
    return best
