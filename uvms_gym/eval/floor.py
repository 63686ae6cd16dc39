"""The physical floor of a certified solve: one verification plus one KKT solve at the optimum.

Whatever a solver does, a ``success`` costs at least two things once the optimum is in hand:
the independent verification every solve runs on its end point
(:func:`~uvms_gym.optim.verify.verify_configuration`, through ``HoverProblem.verify_point`` with
the task's pose and wrench axes, exactly as ``HoverProblem._finish`` calls it), and one KKT
system assembled, factorised and solved at that point (the least a Newton-type method does to
confirm, or take its last step to, a KKT point). Even a start that lands on the optimum pays
both, so no certified solve can be faster than their sum: that is the floor an achieved solve
time is held against.

(b) is the ``auto`` route's own Newton system (:mod:`uvms_gym.optim.polish`): one call of the
interior point's compiled step function at (x, y, v, s, mu), which assembles the whole matrix M
and right-hand side, then ``np.linalg.solve(M, rhs)`` (LU with partial pivoting). Its inputs
come from the optimum: x the solution's point, y and v its SI multipliers carried onto the
scaled NLP the loop runs on (:meth:`~uvms_gym.optim.polish.InteriorPoint.loop_multipliers`:
lam_[g; x] = E_y y + E_v v in CasADi's convention), mu the interior point's final barrier
(TOL / 10), and on each inequality row the slack and multiplier of a point on that barrier's
central path (s v = mu): an active row (its multiplier larger than its value c) keeps its
multiplier and takes s = mu / v, an inactive row keeps its value s = c and takes v = mu / c.
The system is as ill-conditioned as the interior point's last iterations are (sigma = v / s ~ v^2 / mu); an LU
solve's time does not depend on that.

Both are timed through Python, as one call each (the interior point's numpy loop makes the same
two calls per iteration; its C loop does them without Python's call overhead, so one C iteration
can be cheaper than (b)). Per optimum each is timed ``repeat`` times, interleaved, and the
fastest run kept (the ``timeit`` convention, as the benchmark's ``--repeat``): both are
deterministic, so the spread is the machine's.

Output (:func:`physical_floor`)::

    {"n": int, "repeat": int, "verify_s": float, "kkt_s": float, "total_s": float,
     "verify_times_s": [n], "kkt_times_s": [n], "kkt_size": int, "fast_verifier": bool}

``verify_s`` and ``kkt_s`` are the medians over the optima of (a) and (b); ``total_s`` is the
median over the optima of each one's (a) + (b), the floor of a typical solve (it need not equal
``verify_s + kkt_s``). ``kkt_size`` is the order of M; ``fast_verifier`` whether the C++
verification kernel ran (else the Python checks).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from ..errors import UserInputError
from ..optim.polish import TOL, interior_point
from ..optim.verify import has_fast_verifier
from ..tasks import Task

__all__ = ["FLOOR_REPEAT", "physical_floor", "kkt_point"]

FLOOR_REPEAT = 20  # timed runs of (a) and (b) per optimum; the fastest is kept


def kkt_point(problem, solution, P) -> tuple:
    """(x, y, v, s, mu) of the interior point's Newton system at a solution (module docstring)."""
    if solution.x is None or solution.lam_x is None or solution.lam_g is None:
        raise UserInputError("physical_floor: every solution needs its point and multipliers (x, lam_x, lam_g)")
    ip = interior_point(problem)
    x = np.asarray(solution.x, float)
    lam = ip.loop_multipliers(solution.lam_x, solution.lam_g)  # the scaled NLP's [g; x], as the loop's y and v
    mu = TOL / 10  # the interior point's final barrier
    y = lam[ip.eq]
    v_opt = np.maximum(0.0, -ip.sgn * lam[ip.rows])  # E_v[rows_j, j] = -sgn_j
    c = np.maximum(ip.constraints(x, P), 0.0)  # >= 0 up to rounding at a verified optimum
    active = v_opt > c  # the multiplier is the larger of the pair: keep it, the slack goes to mu / v
    s = np.where(active, mu / np.where(active, v_opt, 1.0), np.maximum(c, mu))
    v = np.where(active, v_opt, mu / s)
    return x, y, v, s, mu


def physical_floor(problem, solutions: Sequence, tasks: Sequence[Task], repeat: int = FLOOR_REPEAT) -> dict:
    """The floor over successful solutions of ``problem`` and their tasks (schema: module docstring).

    ``solutions[i]`` solved ``tasks[i]`` (its pose, weight and axes: verification needs them).
    """
    if problem.norm == "linf":
        raise UserInputError("physical_floor: the linf norm (two weight sets per solve) is not supported")
    if not (isinstance(repeat, int | np.integer) and repeat >= 1):
        raise UserInputError(f"repeat: expected a positive integer, got {repeat!r}")
    if len(solutions) != len(tasks):
        raise UserInputError(f"physical_floor: {len(solutions)} solutions for {len(tasks)} tasks")
    if not solutions:
        raise UserInputError("physical_floor: no solutions")
    for i, sol in enumerate(solutions):
        if not sol.success:
            raise UserInputError(f"physical_floor: solution {i} is not a success ({sol.status})")
    ip = interior_point(problem)
    clock = time.perf_counter
    verify_times, kkt_times, size = [], [], 0
    for sol, task in zip(solutions, tasks, strict=True):
        P = problem.parameters(task.pose, task.w, task.force_axis, task.moment_axis)
        verify_args = (sol.eta, sol.q, sol.lam, task.pose, sol.thrust, task.force_axis, task.moment_axis)
        kkt_args = (ip, P, *kkt_point(problem, sol, P))
        # untimed: warms both up and checks the point is what a solve certified
        if not _verify(problem, verify_args):
            raise ValueError(f"physical_floor: a solution of task {task.pose} fails verification")
        z = _kkt(*kkt_args)
        if not np.all(np.isfinite(z)):
            raise ValueError(f"physical_floor: the KKT solve at the optimum of task {task.pose} is not finite")
        size = z.size
        best_v = best_k = np.inf
        for _ in range(repeat):
            t0 = clock()
            _verify(problem, verify_args)
            t1 = clock()
            _kkt(*kkt_args)
            t2 = clock()
            best_v, best_k = min(best_v, t1 - t0), min(best_k, t2 - t1)
        verify_times.append(best_v)
        kkt_times.append(best_k)
    a, b = np.array(verify_times), np.array(kkt_times)
    return {
        "n": len(solutions),
        "repeat": int(repeat),
        "verify_s": float(np.median(a)),
        "kkt_s": float(np.median(b)),
        "total_s": float(np.median(a + b)),
        "verify_times_s": a.tolist(),
        "kkt_times_s": b.tolist(),
        "kkt_size": int(size),
        "fast_verifier": _fast_verifier(problem),
    }


def _verify(problem, args) -> bool:
    """(a): the verification of ``HoverProblem._finish`` (``verify_point`` with the task's pose and axes)."""
    return problem.verify_point(*args).ok


def _kkt(ip, P, x, y, v, s, mu) -> np.ndarray:
    """(b): the interior point's Newton system at (x, y, v, s, mu), assembled in one call and solved."""
    M, rhs = ip.assemble(x, P, y, v, s, mu)[:2]
    return np.linalg.solve(M, rhs)


def _fast_verifier(problem) -> bool:
    """Whether verification runs the C++ kernel for this problem's model."""
    return has_fast_verifier(problem.numeric)
