"""File input and output, the package's bottom layer: bounded reads and atomic writes.

Every file the package reads from a user goes through :func:`read_bytes` (or :func:`read_text`):
only regular files are read (a FIFO or a device such as ``/dev/zero`` is refused before anything
is read, so nothing hangs and nothing fills memory), and no more than a cap of bytes. Every file
it writes goes through :func:`atomic_write`: a temporary file made by ``tempfile.mkstemp`` in the
destination directory (``O_CREAT | O_EXCL``, so a planted symlink is never followed), flushed to
disk, then ``os.replace``-d over the destination, so a reader never sees half a file and an
interrupted write leaves the old one.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from .errors import UserInputError

__all__ = [
    "MAX_CONFIG_BYTES",
    "MAX_TASKS_BYTES",
    "MAX_DATASET_BYTES",
    "MAX_RESULTS_BYTES",
    "read_bytes",
    "read_text",
    "read_json_object",
    "atomic_write",
    "atomic_open",
]

# Caps on what one input file may hold (documented in the README's reliability section).
MAX_CONFIG_BYTES = 4 * 2**20  # a spec, scene, distribution, URDF, hyperparameter file or card
MAX_TASKS_BYTES = 64 * 2**20  # a task file (a task is ~200 bytes: ~300k tasks)
MAX_DATASET_BYTES = 1 * 2**30  # an expert dataset (JSONL; a row is ~2 kB: ~500k rows)
MAX_RESULTS_BYTES = 256 * 2**20  # a benchmark / curves JSON read back by `report`


def _mb(n: int) -> str:
    return f"{n / 2**20:g} MB" if n >= 2**20 else f"{n} bytes"


def read_bytes(
    path: str | os.PathLike, limit: int, what: str = "file", error: type[Exception] = UserInputError
) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them, or ``error`` naming the file.

    The file is opened without blocking (a FIFO opens at once) and checked to be a regular file on
    the open descriptor, so what is checked is what is read. ``what`` names the file's kind in the
    messages ("spec", "task file").
    """
    path = os.fspath(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise error(f"cannot read {what} '{path}': {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{what} '{path}': not a regular file (a device, FIFO or directory is refused)")
        if st.st_size > limit:
            raise error(f"{what} '{path}': {_mb(st.st_size)} exceeds the {_mb(limit)} limit")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        chunks, total = [], 0
        while True:  # read to EOF but never past the cap: the file may grow while it is read
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise error(f"{what} '{path}': more than the {_mb(limit)} limit")
        return b"".join(chunks)
    except OSError as exc:
        raise error(f"cannot read {what} '{path}': {exc.strerror or exc}") from None
    finally:
        os.close(fd)


def read_text(path: str | os.PathLike, limit: int, what: str = "file", error: type[Exception] = UserInputError) -> str:
    """:func:`read_bytes` decoded as UTF-8 (``error`` naming the file if it is not UTF-8)."""
    raw = read_bytes(path, limit, what, error)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} '{os.fspath(path)}': not UTF-8 text (byte {exc.start})") from None


def read_json_object(
    path: str | os.PathLike, limit: int, what: str = "JSON", error: type[Exception] = UserInputError
) -> dict:
    """The JSON object in the regular file ``path`` (:func:`read_text`), or ``error`` naming the file:
    not JSON, nested too deeply to parse, or a JSON value that is not an object."""
    import json

    text = read_text(path, limit, what, error)
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{what} '{os.fspath(path)}': not valid JSON ({exc.msg}, line {exc.lineno})") from None
    except RecursionError:
        raise error(f"{what} '{os.fspath(path)}': JSON nested too deeply") from None
    if not isinstance(value, dict):
        raise error(f"{what} '{os.fspath(path)}': expected a JSON object, got a {type(value).__name__}")
    return value


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike, mode: str = "w", encoding: str | None = "utf-8", permissions: int | None = None
) -> Iterator[IO]:
    """A file object whose contents replace ``path`` atomically when the block ends without error.

    The temporary file is ``tempfile.mkstemp``'s (exclusive creation, never a symlink) in ``path``'s
    own directory, so ``os.replace`` is a rename within one file system. On an exception the
    temporary file is removed and ``path`` is left as it was. The result gets the permissions a
    plain ``open`` would give (0666 less the umask), not mkstemp's 0600, unless ``permissions``
    sets them (the build cache's 0600, whatever the umask). The directory entry is fsynced too,
    so the rename itself survives a crash.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode: expected 'w' or 'wb', got {mode!r}")
    dest = Path(path)
    directory = dest.parent if str(dest.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, mode, encoding=None if mode == "wb" else encoding) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask() if permissions is None else permissions)
        os.replace(tmp, dest)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(directory)


def _fsync_dir(directory: Path) -> None:
    """Flush a directory's entries (a rename into it) to disk; a no-op where directories cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(
    path: str | os.PathLike, data: str | bytes, encoding: str = "utf-8", permissions: int | None = None
) -> Path:
    """Write ``data`` (text or bytes) to ``path`` atomically (see :func:`atomic_open`); returns the path."""
    with atomic_open(path, "wb" if isinstance(data, bytes) else "w", encoding=encoding, permissions=permissions) as fh:
        fh.write(data)
    return Path(path)
