"""Expert data: tasks of the default distribution, each solved exactly by a multistart.

Every task is solved from the cold start and from K seeded random starts; the best verified
optimum is kept with its multipliers. Results are appended to a JSON-lines file as they finish,
so a crash loses at most the tasks in flight, and a rerun with the same arguments resumes.

Each line: ``{"index", "task": {...}, "success", "objective", "x", "lam_x", "lam_g", "eta", "q",
"lam", "thrust", "n_starts", "n_success", "time_s"}``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from ..optim import HoverProblem
from ..spec import load_spec
from ..tasks import Task, parse_tasks, sample_tasks

__all__ = ["expert_solve", "build_dataset", "load_dataset", "merge_datasets", "relabel_dataset"]

_PROBLEM: dict = {}


def _problem(spec_name: str) -> HoverProblem:
    if spec_name not in _PROBLEM:
        _PROBLEM[spec_name] = HoverProblem(load_spec(spec_name))
    return _PROBLEM[spec_name]


def _floats(a) -> list[float] | None:
    return None if a is None else [float(v) for v in np.asarray(a).ravel()]


def expert_solve(problem: HoverProblem, task: Task, k: int, seed: int, index: int, with_policy: bool = False) -> dict:
    """Best verified optimum over the cold start, ``k`` random starts (seeded by task index) and,
    with ``with_policy``, the current policy's start (a DAgger-like relabelling round)."""
    t0 = time.perf_counter()
    rng = np.random.default_rng([seed, index, 7919])
    kwargs = dict(w=task.w, force_axis=task.force_axis, moment_axis=task.moment_axis)
    starts = ["cold"] + (["policy"] if with_policy else []) + [problem.random_start(task.pose, rng) for _ in range(k)]
    best, n_success = None, 0
    for start in starts:
        sol = problem.solve(task.pose, start=start, **kwargs)
        n_success += sol.success
        if sol.success and (best is None or sol.objective > best.objective):
            best = sol
    row = {
        "index": index,
        "task": task.to_dict(),
        "success": best is not None,
        "n_starts": len(starts),
        "n_success": n_success,
    }
    if best is not None:
        row |= {
            "objective": best.objective,
            "x": _floats(best.x),
            "lam_x": _floats(best.lam_x),
            "lam_g": _floats(best.lam_g),
            "eta": _floats(best.eta),
            "q": _floats(best.q),
            "lam": _floats(best.lam),
            "thrust": _floats(best.thrust),
        }
    row["time_s"] = time.perf_counter() - t0
    return row


def _work(args) -> list[dict]:
    spec_name, items, k, seed, with_policy = args
    problem = _problem(spec_name)
    return [expert_solve(problem, task, k, seed, index, with_policy) for index, task in items]


def _done_indices(path: Path) -> set[int]:
    done = set()
    if path.exists():
        with path.open(encoding="utf-8") as fh:
            for line in fh:
                try:
                    done.add(int(json.loads(line)["index"]))
                except (ValueError, KeyError, json.JSONDecodeError):
                    continue  # a torn last line from a crash: that task is redone
    return done


def build_dataset(
    n: int,
    seed: int,
    out: str | Path,
    workers: int = 2,
    multistart_k: int = 16,
    spec: str = "girona500_arm5e",
    backend: str = "process",
    progress: bool = True,
    with_policy: bool = False,
) -> Path:
    """Solve ``n`` seeded tasks with a multistart and append them to ``out`` (JSON lines), resuming."""
    if backend not in ("process", "ray"):
        raise ValueError(f"backend: expected 'process' or 'ray', got {backend!r}")
    load_spec(spec)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = _done_indices(out)
    if out.exists() and out.stat().st_size and not out.read_bytes().endswith(b"\n"):
        with out.open("a", encoding="utf-8") as fh:  # a torn last line from a crash: end it
            fh.write("\n")
    todo = [(i, t) for i, t in enumerate(sample_tasks(n, seed=seed)) if i not in done]
    chunks = [(spec, todo[i : i + 4], multistart_k, seed, with_policy) for i in range(0, len(todo), 4)]
    from tqdm import tqdm

    with (
        out.open("a", encoding="utf-8") as fh,
        tqdm(total=n, initial=n - len(todo), disable=not progress, unit="task") as bar,
    ):
        for rows in _run(chunks, workers, backend):
            for row in rows:
                fh.write(json.dumps(row) + "\n")
            fh.flush()
            bar.update(len(rows))
    return out


def _run(chunks: list, workers: int, backend: str) -> Iterator[list[dict]]:
    if backend == "ray":
        try:
            import ray
        except ImportError:
            raise ValueError("backend 'ray' needs the optional extra: pip install 'uvms-gym[ray]'") from None
        ray.init(ignore_reinit_error=True)
        remote = ray.remote(_work)
        pending = [remote.remote(c) for c in chunks]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
        return
    if workers <= 1:
        for c in chunks:
            yield _work(c)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for fut in as_completed([pool.submit(_work, c) for c in chunks]):
            yield fut.result()


def load_dataset(path: str | Path, successful_only: bool = True) -> list[dict]:
    """Read a dataset file (sorted by task index; torn lines skipped); tasks re-validated."""
    rows = {}
    with Path(path).open(encoding="utf-8") as fh:
        for line in fh:
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            rows[int(row["index"])] = row
    out = [rows[i] for i in sorted(rows)]
    parse_tasks([r["task"] for r in out])
    return [r for r in out if r["success"]] if successful_only else out


def merge_datasets(paths: list[str | Path], out: str | Path) -> tuple[int, int]:
    """Keep, per task index, the best verified optimum over several datasets of the same tasks.

    Used for relabelling rounds: a second multistart (with the policy's start among its starts)
    can only improve a label. Returns (tasks, tasks whose label improved by more than 1 %).
    """
    sets = [{int(r["index"]): r for r in load_dataset(p, successful_only=False)} for p in paths]
    first = sets[0]
    for other in sets[1:]:
        for i, r in other.items():
            if i in first and first[i]["task"] != r["task"]:
                raise ValueError(f"task {i} differs between the datasets: merge only datasets of the same tasks")
    merged, improved = [], 0
    for i in sorted(set().union(*sets)):
        rows = [s[i] for s in sets if i in s]
        ok = [r for r in rows if r["success"]]
        best = ok[0] if ok else rows[0]
        for r in ok[1:]:  # a later dataset replaces a label only when strictly better (ties keep the first)
            if r["objective"] > best["objective"] + 1e-9:
                best = r
        best = dict(best)
        best["n_starts"] = sum(r["n_starts"] for r in rows)
        best["n_success"] = sum(r["n_success"] for r in rows)
        if ok and rows[0]["success"] and best["objective"] > 1.01 * rows[0]["objective"]:
            improved += 1
        merged.append(best)
    with Path(out).open("w", encoding="utf-8") as fh:
        for r in merged:
            fh.write(json.dumps(r) + "\n")
    return len(merged), improved


def relabel_dataset(
    path: str | Path,
    out: str | Path,
    policy="default",
    tol: float = 0.003,
    spec: str = "girona500_arm5e",
    progress: bool = True,
) -> tuple[int, int]:
    """Prefer labels the policy reaches: re-solve every task from ``policy``'s start and, where the
    verified optimum is within ``tol`` (relative) of the task's label, make it the label.

    The optimal set is not a point (the force can be carried by several arm postures with the
    same wrench margin), so a multistart labels neighbouring tasks with optima from different
    branches, and behaviour cloning then averages between them. Labels from the policy's own
    basin make the target map smooth while costing at most ``tol`` of margin; ``best_objective``
    keeps the best known objective for validation. Returns (tasks, tasks relabelled).
    """
    from tqdm import tqdm

    from ..policies import WarmStart

    if not 0.0 <= tol < 1.0:
        raise ValueError(f"tol: expected a relative tolerance in [0, 1), got {tol!r}")
    problem = HoverProblem(load_spec(spec))
    problem.policy = policy if isinstance(policy, WarmStart) else WarmStart.load(policy)
    rows = load_dataset(path, successful_only=False)
    tasks = parse_tasks([r["task"] for r in rows])
    relabelled = 0
    with Path(out).open("w", encoding="utf-8") as fh:
        for row, task in zip(tqdm(rows, disable=not progress, unit="task"), tasks, strict=True):
            row = dict(row)
            if row["success"]:
                best = row.get("best_objective", row["objective"])
                sol = problem.solve(
                    task.pose, start="policy", w=task.w, force_axis=task.force_axis, moment_axis=task.moment_axis
                )
                if sol.success and sol.objective >= (1.0 - tol) * best:
                    row |= {
                        "objective": sol.objective,
                        "best_objective": max(best, sol.objective),
                        "x": _floats(sol.x),
                        "lam_x": _floats(sol.lam_x),
                        "lam_g": _floats(sol.lam_g),
                        "eta": _floats(sol.eta),
                        "q": _floats(sol.q),
                        "lam": _floats(sol.lam),
                        "thrust": _floats(sol.thrust),
                    }
                    relabelled += 1
            fh.write(json.dumps(row) + "\n")
    return len(rows), relabelled
