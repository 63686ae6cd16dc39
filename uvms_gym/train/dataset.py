"""Expert data: tasks of the default distribution, each solved exactly by a multistart.

Every task is solved from the cold start and from K seeded random starts; the best verified
optimum is kept with its multipliers. Results are appended to a JSON-lines file as they finish,
so a crash loses at most the tasks in flight, and a rerun with the same arguments resumes.

Each line: ``{"index", "task": {...}, "success", "objective", "x", "lam_x", "lam_g", "eta", "q",
"lam", "thrust", "n_starts", "n_success", "time_s", "format", "settings": {...}}``.

``settings`` records what produced the row: ``made_by`` (``dataset``, ``dataset-merge`` or
``dataset-relabel``), the spec's name and :func:`spec_hash`, the task ``distribution``
(``"default"`` or a distribution file's ``[tasks]`` table), the ``scene`` when it is not the
default valve panel (its fields), ``seed`` and ``n`` (a seeded sample's tasks depend on ``n``),
and for ``dataset`` the ``multistart_k``, ``with_policy`` and the ``policy`` card's SHA-256. A file holds rows of one set of settings only,
and every row's task must be task ``index`` of that seeded sample: a resume with other settings,
a merge of other specs or tasks, and a relabelling with another spec are refused
(:class:`DatasetError`). Lines that are not rows (torn by a crash, ``null``, ``[1]``, a bad
index) are skipped with a :class:`DatasetWarning` naming the line. A merge or a relabelling keeps
a row that claims an optimum only once its ``x`` passes the independent verification
(:mod:`uvms_gym.optim.verify`) at its task and its objective is recomputed from it: a forged row is
dropped with a warning naming its line. Dataset files are read through :func:`uvms_gym.fileio.read_bytes`
(regular files only, at most ``MAX_DATASET_BYTES``), and merged or relabelled files are written
atomically (:func:`uvms_gym.fileio.atomic_open`: a temporary file no one can plant a link for).

The output file is locked (``fcntl.flock``) while it is written: a second run on the same file is
refused. The lock lives exactly as long as the process that took it: pool workers drop their
inherited copy of the locked descriptor and die with their parent (``PR_SET_PDEATHSIG`` on Linux,
a watchdog on the parent's pid elsewhere), so a ``kill -9`` leaves neither workers nor a lock. A
lock still held although the process that took it is gone (orphans of an older version) is taken
over with a warning: the file is copied to a new inode, which the orphans do not hold.

Backends: ``process`` (a local process pool) and ``ray`` (a Ray cluster: ``ray.init(address=...)``
from ``ray_address`` or ``RAY_ADDRESS``, else a local one with ``workers`` CPUs). Every row is a
deterministic function of (settings, index) (random starts seeded by task index), so both give
the same rows; a Ray task whose worker dies is retried (``max_retries``), and a chunk's rows are
written only once it has returned, so a retried chunk writes its rows once.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import shutil
import signal
import stat
import sys
import threading
import time
import warnings
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from ..fileio import MAX_DATASET_BYTES, atomic_open, read_bytes
from ..models.pinocchio_model import PinocchioModel
from ..optim import HoverProblem
from ..optim.multistart import best_of
from ..optim.verify import TOLERANCE, verify_configuration
from ..scene import VALVE_PANEL, Scene, SceneError, get_scene, scene_from_dict
from ..spec import DEFAULT_SPEC, UVMSSpec, load_spec, spec_hash
from ..statics import wrench_norm
from ..tasks import (
    Task,
    TaskDistribution,
    TaskFileError,
    distribution_setting,
    get_distribution,
    parse_tasks,
    sample_tasks,
)
from ..validation import floats

try:
    import fcntl
except ImportError:  # pragma: no cover  (Windows: no advisory locks; runs are not protected)
    fcntl = None

__all__ = [
    "FORMAT",
    "DatasetError",
    "DatasetWarning",
    "spec_hash",
    "expert_solve",
    "build_dataset",
    "load_dataset",
    "merge_datasets",
    "relabel_dataset",
    "warnings_to_stderr",
]

FORMAT = "uvms_gym.dataset/2"
_MADE_BY = ("dataset", "dataset-merge", "dataset-relabel")
# The settings that fix the tasks and the model: rows may only be compared or merged when equal.
_TASK_KEYS = ("spec", "spec_hash", "distribution", "scene", "seed", "n")
# Ray retries a task whose worker process died this many times (a node lost, a killed worker).
RAY_MAX_RETRIES = 3

_JSON_TYPES = {
    int: "a number",
    float: "a number",
    str: "a string",
    list: "an array",
    bool: "a boolean",
    type(None): "null",
}
_PROBLEM: dict = {}


class DatasetError(ValueError):
    """A dataset file cannot be used as asked (other settings, mixed rows, locked, old format)."""


class DatasetWarning(UserWarning):
    """A line of a dataset file was skipped (not a row, or a damaged one); the message names the line."""


# ------------------------------------------------------------------------------ provenance
def _show(key: str, value) -> str:
    if isinstance(value, str) and len(value) == 64 and key in ("spec_hash", "policy"):
        return value[:12]
    return json.dumps(value) if isinstance(value, (str, dict, list)) or value is None else str(value)


def _differences(old: dict, new: dict, keys=None) -> str:
    """'seed=5, not 6; n=3, not 4' for the keys whose values differ (old = the file's)."""
    parts = []
    for key in keys or new:
        if key == "spec" and old.get("spec_hash") != new.get("spec_hash"):
            continue  # named with the hash
        a, b = old.get(key), new.get(key)
        if a == b:
            continue
        if key == "spec_hash":
            parts.append(
                f"spec_hash={_show(key, a)} (spec {old.get('spec')!r}), not {_show(key, b)} (spec {new.get('spec')!r})"
            )
        else:
            parts.append(f"{key}={_show(key, a)}, not {_show(key, b)}")
    return "; ".join(parts)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _settings_problem(s) -> str | None:
    """Why ``s`` is not a well-formed settings object (None when it is)."""
    if not isinstance(s, dict):
        return f"'settings' must be an object, got {type(s).__name__}"
    if s.get("made_by") not in _MADE_BY:
        return f"settings.made_by must be one of {list(_MADE_BY)}, got {s.get('made_by')!r}"
    for key in ("spec", "spec_hash"):
        if not isinstance(s.get(key), str):
            return f"settings.{key} must be a string, got {s.get(key)!r}"
    if not (s.get("distribution") == "default" or isinstance(s.get("distribution"), dict)):
        return f"settings.distribution must be 'default' or a [tasks] table, got {s.get('distribution')!r:.60}"
    try:
        get_distribution(s["distribution"])
        if "scene" in s:
            scene_from_dict(s["scene"], "settings")
    except (ValueError, SceneError) as exc:
        return f"settings: {str(exc).removeprefix('settings: ')}"
    if len(s["spec_hash"]) != 64:
        return f"settings.spec_hash must be a SHA-256 hex digest, got {s['spec_hash']!r}"
    for key in ("seed", "n"):
        if not _is_int(s.get(key)) or s[key] < 0:
            return f"settings.{key} must be a non-negative integer, got {s.get(key)!r}"
    if s["made_by"] == "dataset":
        if not _is_int(s.get("multistart_k")) or s["multistart_k"] < 0:
            return f"settings.multistart_k must be a non-negative integer, got {s.get('multistart_k')!r}"
        if not isinstance(s.get("with_policy"), bool):
            return f"settings.with_policy must be true or false, got {s.get('with_policy')!r}"
        if s.get("policy") is not None and not isinstance(s.get("policy"), str):
            return f"settings.policy must be a string or null, got {s.get('policy')!r}"
    return None


def _finite_list(v, length=None) -> bool:
    return (
        isinstance(v, list)
        and (length is None or len(v) == length)
        and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
    )


def _row_problem(row: dict) -> str | None:
    """Why a row (with valid index and settings) is damaged (None when it is usable)."""
    try:
        parse_tasks([row.get("task")])
    except TaskFileError as exc:
        return f"bad task ({exc})"
    if not isinstance(row.get("success"), bool):
        return f"'success' must be true or false, got {row.get('success')!r}"
    for key in ("n_starts", "n_success"):
        if not _is_int(row.get(key)) or row[key] < 0:
            return f"'{key}' must be a non-negative integer, got {row.get(key)!r}"
    if row["success"]:
        obj = row.get("objective")
        if not isinstance(obj, (int, float)) or isinstance(obj, bool) or not math.isfinite(obj):
            return f"'objective' must be a finite number, got {obj!r}"
        for key, length in (("eta", 6), ("lam", 2), ("q", None), ("x", None)):
            if not _finite_list(row.get(key), length):
                return f"'{key}' must be a list of finite numbers" + (f" of length {length}" if length else "")
        for key in ("lam_x", "lam_g", "thrust"):
            if row.get(key) is not None and not _finite_list(row[key]):
                return f"'{key}' must be null or a list of finite numbers"
    return None


def _warn(path: Path, lineno: int, problem: str) -> None:
    warnings.warn(f"{path} line {lineno}: {problem}; skipped", DatasetWarning, stacklevel=4)


def _read_rows(path: Path, what: str) -> list[tuple[int, dict]]:
    """(line number, row) for the usable rows of ``path``; other lines skipped with a warning.

    Raises:
        DatasetError: a row without provenance (an older file) or of an unknown format, rows of
            different settings, a task index twice, or a task that is not the one its settings
            and index name.
    """
    prefix = f"{what}: " if what else ""
    rows: list[tuple[int, dict]] = []
    if not path.exists() and not path.is_symlink():
        raise DatasetError(f"{prefix}{path}: no such dataset file")
    raw = read_bytes(path, MAX_DATASET_BYTES, f"{prefix}dataset", DatasetError)
    for lineno, line in enumerate(raw.split(b"\n"), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line.decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError):
            _warn(path, lineno, "not valid JSON (a line torn by a crash?)")
            continue
        if not isinstance(row, dict):
            _warn(path, lineno, f"expected a JSON object, got {_JSON_TYPES.get(type(row), type(row).__name__)}")
            continue
        index = row.get("index")
        if not _is_int(index) or index < 0:
            _warn(path, lineno, f"'index' must be a non-negative integer, got {index!r}")
            continue
        if "format" not in row and "settings" not in row:
            raise DatasetError(
                f"{prefix}{path} line {lineno}: a row without 'format' and 'settings' (written by an older "
                "uvms_gym, which did not record what produced it): regenerate it, or pass --out a new file"
            )
        if row.get("format") != FORMAT:
            raise DatasetError(
                f"{prefix}{path} line {lineno}: unknown format {row.get('format')!r} (expected {FORMAT!r})"
            )
        problem = _settings_problem(row.get("settings")) or _row_problem(row)
        if problem:
            _warn(path, lineno, problem)
            continue
        rows.append((lineno, row))
    if not rows:
        return rows
    first_line, first = rows[0][0], rows[0][1]["settings"]
    seen: dict[int, int] = {}
    for lineno, row in rows:
        if row["settings"] != first:
            diff = _differences(first, row["settings"], keys=list(dict.fromkeys([*first, *row["settings"]])))
            raise DatasetError(
                f"{prefix}{path}: rows of different settings (line {first_line} vs line {lineno}: {diff}); "
                "the file mixes runs: regenerate it, or pass --out a new file"
            )
        i = row["index"]
        if i in seen:
            raise DatasetError(
                f"{prefix}{path}: task {i} appears twice (lines {seen[i]} and {lineno}): regenerate it, "
                "or pass --out a new file"
            )
        seen[i] = lineno
    try:
        expected = sample_tasks(first["n"], seed=first["seed"], distribution=first["distribution"])
    except ValueError as exc:
        raise DatasetError(f"{prefix}{path}: {exc}") from None
    for lineno, row in rows:
        i = row["index"]
        if i >= len(expected) or row["task"] != expected[i].to_dict():
            raise DatasetError(
                f"{prefix}{path} line {lineno}: task {i} is not task {i} of the "
                f"{get_distribution(first['distribution']).name!r} sample with seed={first['seed']}, n={first['n']} its settings name "
                "(edited, or made by other code): regenerate it, or pass --out a new file"
            )
    return rows


_LOCK_FDS: set[int] = set()  # descriptors of the locks this process holds (a forked worker drops its copies)


def _gone(pid: int) -> bool:
    """Whether process ``pid`` no longer runs (a zombie counts as gone: its descriptors are closed)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[1].split()[0] == b"Z"
    except (OSError, IndexError):
        return False


def _stale_holder(fd: int) -> int | None:
    """The pid that took the flock on ``fd``'s file if that process is gone, else None.

    Linux's ``/proc/locks`` names the process that took a ``flock``; when it is gone but the lock
    is still held, descriptors it passed on (orphaned pool workers of an older version) hold it.
    None where this cannot be told (no ``/proc/locks``, no entry, a pid of another namespace).
    """
    st = os.fstat(fd)
    where = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    try:
        with open("/proc/locks", encoding="ascii", errors="replace") as fh:
            lines = fh.read(4 * 2**20).splitlines()
    except OSError:
        return None
    pids = set()
    for line in lines:
        fields = line.split()
        if len(fields) >= 6 and fields[1] == "FLOCK" and fields[5] == where:  # ("->" lines: waiters)
            pids.add(int(fields[4]) if fields[4].isdigit() else 0)
    if len(pids) != 1:
        return None
    pid = pids.pop()
    return pid if pid > 0 and pid != os.getpid() and _gone(pid) else None


def _open_regular(path: Path, what: str) -> int:
    """A read-write append descriptor on ``path`` (created if missing), refused unless a regular file.

    Opened without blocking, so a FIFO planted as the output neither hangs nor is written.
    """
    flags = os.O_RDWR | os.O_APPEND | os.O_CREAT | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as exc:
        raise DatasetError(f"{what}: cannot open {path}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise DatasetError(f"{what}: {path}: not a regular file (a device, FIFO or directory is refused)")
    os.set_blocking(fd, True)
    return fd


@contextlib.contextmanager
def _locked(path: Path, what: str) -> Iterator:
    """Hold an exclusive lock on ``path`` (created if missing, never truncated); refuse if held.

    A lock whose taker is gone (:func:`_stale_holder`) is taken over with a :class:`DatasetWarning`.
    The descriptor is registered in ``_LOCK_FDS`` so that forked pool workers drop their copies.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    for attempt in range(2):
        fh = os.fdopen(_open_regular(path, what), "a+b")
        if fcntl is None:
            break
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _stale_holder(fh.fileno())
            fh.close()
            if holder is None or attempt:
                raise DatasetError(
                    f"{what}: {path} is locked by another running uvms-gym process; wait for it to finish, "
                    "or pass --out a new file"
                ) from None
            warnings.warn(
                f"{what}: {path} was locked by process {holder}, which is gone (processes it left behind hold "
                "the lock); taking the lock over",
                DatasetWarning,
                stacklevel=3,
            )
            with path.open("rb") as src, atomic_open(path, "wb") as dst:  # a new inode, not locked by them
                shutil.copyfileobj(src, dst)
            continue
        if os.fstat(fh.fileno()).st_ino == os.stat(path).st_ino:
            break  # (else the file was replaced meanwhile: lock the new one)
        fh.close()
    else:
        raise DatasetError(f"{what}: {path} was replaced while it was being locked; run again")
    _LOCK_FDS.add(fh.fileno())
    try:
        yield fh
    finally:
        _LOCK_FDS.discard(fh.fileno())
        fh.close()


def _write_rows_atomically(rows: list[dict], out: Path, what: str, inputs: list[Path]) -> None:
    """Write ``rows`` to ``out`` under its lock, through :func:`~uvms_gym.fileio.atomic_open` (a
    ``mkstemp`` file in ``out``'s directory: no half-written output, no planted symlink followed)."""
    for p in inputs:
        if out.exists() and out.resolve() == p.resolve():
            raise DatasetError(f"{what}: --out {out} is one of the inputs: pass --out a new file")
    with _locked(out, what), atomic_open(out, "w") as fh:
        for r in rows:
            fh.write(json.dumps(r, allow_nan=False) + "\n")


@contextlib.contextmanager
def warnings_to_stderr(prefix: str = "warning: ") -> Iterator[None]:
    """Show each :class:`DatasetWarning` as one line on stderr, once (for the command line)."""
    with warnings.catch_warnings():
        warnings.simplefilter("always", DatasetWarning)
        original, seen = warnings.showwarning, set()

        def show(message, category, filename, lineno, file=None, line=None):
            if not issubclass(category, DatasetWarning):
                original(message, category, filename, lineno, file, line)
            elif str(message) not in seen:  # a file read twice warns once
                seen.add(str(message))
                print(f"{prefix}{message}", file=sys.stderr)

        warnings.showwarning = show
        yield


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
    if backend not in ("process", "ray"):
        raise ValueError(f"backend: expected 'process' or 'ray', got {backend!r}")
    if not _is_int(multistart_k) or multistart_k < 0:
        raise ValueError(f"multistart_k: expected a non-negative integer, got {multistart_k!r}")
    _check_workers(workers)
    dist = get_distribution(distribution)
    scene_obj = get_scene(scene)
    if scene_obj is None:
        raise ValueError("scene: expected a scene name, a TOML file or a Scene, got None")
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
    with _locked(out, "dataset") as fh:
        rows = _read_rows(out, "dataset")
        if rows and rows[0][1]["settings"] != settings:
            old = rows[0][1]["settings"]
            if old["made_by"] != "dataset":
                raise DatasetError(
                    f"dataset: {out} was made by {old['made_by']}, not by dataset: pass --out a new file"
                )
            raise DatasetError(
                f"dataset: {out} was made with {_differences(old, settings, list(dict.fromkeys([*old, *settings])))} "
                "(rerun with its settings to resume, or pass --out a new file)"
            )
        done = {row["index"] for _, row in rows}
        size = fh.tell()
        if size and os.pread(fh.fileno(), 1, size - 1) != b"\n":
            fh.write(b"\n")  # a torn last line from a crash: end it
        todo = [(i, t) for i, t in enumerate(tasks) if i not in done]
        chunks = [(spec_obj, key, todo[i : i + 4], multistart_k, seed, warm, scene_obj) for i in range(0, len(todo), 4)]
        from tqdm import tqdm

        with tqdm(total=len(tasks), initial=len(tasks) - len(todo), disable=not progress, unit="task") as bar:
            for chunk_rows in run_jobs(_work, chunks, workers, backend, ray_address):
                for row in chunk_rows:
                    row |= {"format": FORMAT, "settings": settings}
                    fh.write((json.dumps(row, allow_nan=False) + "\n").encode("utf-8"))
                fh.flush()
                bar.update(len(chunk_rows))
    return out


@contextlib.contextmanager
def ray_cluster(address: str | None = None, num_cpus: int = 2) -> Iterator:
    """Ray, connected to the cluster at ``address`` (or ``RAY_ADDRESS``), else to a local cluster of
    ``num_cpus`` CPUs started here and shut down on exit. An already initialised Ray is used as is."""
    try:
        import ray
    except ImportError:
        raise ValueError("backend: 'ray' needs the optional extra: pip install 'uvms-gym[ray]'") from None
    if ray.is_initialized():
        yield ray
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        # address="local": a new cluster, not one a `ray start` on this machine left behind
        ray.init(address="local", num_cpus=max(1, int(num_cpus)), include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()


_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _check_workers(workers) -> None:
    if not (isinstance(workers, (int, np.integer)) and not isinstance(workers, bool)) or workers < 1:
        raise ValueError(f"workers: expected a positive integer, got {workers!r}")


def _watch_parent(parent: int) -> None:
    while True:
        if os.getppid() != parent:  # re-parented: the parent is gone
            os._exit(1)
        time.sleep(0.5)


def _worker_init(parent: int) -> None:
    """Run first in every pool worker: tie its life to its parent's and drop inherited locks.

    A forked worker holds copies of the parent's descriptors, so without this a locked dataset
    stays locked, and the worker burns CPU, after a ``kill -9`` of the parent. The lock copies are
    pointed at ``/dev/null`` (their numbers stay taken, so nothing closes a reused descriptor);
    on Linux the kernel then sends SIGKILL when the parent dies (``PR_SET_PDEATHSIG``), elsewhere
    a daemon thread watches the parent's pid.
    """
    if _LOCK_FDS:
        null = os.open(os.devnull, os.O_RDWR)
        for fd in _LOCK_FDS:
            with contextlib.suppress(OSError):
                os.dup2(null, fd)
        os.close(null)
    tied = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            tied = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            tied = False
    if os.getppid() != parent:  # the parent died before the tie was made
        os._exit(1)
    if not tied:
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="uvms-gym-parent-watch").start()


def run_jobs(fn, jobs: list, workers: int, backend: str, ray_address: str | None = None) -> Iterator:
    """``fn(job)`` for every job, yielded as each finishes: in this process (``workers`` <= 1), a
    process pool whose workers die with this process (:func:`_worker_init`), or Ray tasks retried
    on worker failure (``RAY_MAX_RETRIES``)."""
    if backend not in ("process", "ray"):
        raise ValueError(f"backend: expected 'process' or 'ray', got {backend!r}")
    _check_workers(workers)
    if backend == "ray":
        with ray_cluster(ray_address, workers) as ray:
            remote = ray.remote(max_retries=RAY_MAX_RETRIES)(fn)
            pending = [remote.remote(j) for j in jobs]
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                yield ray.get(ready[0])
        return
    if workers <= 1:
        for j in jobs:
            yield fn(j)
        return
    with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init, initargs=(os.getpid(),)) as pool:
        for fut in as_completed([pool.submit(fn, j) for j in jobs]):
            yield fut.result()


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
    """:func:`_read_rows` with the errors prefixed by the command (``what``)."""
    try:
        return _read_rows(path, "")
    except DatasetError as exc:
        raise DatasetError(f"{what}: {exc}") from None


def _verified(
    path: Path, rows: list[tuple[int, dict]], what: str, spec: UVMSSpec | None
) -> tuple[list[dict], UVMSSpec | None]:
    """The rows of ``path`` (sorted by index) whose claimed optima re-verify, and the spec they were
    checked with; a row that does not is dropped with a :class:`DatasetWarning` naming its line.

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
            f"{_differences(settings, {'spec': spec.name, 'spec_hash': key}, ['spec_hash'])}: "
            "pass the spec it was made with (--spec)"
        )
    verifier = _RowVerifier(spec, settings)
    kept = []
    for lineno, row in rows:
        problem = verifier.problem(row)
        if problem:
            _warn(path, lineno, problem)
            continue
        kept.append(row)
    kept.sort(key=lambda r: r["index"])
    return kept, spec


# ------------------------------------------------------------------------------ files
def load_dataset(path: str | Path, successful_only: bool = True) -> list[dict]:
    """Read a dataset file, sorted by task index.

    Lines that are not rows are skipped with a :class:`DatasetWarning` naming the line.

    Raises:
        DatasetError: the file is missing, older (no provenance), mixes rows of different
            settings, holds a task twice, or a row's task is not the one its settings name.
    """
    rows = [row for _, row in _read_rows(Path(path), "")]
    rows.sort(key=lambda r: r["index"])
    return [r for r in rows if r["success"]] if successful_only else rows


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
        if any(s.get(k) != ref[1].get(k) for k in _TASK_KEYS):
            raise DatasetError(
                f"dataset-merge: {p} was made with {_differences(s, ref[1], _TASK_KEYS)} like {ref[0]}: "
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
    settings = None if ref is None else {**{k: ref[1][k] for k in _TASK_KEYS if k in ref[1]}, "sources": sources}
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
    _write_rows_atomically(merged, Path(out), "dataset-merge", paths)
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
        raise ValueError(f"tol: expected a relative tolerance in [0, 1), got {tol!r}")
    spec_obj = spec if isinstance(spec, UVMSSpec) else load_spec(spec)
    key = spec_hash(spec_obj)
    lines = _read_lines(Path(path), "dataset-relabel")
    source = lines[0][1]["settings"] if lines else None
    if source is not None and source["spec_hash"] != key:
        raise DatasetError(
            f"dataset-relabel: {path} was made with "
            f"{_differences(source, {'spec': spec_obj.name, 'spec_hash': key}, ['spec_hash'])}: "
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
            **{k: source[k] for k in _TASK_KEYS if k in source},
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
    _write_rows_atomically(written, Path(out), "dataset-relabel", [Path(path)])
    return len(rows), relabelled
