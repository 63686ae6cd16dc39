"""Expert labelling: tasks of the default distribution, each solved exactly by a multistart.

Every task is solved from the cold start and from K seeded random starts; the best verified
optimum is kept with its multipliers. Results are appended to a JSON-lines file of
:mod:`uvms_gym.train.store` (its row format, provenance settings and lock) as they finish, so a
crash loses at most the tasks in flight, and a rerun with the same arguments resumes. The tasks
are solved in chunks by :func:`uvms_gym.parallel.run_jobs` (a process pool or Ray).

A resume with other settings, a merge of other specs or tasks, and a relabelling with another spec
are refused (:class:`~uvms_gym.train.store.DatasetError`). A merge or a relabelling keeps a row
that claims an optimum only once its ``x`` passes the independent verification
(:mod:`uvms_gym.optim.verify`) at its task and its objective is recomputed from it: a forged row is
dropped with a warning naming its line.

Every row is a deterministic function of (settings, index) (random starts seeded by task index), so
both backends give the same rows; a chunk's rows are written only once it has returned, so a
retried chunk writes its rows once.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np

from ..errors import UserInputError
from ..models.pinocchio_model import PinocchioModel
from ..optim import HoverProblem
from ..optim.multistart import best_of
from ..optim.verify import TOLERANCE, verify_configuration
from ..parallel import check_backend, check_workers, chunked, run_jobs
from ..scene import VALVE_PANEL, Scene, get_scene, scene_from_dict
from ..spec import DEFAULT_SPEC, UVMSSpec, load_spec, spec_hash
from ..statics import wrench_norm
from ..tasks import Task, TaskDistribution, distribution_setting, get_distribution, parse_tasks, sample_tasks
from ..validation import floats
from .store import (
    FORMAT,
    TASK_KEYS,
    DatasetError,
    differences,
    locked,
    read_rows,
    warn_line,
    write_rows_atomically,
)

__all__ = [
    "expert_solve",
    "build_dataset",
    "merge_datasets",
    "relabel_dataset",
]

_PROBLEM: dict = {}


# ------------------------------------------------------------------------------ solving
def _problem(key: str, spec: UVMSSpec, scene: Scene = VALVE_PANEL) -> HoverProblem:
    if (key, scene) not in _PROBLEM:
        _PROBLEM[key, scene] = HoverProblem(spec, scene=scene)
    return _PROBLEM[key, scene]


def expert_solve(problem: HoverProblem, task: Task, k: int, seed: int, index: int, with_policy: bool = False) -> dict:
    """Best verified optimum over the cold start, ``k`` random starts (seeded by task index) and,
    with ``with_policy``, the current policy's start (a DAgger-like relabelling round)."""
    t0 = time.perf_counter()
    rng = np.random.default_rng([seed, index, 7919])
    kwargs = dict(w=task.w, force_axis=task.force_axis, moment_axis=task.moment_axis)
    starts = ["cold"] + (["policy"] if with_policy else []) + [problem.random_start(task.pose, rng) for _ in range(k)]
    best, sols = best_of(problem, task.pose, starts, **kwargs)
    n_success = sum(s.success for s in sols)
    best = best if best.success else None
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
            "x": floats(best.x),
            "lam_x": floats(best.lam_x),
            "lam_g": floats(best.lam_g),
            "eta": floats(best.eta),
            "q": floats(best.q),
            "lam": floats(best.lam),
            "thrust": floats(best.thrust),
        }
    row["time_s"] = time.perf_counter() - t0
    return row


def _work(args) -> list[dict]:
    spec, key, items, k, seed, policy, scene = args
    problem = _problem(key, spec, scene)
    if policy is not None:
        problem.policy = policy
    return [expert_solve(problem, task, k, seed, index, policy is not None) for index, task in items]


def build_dataset(
    n: int,
    seed: int,
    out: str | Path,
    workers: int = 2,
    multistart_k: int = 16,
    spec: str = DEFAULT_SPEC,
    backend: str = "process",
    progress: bool = True,
    with_policy: bool = False,
    distribution: str | Path | TaskDistribution = "default",
    scene: str | Path | Scene = "valve_panel",
    policy: str | Path = "default",
    ray_address: str | None = None,
) -> Path:
    """Solve ``n`` seeded tasks with a multistart and append them to ``out`` (JSON lines), resuming.

    ``distribution`` and ``scene``: names, TOML files or objects. ``with_policy``: also start from
    ``policy`` (``"default"``: the shipped policy for ``spec``; refused if trained for another).
    ``ray_address``: the Ray cluster of ``backend="ray"`` (else ``RAY_ADDRESS``, else a local one).

    Raises:
        DatasetError: ``out`` was made with other settings (the message names them), by an older
            uvms_gym, mixes runs, or is locked by another run.
    """
    check_backend(backend)
    if not (isinstance(multistart_k, int) and not isinstance(multistart_k, bool)) or multistart_k < 0:
        raise UserInputError(f"multistart_k: expected a non-negative integer, got {multistart_k!r}")
    check_workers(workers)
    dist = get_distribution(distribution)
    scene_obj = get_scene(scene)
    if scene_obj is None:
        raise UserInputError("scene: expected a scene name, a TOML file or a Scene, got None")
    tasks = sample_tasks(n, seed=seed, distribution=dist)
    spec_obj = spec if isinstance(spec, UVMSSpec) else load_spec(spec)
    key = spec_hash(spec_obj)
    warm = None
    if with_policy:
        from ..policies import WarmStart

        warm = WarmStart.load(policy, spec=spec_obj)
    settings = {
        "made_by": "dataset",
        "spec": spec_obj.name,
        "spec_hash": key,
        "distribution": distribution_setting(dist),
        **({} if scene_obj == VALVE_PANEL else {"scene": scene_obj.to_dict()}),
        "seed": int(seed),
        "n": int(n),
        "multistart_k": int(multistart_k),
        "with_policy": bool(with_policy),
        "policy": None if warm is None else warm.card.get("card_sha256"),
    }
    out = Path(out)
    with locked(out, "dataset") as fh:
        rows = read_rows(out, "dataset")
        if rows and rows[0][1]["settings"] != settings:
            old = rows[0][1]["settings"]
            if old["made_by"] != "dataset":
                raise DatasetError(
                    f"dataset: {out} was made by {old['made_by']}, not by dataset: pass --out a new file"
                )
            raise DatasetError(
                f"dataset: {out} was made with {differences(old, settings, list(dict.fromkeys([*old, *settings])))} "
                "(rerun with its settings to resume, or pass --out a new file)"
            )
        done = {row["index"] for _, row in rows}
        size = fh.tell()
        if size and os.pread(fh.fileno(), 1, size - 1) != b"\n":
            fh.write(b"\n")  # a torn last line from a crash: end it
        todo = [(i, t) for i, t in enumerate(tasks) if i not in done]
        chunks = [(spec_obj, key, items, multistart_k, seed, warm, scene_obj) for items in chunked(todo, 4)]
        from tqdm import tqdm

        with tqdm(total=len(tasks), initial=len(tasks) - len(todo), disable=not progress, unit="task") as bar:
            for chunk_rows in run_jobs(_work, chunks, workers, backend, ray_address):
                for row in chunk_rows:
                    row |= {"format": FORMAT, "settings": settings}
                    fh.write((json.dumps(row, allow_nan=False) + "\n").encode("utf-8"))
                fh.flush()
                bar.update(len(chunk_rows))
    return out


# ------------------------------------------------------------------------------ verification
# A row's optimum is re-verified with this slack over the solver's tolerance: the C++ and the Python
# checks (optim/verify.py) may differ in the last digits, and an honest row must not be dropped for it.
REVERIFY_TOLERANCE = 10 * TOLERANCE


class _RowVerifier:
    """Re-checks the optimum a row claims, independently of the solver that produced it.

    The dataset's problem is :class:`~uvms_gym.optim.HoverProblem`'s default (l1 norm, thrust
    allocation, roll and pitch held at 0) on the settings' scene, whose decision vector ``x`` is
    ``[eta (6), q (n), lam (2), thrust (p)]``.
    """

    def __init__(self, spec: UVMSSpec, settings: dict):
        self.spec = spec
        self.model = PinocchioModel(spec)
        self.scene = scene_from_dict(settings["scene"]) if "scene" in settings else VALVE_PANEL
        n, p = spec.n_joints, spec.n_thrusters
        self.parts = {
            "eta": slice(0, 6),
            "q": slice(6, 6 + n),
            "lam": slice(6 + n, 8 + n),
            "thrust": slice(8 + n, 8 + n + p),
        }
        self.nx = 8 + n + p

    def problem(self, row: dict) -> str | None:
        """Why the optimum ``row`` claims does not hold (None when it does, or when it claims none)."""
        if not row["success"]:
            return None
        x = np.asarray(row["x"], dtype=float)
        if x.size != self.nx:
            return f"'x' has {x.size} entries, expected {self.nx} for spec {self.spec.name!r}"
        part = {k: x[sl] for k, sl in self.parts.items()}
        for key, value in part.items():
            if row.get(key) is not None and not np.array_equal(np.asarray(row[key], dtype=float), value):
                return f"'{key}' is not the one in its 'x'"
        task = parse_tasks([row["task"]])[0]
        report = verify_configuration(
            self.model,
            part["eta"],
            part["q"],
            part["lam"],
            task.pose,
            thrust=part["thrust"],
            actuators="allocation",
            scene=self.scene,
            force_axis=task.force_axis,
            moment_axis=task.moment_axis,
            fix_roll_pitch=True,
            tolerance=REVERIFY_TOLERANCE,
        )
        if not report.ok:
            return f"claims an optimum, but its 'x' fails the independent verification ({report.worst})"
        objective = wrench_norm(part["lam"], task.w, "l1")
        if abs(objective - row["objective"]) > 1e-9 * max(1.0, abs(objective)):
            return f"claims objective {row['objective']!r}, but its 'x' gives {objective!r}"
        best = row.get("best_objective")
        if best is not None and (
            not isinstance(best, (int, float)) or isinstance(best, bool) or not math.isfinite(best) or best < objective
        ):
            return f"'best_objective' must be a finite number >= the objective, got {best!r}"
        return None


def _read_lines(path: Path, what: str) -> list[tuple[int, dict]]:
    """:func:`~uvms_gym.train.store.read_rows` with the errors prefixed by the command (``what``)."""
    try:
        return read_rows(path, "")
    except DatasetError as exc:
        raise DatasetError(f"{what}: {exc}") from None


def _verified(
    path: Path, rows: list[tuple[int, dict]], what: str, spec: UVMSSpec | None
) -> tuple[list[dict], UVMSSpec | None]:
    """The rows of ``path`` (sorted by index) whose claimed optima re-verify, and the spec they were
    checked with; a row that does not is dropped with a :class:`~uvms_gym.train.store.DatasetWarning` naming its line.

    ``spec``: the spec the file must have been made with (None: the shipped spec its settings name).
    """
    if not rows:
        return [], spec
    settings = rows[0][1]["settings"]
    if spec is None:
        try:
            spec = load_spec(settings["spec"])
        except ValueError:
            raise DatasetError(
                f"{what}: {path} was made with spec {settings['spec']!r}, which is not a shipped spec: "
                "pass the spec it was made with (--spec)"
            ) from None
    key = spec_hash(spec)
    if settings["spec_hash"] != key:
        raise DatasetError(
            f"{what}: {path} was made with "
            f"{differences(settings, {'spec': spec.name, 'spec_hash': key}, ['spec_hash'])}: "
            "pass the spec it was made with (--spec)"
        )
    verifier = _RowVerifier(spec, settings)
    kept = []
    for lineno, row in rows:
        problem = verifier.problem(row)
        if problem:
            warn_line(path, lineno, problem)
            continue
        kept.append(row)
    kept.sort(key=lambda r: r["index"])
    return kept, spec


def _settings_of(rows: list[dict]) -> dict | None:
    return rows[0]["settings"] if rows else None


def merge_datasets(paths: list[str | Path], out: str | Path, spec: str | UVMSSpec | None = None) -> tuple[int, int]:
    """Keep, per task index, the best verified optimum over several datasets of the same tasks.

    Used for relabelling rounds: a second multistart (with the policy's start among its starts)
    can only improve a label. Every row claiming an optimum is verified again first (its ``x``,
    independently, and its objective recomputed); one that fails is dropped with a warning.
    ``spec``: the spec the datasets were made with (None: the shipped spec their settings name).
    Returns (tasks, tasks whose label improved by more than 1 %).

    Raises:
        DatasetError: the datasets were made with different specs or tasks (spec hash,
            distribution, seed or n), with another spec than ``spec``, or ``out`` is one of them
            or locked.
    """
    paths = [Path(p) for p in paths]
    spec_obj = spec if spec is None or isinstance(spec, UVMSSpec) else load_spec(spec)
    read = [(p, _read_lines(p, "dataset-merge")) for p in paths]
    loaded = [(p, [row for _, row in sorted(rows, key=lambda lr: lr[1]["index"])]) for p, rows in read]
    ref = next(((p, _settings_of(rows)) for p, rows in loaded if rows), None)
    sources: list[dict] = []
    for p, rows in loaded:
        s = _settings_of(rows)
        if s is None:
            continue
        if any(s.get(k) != ref[1].get(k) for k in TASK_KEYS):
            raise DatasetError(
                f"dataset-merge: {p} was made with {differences(s, ref[1], TASK_KEYS)} like {ref[0]}: "
                "merge only datasets of the same spec and tasks"
            )
        for src in s.get("sources", [s]):
            if src not in sources:
                sources.append(src)
    loaded = []
    for p, rows in read:  # (same spec and tasks, checked above: now each row's claim)
        kept, spec_obj = _verified(p, rows, "dataset-merge", spec_obj)
        loaded.append((p, kept))
    sets = [{r["index"]: r for r in rows} for _, rows in loaded]
    merged, improved = [], 0
    settings = None if ref is None else {**{k: ref[1][k] for k in TASK_KEYS if k in ref[1]}, "sources": sources}
    if settings is not None:
        settings = {"made_by": "dataset-merge", **settings}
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
        best["settings"] = settings
        if ok and rows[0]["success"] and best["objective"] > 1.01 * rows[0]["objective"]:
            improved += 1
        merged.append(best)
    write_rows_atomically(merged, Path(out), "dataset-merge", paths)
    return len(merged), improved


def relabel_dataset(
    path: str | Path,
    out: str | Path,
    policy="default",
    tol: float = 0.003,
    spec: str | UVMSSpec = DEFAULT_SPEC,
    progress: bool = True,
) -> tuple[int, int]:
    """Prefer labels the policy reaches: re-solve every task from ``policy``'s start and, where the
    verified optimum is within ``tol`` (relative) of the task's label, make it the label.

    The optimal set is not a point (the force can be carried by several arm postures with the
    same wrench margin), so a multistart labels neighbouring tasks with optima from different
    branches, and behaviour cloning then averages between them. Labels from the policy's own
    basin make the target map smooth while costing at most ``tol`` of margin; ``best_objective``
    keeps the best known objective for validation. A row whose claimed optimum does not verify
    again (independently, objective recomputed) is dropped with a warning naming its line.
    Returns (tasks, tasks relabelled).

    Raises:
        DatasetError: ``path`` was made with another spec than ``spec`` (its hash differs), is not
            a usable dataset, or ``out`` is ``path`` or locked.
    """
    from tqdm import tqdm

    from ..policies import WarmStart

    if not 0.0 <= tol < 1.0:
        raise UserInputError(f"tol: expected a relative tolerance in [0, 1), got {tol!r}")
    spec_obj = spec if isinstance(spec, UVMSSpec) else load_spec(spec)
    key = spec_hash(spec_obj)
    lines = _read_lines(Path(path), "dataset-relabel")
    source = lines[0][1]["settings"] if lines else None
    if source is not None and source["spec_hash"] != key:
        raise DatasetError(
            f"dataset-relabel: {path} was made with "
            f"{differences(source, {'spec': spec_obj.name, 'spec_hash': key}, ['spec_hash'])}: "
            "relabel with the spec it was made with (--spec)"
        )
    rows, _ = _verified(Path(path), lines, "dataset-relabel", spec_obj)  # forged rows dropped, with a warning
    scene = scene_from_dict(source["scene"]) if source is not None and "scene" in source else VALVE_PANEL
    problem = HoverProblem(spec_obj, scene=scene)
    problem.policy = policy if isinstance(policy, WarmStart) else WarmStart.load(policy, spec=spec_obj)
    settings = None
    if source is not None:
        settings = {
            "made_by": "dataset-relabel",
            **{k: source[k] for k in TASK_KEYS if k in source},
            "source": {k: v for k, v in source.items() if k != "source"},
            "policy": problem.policy.card.get("card_sha256"),
            "tol": float(tol),
        }
    tasks = parse_tasks([r["task"] for r in rows])
    relabelled, written = 0, []
    for row, task in zip(tqdm(rows, disable=not progress, unit="task"), tasks, strict=True):
        row = dict(row, settings=settings)
        if row["success"]:
            best = row.get("best_objective", row["objective"])
            sol = problem.solve(
                task.pose, start="policy", w=task.w, force_axis=task.force_axis, moment_axis=task.moment_axis
            )
            if sol.success and sol.objective >= (1.0 - tol) * best:
                row |= {
                    "objective": sol.objective,
                    "best_objective": max(best, sol.objective),
                    "x": floats(sol.x),
                    "lam_x": floats(sol.lam_x),
                    "lam_g": floats(sol.lam_g),
                    "eta": floats(sol.eta),
                    "q": floats(sol.q),
                    "lam": floats(sol.lam),
                    "thrust": floats(sol.thrust),
                }
                relabelled += 1
        written.append(row)
    write_rows_atomically(written, Path(out), "dataset-relabel", [Path(path)])
    return len(rows), relabelled
