"""CasADi functions compiled to C with the system's C compiler, cached on disk, and evaluated on buffers.

CasADi's virtual machine evaluates the tracker's KKT functions in ~15-150 us; the same
functions as generated C take ~4-12 us. :func:`compiled` generates C, compiles it once into a
shared library (kept in ``$UVMS_GYM_CACHE`` or ``~/.cache/uvms_gym/codegen``, keyed by a hash of
the source, so a changed model never loads a stale library) and loads it with
``casadi.external``. Without a C compiler, or with ``UVMS_GYM_CODEGEN=0``, the function is
returned unchanged: results are identical either way, only slower.

The cache heals itself. A library is written atomically (compiled to a temporary file, fsynced,
renamed into place) and then its SHA-256 goes into ``<library>.sha256``. Every cached library is
opened through :func:`open_library` (``ctypes.CDLL``, ``casadi.external``, ``casadi.nlpsol``), which
first checks the content against that record: a truncated or overwritten library, or one without a
record, is never handed to the dynamic loader (a truncated ELF file kills the process with SIGBUS
there). Such a library is rebuilt; if it still does not load, the caller's fallback (CasADi's
virtual machine, the Python checks) is used, with one warning either way.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import casadi as ca
import numpy as np

__all__ = [
    "Buffered",
    "compiled",
    "compiled_nlp",
    "cache_dir",
    "compiler",
    "build_library",
    "library_path",
    "hash_record",
    "check_library",
    "open_library",
    "load_prebuilt",
    "damaged_libraries",
    "discard_library",
    "DamagedLibrary",
    "NOT_BUILT",
]

_log = logging.getLogger(__name__)
FLAGS = ("-O1", "-fPIC", "-shared")  # -O1: ~2x faster code than -O0 at a fraction of -O2's compile time
NOT_BUILT = "not built"  # check_library's verdict on a library that is simply not there
T = TypeVar("T")


class DamagedLibrary(OSError):
    """A cached library that failed its content check (it is not opened); ``why`` says how."""

    def __init__(self, lib: Path, why: str):
        super().__init__(f"{Path(lib).name}: {why}")
        self.lib, self.why = Path(lib), why


def cache_dir() -> Path:
    return Path(os.environ.get("UVMS_GYM_CACHE", Path.home() / ".cache" / "uvms_gym")) / "codegen"


def compiler() -> str | None:
    """The C compiler to use ($CC, else cc/gcc/clang on PATH), or None when code generation is off."""
    if os.environ.get("UVMS_GYM_CODEGEN", "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    return None


def library_path(name: str, source: bytes, command: tuple[str, ...]) -> Path:
    """Where the library built from ``source`` with ``command`` (flags and libraries) is cached."""
    digest = hashlib.sha256(source + " ".join(command).encode()).hexdigest()[:16]
    return cache_dir() / f"{name}_{digest}.so"


def hash_record(lib: Path) -> Path:
    """The file holding ``lib``'s SHA-256 (``sha256sum`` format), written after the library."""
    lib = Path(lib)
    return lib.with_name(lib.name + ".sha256")


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def check_library(lib: Path) -> str | None:
    """None when ``lib`` holds exactly the bytes recorded when it was built, else why not
    (:data:`NOT_BUILT` when there is no library). Reads the file; never loads it."""
    lib = Path(lib)
    if not lib.is_file():
        return NOT_BUILT
    try:
        recorded = hash_record(lib).read_text(encoding="ascii").split()
    except FileNotFoundError:
        return "no hash record"
    except (OSError, UnicodeDecodeError):
        return "unreadable hash record"
    try:
        actual = _sha256(lib)
    except OSError as exc:
        return f"unreadable ({exc.strerror or exc})"
    if not recorded or recorded[0] != actual:
        return "truncated or overwritten since it was built (content differs from its hash record)"
    return None


def open_library(lib: Path, opener: Callable[[str], T]) -> T:
    """``opener(path)`` once ``lib`` has passed :func:`check_library`: the one place a cached library
    reaches the dynamic loader (``ctypes.CDLL``, ``casadi.external``, ``casadi.nlpsol``). Raises
    :class:`DamagedLibrary` instead when it fails the check, or whatever ``opener`` raises."""
    why = check_library(lib)
    if why is not None:
        raise DamagedLibrary(lib, why)
    return opener(str(lib))


def _reason(exc: BaseException) -> str:
    """One line of a loader's error (CasADi's lists every directory it searched)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    codes = [ln for ln in lines if ln.startswith("Error code:") and "No such file" not in ln]
    return (codes or lines or [type(exc).__name__])[-1 if codes else 0]


def load_prebuilt(lib: Path, opener: Callable[[str], T], fallback: str) -> T | None:
    """``open_library(lib, opener)`` for a library this process does not rebuild (the C++ kernel,
    a minute to compile); None, after one warning naming ``fallback``, if it fails the check or
    will not load."""
    try:
        return open_library(lib, opener)
    except (OSError, RuntimeError, AttributeError) as exc:
        why = exc.why if isinstance(exc, DamagedLibrary) else f"it does not load: {_reason(exc)}"
        _log.warning("cached %s: %s; using %s", Path(lib).name, why, fallback)
        return None


def damaged_libraries() -> list[tuple[Path, str]]:
    """Every library in the cache that fails :func:`check_library`, with why."""
    root = cache_dir()
    found = ((lib, check_library(lib)) for lib in sorted(root.glob("*.so"))) if root.is_dir() else ()
    return [(lib, why) for lib, why in found if why is not None and why != NOT_BUILT]


def discard_library(lib: Path) -> None:
    """Remove a cached library and its hash record (it is rebuilt when next needed)."""
    lib = Path(lib)
    lib.unlink(missing_ok=True)
    hash_record(lib).unlink(missing_ok=True)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # not every file system syncs directories
        pass
    finally:
        os.close(fd)


def _publish(tmp: Path, dest: Path) -> None:
    """Make the complete file ``tmp`` appear as ``dest`` in one step: fsync, rename, fsync the directory."""
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, dest)
    _fsync_dir(dest.parent)


def _compile(lib: Path, src: Path, cc: str, flags: tuple[str, ...], libs: tuple[str, ...]) -> None:
    """Compile ``src`` into ``lib`` (atomically), then write its hash record and check it."""
    lib.parent.mkdir(parents=True, exist_ok=True)
    tag = f"{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"  # unique per process and call: parallel builds never clash
    out, record = lib.with_name(f"{lib.stem}.{tag}"), hash_record(lib)
    record_tmp = record.with_name(f"{record.name}.{tag}")
    try:
        try:
            subprocess.run([cc, *flags, str(src), "-o", str(out), *libs], check=True, capture_output=True, timeout=900)
        except subprocess.CalledProcessError as exc:
            tail = exc.stderr.decode(errors="replace").strip().splitlines()[-3:]
            raise subprocess.SubprocessError(f"{cc} failed on {src.name}: " + " | ".join(tail)) from None
        digest = _sha256(out)
        _publish(out, lib)
        record_tmp.write_text(f"{digest}  {lib.name}\n", encoding="ascii")
        _publish(record_tmp, record)
    finally:
        out.unlink(missing_ok=True)
        record_tmp.unlink(missing_ok=True)
    why = check_library(lib)
    if why is not None:
        raise OSError(f"{lib.name} fails its check right after building: {why}")


def build_library(name: str, src: Path, cc: str, flags: tuple[str, ...], libs: tuple[str, ...] = ()) -> Path:
    """The cached library compiled from ``src``: compiled (again) unless it passes
    :func:`check_library`, so a damaged one is rebuilt; what is returned has passed the check.
    Raises OSError or subprocess.SubprocessError on failure."""
    lib = library_path(name, src.read_bytes(), (*flags, *libs))
    if check_library(lib) is not None:
        _compile(lib, src, cc, flags, libs)
    return lib


def _library(
    name: str, write_source, opener: Callable[[str], T], fallback: str = "CasADi's virtual machine"
) -> T | None:
    """``opener(path)`` of the cached library compiled from the C file ``write_source(dir) -> path``
    writes; None without a compiler, or if it cannot be built or loaded. A library that fails its
    check, or passes it and still will not load, is rebuilt (once more if needed); anything amiss
    gets exactly one warning, saying whether it was repaired or the caller uses ``fallback``."""
    cc = compiler()
    if cc is None:
        return None
    trouble: list[str] = []
    result = None
    with tempfile.TemporaryDirectory(prefix="uvms_gym_cg_") as tmp:
        try:
            src = Path(write_source(tmp))
            lib = library_path(name, src.read_bytes(), FLAGS)
            for _ in range(2):
                why = check_library(lib)
                if why is not None:
                    if why != NOT_BUILT:
                        trouble.append(f"cached {lib.name}: {why}")
                    _compile(lib, src, cc, FLAGS, ())
                try:
                    result = open_library(lib, opener)
                    break
                except (OSError, RuntimeError, AttributeError) as exc:
                    trouble.append(f"loading {lib.name} failed ({_reason(exc)})")
                    discard_library(lib)  # never left to be loaded again
        except (OSError, subprocess.SubprocessError) as exc:
            trouble.append(f"codegen of {name} failed ({exc})")
    if trouble:
        outcome = "rebuilt it" if result is not None else f"using {fallback}"
        _log.warning("%s; %s", "; ".join(trouble), outcome)
    return result


def compiled(fun: ca.Function) -> ca.Function:
    """``fun`` as compiled C (same name, inputs and outputs), or ``fun`` itself if that fails."""

    def write(tmp: str) -> Path:
        cg = ca.CodeGenerator(f"{fun.name()}.c", {"with_header": False})
        cg.add(fun)
        cg.generate(tmp + os.sep)
        return Path(tmp) / f"{fun.name()}.c"

    fast = _library(fun.name(), write, lambda path: ca.external(fun.name(), path))
    return fun if fast is None else fast


def compiled_nlp(name: str, nlp: dict, probe_opts: dict | None = None) -> str | None:
    """Path of a compiled library of ``nlp``'s functions (f, g, their derivatives, the Lagrangian
    Hessian) for ``casadi.nlpsol(name, plugin, path, opts)``, or None (then pass ``nlp`` itself).
    The library has passed its check and loaded into an IPOPT solver; check it again
    (:func:`check_library`) before handing the path to ``nlpsol`` later."""
    opts = probe_opts or {"ipopt.print_level": 0, "print_time": False}

    def write(tmp: str) -> Path:
        probe = ca.nlpsol(name, "ipopt", nlp, opts)
        path = Path(tmp) / f"{name}.c"
        cwd = os.getcwd()
        try:  # generate_dependencies writes into the working directory
            os.chdir(tmp)
            probe.generate_dependencies(path.name)
        finally:
            os.chdir(cwd)
        return path

    def load(path: str) -> str:
        ca.nlpsol(name, "ipopt", path, opts)  # raises if the library does not load
        return path

    return _library(name, write, load)


class Buffered:
    """A CasADi Function evaluated in place on numpy buffers (no DM conversion per call)."""

    def __init__(self, fun: ca.Function):
        self.fun = fun
        self.args = [np.zeros(fun.numel_in(i)) for i in range(fun.n_in())]
        self.out = np.zeros(fun.numel_out(0))
        self._buf, self._eval = fun.buffer()
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        self._buf.set_res(0, memoryview(self.out))

    def __call__(self, *args) -> np.ndarray:
        for buf, a in zip(self.args, args, strict=True):
            buf[:] = np.asarray(a, dtype=float).ravel()
        self._eval()
        return self.out.copy()

    def evaluate(self) -> None:
        """Evaluate on whatever ``args`` hold now; the result is in ``out`` (overwritten next time)."""
        self._eval()
