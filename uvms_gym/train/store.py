"""The expert dataset store: JSON-lines files of solved tasks, their locks, atomic writes, and the
checks of every row and of the settings that produced it.

Each line: ``{"index", "task": {...}, "success", "objective", "x", "lam_x", "lam_g", "eta", "q",
"lam", "thrust", "n_starts", "n_success", "time_s", "format", "settings": {...}}``.

``settings`` records what produced the row: ``made_by`` (``dataset``, ``dataset-merge`` or
``dataset-relabel``), the spec's name and :func:`~uvms_gym.spec.spec_hash`, the task
``distribution`` (``"default"`` or a distribution file's ``[tasks]`` table), the ``scene`` when it
is not the default valve panel (its fields), ``seed`` and ``n`` (a seeded sample's tasks depend on
``n``), and for ``dataset`` the ``multistart_k``, ``with_policy`` and the ``policy`` card's
SHA-256. A file holds rows of one set of settings only, and every row's task must be task
``index`` of that seeded sample (:class:`DatasetError` otherwise). Lines that are not rows (torn by
a crash, ``null``, ``[1]``, a bad index) are skipped with a :class:`DatasetWarning` naming the
line. Dataset files are read through :func:`uvms_gym.fileio.read_bytes` (regular files only, at
most ``MAX_DATASET_BYTES``), and rewritten files are written atomically
(:func:`uvms_gym.fileio.atomic_open`: a temporary file no one can plant a link for).

An output file is locked (``fcntl.flock``) while it is written: a second run on the same file is
refused. The lock lives exactly as long as the process that took it: pool workers of
:func:`uvms_gym.parallel.run_jobs` drop their inherited copy of the locked descriptor
(:func:`~uvms_gym.parallel.kept_from_workers`) and die with their parent. A lock still held
although the process that took it is gone (orphans of an older version) is taken over with a
warning: the file is copied to a new inode, which the orphans do not hold.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import stat
import sys
import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path

from ..errors import UserInputError
from ..fileio import MAX_DATASET_BYTES, atomic_open, read_bytes
from ..parallel import kept_from_workers
from ..scene import SceneError, scene_from_dict
from ..tasks import TaskFileError, get_distribution, parse_tasks, sample_tasks
from ..validation import is_int

try:
    import fcntl
except ImportError:  # pragma: no cover  (Windows: no advisory locks; runs are not protected)
    fcntl = None

__all__ = [
    "FORMAT",
    "TASK_KEYS",
    "DatasetError",
    "DatasetWarning",
    "differences",
    "load_dataset",
    "locked",
    "read_rows",
    "warn_line",
    "warnings_to_stderr",
    "write_rows_atomically",
]

FORMAT = "uvms_gym.dataset/2"
_MADE_BY = ("dataset", "dataset-merge", "dataset-relabel")
# The settings that fix the tasks and the model: rows may only be compared or merged when equal.
TASK_KEYS = ("spec", "spec_hash", "distribution", "scene", "seed", "n")

_JSON_TYPES = {
    int: "a number",
    float: "a number",
    str: "a string",
    list: "an array",
    bool: "a boolean",
    type(None): "null",
}


class DatasetError(UserInputError):
    """A dataset file cannot be used as asked (other settings, mixed rows, locked, old format)."""


class DatasetWarning(UserWarning):
    """A line of a dataset file was skipped (not a row, or a damaged one); the message names the line."""


# ------------------------------------------------------------------------------ provenance
def _show(key: str, value) -> str:
    if isinstance(value, str) and len(value) == 64 and key in ("spec_hash", "policy"):
        return value[:12]
    return json.dumps(value) if isinstance(value, (str, dict, list)) or value is None else str(value)


def differences(old: dict, new: dict, keys: Iterable[str] | None = None) -> str:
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
        if not is_int(s.get(key)) or s[key] < 0:
            return f"settings.{key} must be a non-negative integer, got {s.get(key)!r}"
    if s["made_by"] == "dataset":
        if not is_int(s.get("multistart_k")) or s["multistart_k"] < 0:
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
        if not is_int(row.get(key)) or row[key] < 0:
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


def warn_line(path: Path, lineno: int, problem: str, stacklevel: int = 4) -> None:
    """Warn (:class:`DatasetWarning`) that line ``lineno`` of ``path`` is skipped, and why.

    ``stacklevel`` 4 points at the caller of the public function that read the file.
    """
    warnings.warn(f"{path} line {lineno}: {problem}; skipped", DatasetWarning, stacklevel=stacklevel)


def _parse_line(path: Path, lineno: int, line: bytes, prefix: str) -> dict | None:
    """The row on line ``lineno``, or None (with a warning) when the line is not a usable row.

    Raises:
        DatasetError: a row without provenance (an older file) or of an unknown format.
    """
    try:
        row = json.loads(line.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        warn_line(path, lineno, "not valid JSON (a line torn by a crash?)", stacklevel=5)
        return None
    if not isinstance(row, dict):
        warn_line(
            path, lineno, f"expected a JSON object, got {_JSON_TYPES.get(type(row), type(row).__name__)}", stacklevel=5
        )
        return None
    index = row.get("index")
    if not is_int(index) or index < 0:
        warn_line(path, lineno, f"'index' must be a non-negative integer, got {index!r}", stacklevel=5)
        return None
    if "format" not in row and "settings" not in row:
        raise DatasetError(
            f"{prefix}{path} line {lineno}: a row without 'format' and 'settings' (written by an older "
            "uvms_gym, which did not record what produced it): regenerate it, or pass --out a new file"
        )
    if row.get("format") != FORMAT:
        raise DatasetError(f"{prefix}{path} line {lineno}: unknown format {row.get('format')!r} (expected {FORMAT!r})")
    problem = _settings_problem(row.get("settings")) or _row_problem(row)
    if problem:
        warn_line(path, lineno, problem, stacklevel=5)
        return None
    return row


def _check_one_run(rows: list[tuple[int, dict]], path: Path, prefix: str) -> None:
    """Refuse rows of different settings, and a task index twice."""
    first_line, first = rows[0][0], rows[0][1]["settings"]
    seen: dict[int, int] = {}
    for lineno, row in rows:
        if row["settings"] != first:
            diff = differences(first, row["settings"], keys=list(dict.fromkeys([*first, *row["settings"]])))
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


def _check_tasks(rows: list[tuple[int, dict]], path: Path, prefix: str) -> None:
    """Refuse a row whose task is not task ``index`` of the seeded sample its settings name."""
    first = rows[0][1]["settings"]
    try:
        expected = sample_tasks(first["n"], seed=first["seed"], distribution=first["distribution"])
    except ValueError as exc:
        raise DatasetError(f"{prefix}{path}: {exc}") from None
    for lineno, row in rows:
        i = row["index"]
        if i >= len(expected) or row["task"] != expected[i].to_dict():
            raise DatasetError(
                f"{prefix}{path} line {lineno}: task {i} is not task {i} of the "
                f"{get_distribution(first['distribution']).name!r} sample with seed={first['seed']}, n={first['n']} "
                "its settings name (edited, or made by other code): regenerate it, or pass --out a new file"
            )


def read_rows(path: Path, what: str) -> list[tuple[int, dict]]:
    """(line number, row) for the usable rows of ``path``; other lines skipped with a warning.

    ``what``: the command, prefixed to the messages ("" for none).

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
        row = _parse_line(path, lineno, line, prefix)
        if row is not None:
            rows.append((lineno, row))
    if not rows:
        return rows
    _check_one_run(rows, path, prefix)
    _check_tasks(rows, path, prefix)
    return rows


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
def locked(path: Path, what: str) -> Iterator:
    """Hold an exclusive lock on ``path`` (created if missing, never truncated); refuse if held.

    A lock whose taker is gone (:func:`_stale_holder`) is taken over with a :class:`DatasetWarning`.
    The descriptor is kept from pool workers (:func:`~uvms_gym.parallel.kept_from_workers`): they drop their copies.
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
    try:
        with kept_from_workers(fh.fileno()):
            yield fh
    finally:
        fh.close()


def write_rows_atomically(rows: list[dict], out: Path, what: str, inputs: list[Path]) -> None:
    """Write ``rows`` to ``out`` under its lock, through :func:`~uvms_gym.fileio.atomic_open` (a
    ``mkstemp`` file in ``out``'s directory: no half-written output, no planted symlink followed)."""
    for p in inputs:
        if out.exists() and out.resolve() == p.resolve():
            raise DatasetError(f"{what}: --out {out} is one of the inputs: pass --out a new file")
    with locked(out, what), atomic_open(out, "w") as fh:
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


# ------------------------------------------------------------------------------ files
def load_dataset(path: str | Path, successful_only: bool = True) -> list[dict]:
    """Read a dataset file, sorted by task index.

    Lines that are not rows are skipped with a :class:`DatasetWarning` naming the line.

    Raises:
        DatasetError: the file is missing, older (no provenance), mixes rows of different
            settings, holds a task twice, or a row's task is not the one its settings name.
    """
    rows = [row for _, row in read_rows(Path(path), "")]
    rows.sort(key=lambda r: r["index"])
    return [r for r in rows if r["success"]] if successful_only else rows
