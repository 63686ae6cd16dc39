"""Warm-vs-cold solve benchmark over a task suite.

Every task is solved from every start with every solver, interleaved task by task, so that
machine drift hits all starts alike. Times are wall-clock per solve and include whatever the
start needs (a multistart's time is the sum of its solves). With ``repeat`` > 1 each single
solve (not a multistart or a fallback) is run that many times and its time is the fastest run, as ``timeit``
reports: the solves are deterministic (the row says ``repeat_consistent``: every run gave the
same status, iterations and objective), so the spread is the machine's, not the method's. A
solve that raises is recorded as status ``error`` and the run goes on.

Starts: ``cold`` (the plain cold start of :meth:`HoverProblem.solve`, one solve), ``policy`` and
``nearest`` (the learned starts), ``multistart`` (the best of ``multistart_k`` random starts), and
``fallback``: :func:`~uvms_gym.optim.multistart.find_configuration` without a policy, what the
commands use to find a start configuration (the geometric cold start, then the first of
``multistart_k`` seeded random starts that solves). A fallback row's ``route`` is the start that
produced it ("cold" or "multistart"; with solver ``auto`` its path is in the message), so the
summary's ``routes`` give the fallback's share and cost.

Output schema (``run_benchmark`` and ``uvms-gym benchmark --json OUT``)::

    {"results": [{"task": int, "start": str, "solver": str, "success": bool, "status": str,
                  "iterations": int, "solve_time_s": float, "objective": float,
                  "max_violation": float | null, "eta": [6], "q": [n], "lam": [2],
                  "message": str, "proven_infeasible": bool, "route": str}, ...],
     "summary": {"<start>/<solver>": {"n": int, "success_rate": float,
                 "solvable_success_rate": float | null, "median_iterations": float, "p90_iterations": float,
                 "median_time_s": float, "p90_time_s": float,
                 "median_gap": float, "within_1pct": float}, ...},
     "meta": {"n_tasks": int, "starts": [...], "solvers": [...], "multistart_k": int,
              "seed": int, "workers": int, "repeat": int, "spec": str, "machine": str}}

``floor`` (only when computed: by default when ``solvers`` include ``auto``) is the physical floor
of :mod:`uvms_gym.eval.floor` (one verification plus one KKT solve at the optimum) over the
optima of the successful rows of one start/solver pair, ``source``: ``policy/auto``, else the
first other ``<start>/auto`` with a success, else (``floor=True`` without ``auto``) the first pair
with one. Those tasks are solved again in the calling process after the timed runs (the solves
are deterministic) to get their optima with multipliers; the floor's keys are
:func:`~uvms_gym.eval.floor.physical_floor`'s plus ``source`` and ``tasks`` (their indices)::

    "floor": {"source": str, "tasks": [int], "n": int, "repeat": int, "verify_s": float,
              "kkt_s": float, "total_s": float, "verify_times_s": [n], "kkt_times_s": [n],
              "kkt_size": int, "fast_verifier": bool}

An interrupted run's checkpoint (``checkpoint=``; ``uvms-gym benchmark`` writes it to its ``--json``
file as it goes) has the same schema over the tasks finished so far, plus ``"partial": true`` and
``"tasks_done": int``, and no floor.

``solvable_success_rate`` is the success rate on the tasks that some start solved.
``median_gap`` is the median relative objective gap to the best verified objective any start
found for that task (successful solves only); ``within_1pct`` the fraction of tasks whose
start/solver pair succeeded within 1% of that best.
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable, Sequence

import numpy as np

from ..errors import UserInputError
from ..optim import HoverProblem
from ..optim.auto import route
from ..optim.multistart import best_of, find_configuration
from ..optim.solvers import SOLVERS
from ..parallel import chunked, run_jobs
from ..spec import DEFAULT_SPEC, UVMSSpec, load_spec, spec_hash
from ..tasks import Task

__all__ = ["STARTS", "run_benchmark", "summarize"]

STARTS = ("cold", "policy", "nearest", "multistart", "fallback")

_PROBLEMS: dict = {}


def _problem(spec: UVMSSpec, solver_kwargs: tuple, providers: dict | None = None) -> HoverProblem:
    """One problem per spec content, solver settings and policy (cached per worker process)."""
    # (providers by their card's hash: each job carries its own unpickled copy)
    tokens = tuple(
        sorted((k, (getattr(v, "card", None) or {}).get("card_sha256", id(v))) for k, v in (providers or {}).items())
    )
    key = (spec_hash(spec), solver_kwargs, tokens)
    if key not in _PROBLEMS:
        _PROBLEMS[key] = HoverProblem(spec, **dict(solver_kwargs))
        _PROBLEMS[key].providers.update(providers or {})
    return _PROBLEMS[key]


def _row(index: int, start: str, solver: str, sol, elapsed: float) -> dict:
    d = sol.to_dict()
    # solver "auto": the path that produced the row ("interior", "ipopt", ...); "fallback": the start
    # that did (find_configuration's "cold" or "multistart", auto's path then in the message)
    path = sol.route if start == "fallback" else route(sol)
    return {
        "task": index,
        "start": start,
        "solver": solver,
        "success": d["success"],
        "status": d["status"],
        "iterations": d["iterations"],
        "solve_time_s": elapsed,
        "objective": d["objective"],
        "max_violation": d["max_violation"],
        "eta": d["eta"],
        "q": d["q"],
        "lam": d["lam"],
        "message": d["message"],
        "proven_infeasible": d["proven_infeasible"],
        "route": path,
    }


def _solve_one(problem: HoverProblem, task: Task, start: str, solver: str, k: int, seed: int, index: int):
    kwargs = dict(w=task.w, force_axis=task.force_axis, moment_axis=task.moment_axis, solver=solver)
    if start in ("cold", "policy", "nearest"):  # policy inference / neighbour lookup is inside solve's time
        return problem.solve(task.pose, start=start, **kwargs), 1
    if start == "multistart":
        rng = np.random.default_rng([seed, index])
        best, sols = best_of(problem, task.pose, [problem.random_start(task.pose, rng) for _ in range(k)], **kwargs)
        best.iterations = sum(s.iterations for s in sols)  # a multistart costs all its solves
        return best, k
    if start == "fallback":  # the geometric cold start, then up to k seeded random starts (no policy)
        kwargs.pop("w")
        return find_configuration(problem, task.pose, w=task.w, k=k, seed=(seed, index), **kwargs), 1
    raise UserInputError(f"start: expected one of {STARTS}, got {start!r}")


def _outcome(sol) -> tuple:
    """What a repeated solve must reproduce."""
    return sol.status, sol.iterations, sol.objective


def _run_chunk(args) -> list[dict]:
    spec, indexed_tasks, starts, solvers, k, seed, problem_kwargs, repeat, providers = args
    problem = _problem(spec, problem_kwargs, providers)
    rows = []
    for index, task in indexed_tasks:
        for start in starts:
            for solver in solvers:
                t0 = time.perf_counter()
                try:
                    sol, _ = _solve_one(problem, task, start, solver, k, seed, index)
                    elapsed, same = time.perf_counter() - t0, True
                    for _ in range(repeat - 1 if start not in ("multistart", "fallback") else 0):
                        t0 = time.perf_counter()
                        again, _ = _solve_one(problem, task, start, solver, k, seed, index)
                        elapsed = min(elapsed, time.perf_counter() - t0)
                        same &= _outcome(again) == _outcome(sol)
                    rows.append(_row(index, start, solver, sol, elapsed) | {"repeat_consistent": same})
                except Exception as exc:  # recorded, the run goes on
                    rows.append(
                        {
                            "task": index,
                            "start": start,
                            "solver": solver,
                            "success": False,
                            "status": "error",
                            "iterations": 0,
                            "solve_time_s": time.perf_counter() - t0,
                            "objective": 0.0,
                            "max_violation": None,
                            "eta": None,
                            "q": None,
                            "lam": None,
                            "message": f"{type(exc).__name__}: {exc}",
                        }
                    )
    return rows


def run_benchmark(
    tasks: Sequence[Task],
    starts: Sequence[str] = ("cold",),
    solvers: Sequence[str] = ("ipopt",),
    spec: str = DEFAULT_SPEC,
    workers: int = 1,
    multistart_k: int = 8,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
    compiled: bool = False,
    repeat: int = 1,
    policy: str | None = None,
    backend: str = "process",
    ray_address: str | None = None,
    scene="valve_panel",
    floor: bool | None = None,
    checkpoint: Callable[[dict], None] | None = None,
    checkpoint_every_s: float = 5.0,
) -> dict:
    """Solve every task from every start with every solver; see the module docstring for the schema.

    ``compiled``: IPOPT on the compiled NLP (``HoverProblem(compiled=True)``). ``repeat``: runs per
    single solve, the fastest timed (module docstring). ``policy``: a trained policy's path for
    the ``policy`` and ``nearest`` starts (default: the shipped one for ``spec``; either is refused
    if trained for another spec). ``backend``: ``"process"`` or ``"ray"`` (``ray_address`` or
    ``RAY_ADDRESS``, else a local cluster of ``workers`` CPUs; tasks retried on worker failure).
    ``floor``: add the physical floor (module docstring); default: when ``solvers`` include ``auto``.
    ``checkpoint``: called with the results of the tasks finished so far (the same schema, marked
    ``"partial": true`` with ``"tasks_done"``) at most every ``checkpoint_every_s`` seconds and once
    more when the run is interrupted (KeyboardInterrupt, which then propagates).
    """
    from ..scene import get_scene

    scene_obj = get_scene(scene)  # a name, a TOML file or a Scene

    if not (isinstance(repeat, int | np.integer) and repeat >= 1):
        raise UserInputError(f"repeat: expected a positive integer, got {repeat!r}")
    for name, value in (("workers", workers), ("multistart_k", multistart_k)):  # (k = 0: every row an error)
        if not (isinstance(value, int | np.integer) and not isinstance(value, bool) and value >= 1):
            raise UserInputError(f"{name}: expected a positive integer, got {value!r}")
    for s in starts:
        if s not in STARTS:
            raise UserInputError(f"starts: unknown start {s!r} (expected some of {STARTS})")
    for s in solvers:
        if s not in SOLVERS:
            raise UserInputError(f"solvers: unknown solver {s!r} (expected some of {SOLVERS})")
    spec_obj = spec if isinstance(spec, UVMSSpec) else load_spec(spec)  # fail early on a bad spec
    providers = {}
    if policy is not None:  # loaded (and checked against the spec) here, shipped to the workers
        from ..policies import NearestNeighbourStart, WarmStart

        if "policy" in starts:
            providers["policy"] = WarmStart.load(policy, spec=spec_obj)
        if "nearest" in starts:
            providers["nearest"] = NearestNeighbourStart.load(policy, spec=spec_obj)
    indexed = list(enumerate(tasks))
    problem_kwargs = (("compiled", bool(compiled)), ("scene", scene_obj))
    chunk = max(1, min(8, len(indexed) // max(1, 4 * workers) or 1))
    jobs = [
        (
            spec_obj,
            items,
            tuple(starts),
            tuple(solvers),
            multistart_k,
            seed,
            problem_kwargs,
            int(repeat),
            providers,
        )
        for items in chunked(indexed, chunk)
    ]
    meta = {
        "n_tasks": len(indexed),
        "starts": list(starts),
        "solvers": list(solvers),
        "multistart_k": multistart_k,
        "seed": seed,
        "workers": workers,
        "repeat": int(repeat),
        "spec": spec if isinstance(spec, str) else spec_obj.name,
        "spec_hash": spec_hash(spec_obj),
        "policy": None if policy is None else str(policy),
        "backend": backend,
        "compiled": bool(compiled),
        "scene": None if scene_obj is None else scene_obj.to_dict(),
        "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.python_implementation()} {platform.python_version()}",
    }
    rows = _collect(
        # (the warm-up, a chunk of no tasks, builds each worker's problem before any timed solve)
        run_jobs(
            _run_chunk, jobs, workers, backend, ray_address, warmup=(jobs[0][0], [], *jobs[0][2:]) if jobs else None
        ),
        progress,
        checkpoint,
        checkpoint_every_s,
        lambda rows: _results(rows, starts, solvers, meta, partial=True),
    )
    out = _results(rows, starts, solvers, meta)
    if ("auto" in solvers) if floor is None else floor:  # after the timed runs, never inside them
        problem = _problem(spec_obj, problem_kwargs, providers)
        found = _floor(problem, out["results"], indexed, starts, solvers, multistart_k, seed)
        if found is not None:
            out["floor"] = found
    return out


def _collect(chunks, progress, checkpoint, every_s: float, partial: Callable[[list], dict]) -> list[dict]:
    """The rows of every finished chunk; ``progress(tasks)`` after each, ``checkpoint(partial(rows))`` at
    most every ``every_s`` seconds and when interrupted (the KeyboardInterrupt then propagates)."""
    rows: list[dict] = []
    last = -math.inf  # (the first chunk is written at once)
    try:
        for chunk_rows in chunks:
            rows += chunk_rows
            if progress:
                progress(len({r["task"] for r in chunk_rows}))
            if checkpoint and time.monotonic() - last >= every_s:
                checkpoint(partial(rows))
                last = time.monotonic()
    except KeyboardInterrupt:
        if checkpoint:
            checkpoint(partial(rows))
        raise
    return rows


def _results(rows: list[dict], starts, solvers, meta: dict, partial: bool = False) -> dict:
    """The output of the rows so far (sorted by task, start, solver); ``partial``: marked as such,
    with the number of tasks done."""
    rows = sorted(rows, key=lambda r: (r["task"], starts.index(r["start"]), solvers.index(r["solver"])))
    out: dict = {"results": rows, "summary": summarize(rows), "meta": dict(meta)}
    if partial:
        out["partial"] = True
        out["tasks_done"] = len({r["task"] for r in rows})
    return out


def _floor_source(rows: list[dict], starts: Sequence[str], solvers: Sequence[str]) -> str | None:
    """The start/solver pair whose optima the floor is measured on (module docstring), or None."""
    ok = {f"{r['start']}/{r['solver']}" for r in rows if r["success"]}
    keys = ["policy/auto"] + [f"{s}/auto" for s in starts]
    if "auto" not in solvers:
        keys += [f"{s}/{v}" for s in starts for v in solvers]
    return next((k for k in keys if k in ok), None)


def _floor(problem, rows, indexed, starts, solvers, k: int, seed: int) -> dict | None:
    """The physical floor on the optima of the source pair's successful rows, solved again here."""
    from .floor import physical_floor

    key = _floor_source(rows, starts, solvers)
    if key is None:
        return None
    start, solver = key.split("/")
    sols, tasks, which = [], [], []
    for r in rows:
        if r["success"] and (r["start"], r["solver"]) == (start, solver):
            task = indexed[r["task"]][1]
            sol, _ = _solve_one(problem, task, start, solver, k, seed, r["task"])
            if sol.success:
                sols.append(sol)
                tasks.append(task)
                which.append(r["task"])
    if not sols:
        return None
    return {"source": key, "tasks": which} | physical_floor(problem, sols, tasks)


def summarize(rows: list[dict]) -> dict:
    """Per start/solver: success rate, iteration and time quantiles, objective gap to the best found."""
    best: dict[int, float] = {}
    for r in rows:
        if r["success"]:
            best[r["task"]] = max(best.get(r["task"], -np.inf), r["objective"])
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(f"{r['start']}/{r['solver']}", []).append(r)
    summary = {}
    for key, rs in groups.items():
        ok = [r for r in rs if r["success"]]
        its = np.array([r["iterations"] for r in rs], float)
        times = np.array([r["solve_time_s"] for r in rs], float)
        gaps = np.array([(best[r["task"]] - r["objective"]) / max(abs(best[r["task"]]), 1e-9) for r in ok])
        solvable = [r for r in rs if r["task"] in best]
        feasible = [r for r in rs if not r.get("proven_infeasible")]
        summary[key] = {
            "n": len(rs),
            "success_rate": len(ok) / len(rs),
            # among the tasks some start solved (the others may be infeasible: nothing found them feasible)
            "solvable_success_rate": (sum(r["success"] for r in solvable) / len(solvable)) if solvable else None,
            # proven infeasible before solving (uvms_gym.optim.reach, seabed depth): no start can solve them
            "proven_infeasible": len(rs) - len(feasible),
            "feasible_success_rate": (sum(r["success"] for r in feasible) / len(feasible)) if feasible else None,
            "median_iterations": float(np.median(its)),
            "p90_iterations": float(np.percentile(its, 90)),
            "median_time_s": float(np.median(times)),
            "p90_time_s": float(np.percentile(times, 90)),
            "median_gap": float(np.median(gaps)) if len(gaps) else None,
            "within_1pct": float(np.sum(gaps <= 0.01) / len(rs)),
        }
        summary[key] |= _routes_and_histograms(rs, its, times)
    return summary


ITERATION_BINS = (0, 5, 10, 15, 20, 30, 50, 100)  # histogram left edges (iterations); the last bin is open
TIME_BINS_MS = (0, 0.5, 1, 2, 5, 10, 20, 50)  # histogram left edges (ms); the last bin is open


def _routes_and_histograms(rs: list[dict], its: np.ndarray, times: np.ndarray) -> dict:
    """Per route (an ``auto`` row's path: certified by the fast path or a fallback) its count, success
    and median time; and the iterations / time histograms of the group."""
    routes: dict[str, dict] = {}
    for name in sorted({r.get("route") or "" for r in rs} - {""}):
        sel = [r for r in rs if r.get("route") == name]
        routes[name] = {
            "n": len(sel),
            "success": sum(r["success"] for r in sel),
            "median_time_s": float(np.median([r["solve_time_s"] for r in sel])),
        }
    return {
        "routes": routes,
        "iterations_histogram": {"edges": list(ITERATION_BINS), "counts": _counts(its, ITERATION_BINS)},
        "time_histogram_ms": {"edges": list(TIME_BINS_MS), "counts": _counts(1e3 * times, TIME_BINS_MS)},
    }


def _counts(values: np.ndarray, edges: tuple) -> list[int]:
    return np.histogram(values, [*edges, np.inf])[0].tolist()
