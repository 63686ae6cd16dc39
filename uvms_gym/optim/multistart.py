"""The best of several starts (optim layer): the one loop the case studies, the benchmark's
multistart and the expert data share."""

from __future__ import annotations

from collections.abc import Iterable

from ..errors import UserInputError
from .solution import Solution

__all__ = ["best_of"]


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
