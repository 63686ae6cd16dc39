"""CasADi functions compiled to C with the system's C compiler, cached on disk.

CasADi's virtual machine evaluates the tracker's KKT functions in ~15-150 us; the same
functions as generated C take ~4-12 us. :func:`compiled` generates C, compiles it once into a
shared library (kept in ``$UVMS_GYM_CACHE`` or ``~/.cache/uvms_gym/codegen``, keyed by a hash of
the source, so a changed model never loads a stale library) and loads it with
``casadi.external``. Without a C compiler, or with ``UVMS_GYM_CODEGEN=0``, the function is
returned unchanged: results are identical either way, only slower.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

__all__ = ["compiled", "compiled_nlp", "cache_dir", "compiler", "build_library", "library_path"]

_log = logging.getLogger(__name__)
FLAGS = ("-O1", "-fPIC", "-shared")  # -O1: ~2x faster code than -O0 at a fraction of -O2's compile time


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


def build_library(name: str, src: Path, cc: str, flags: tuple[str, ...], libs: tuple[str, ...] = ()) -> Path:
    """Compile ``src`` into the cache (once; atomically, so parallel workers never load a half-written
    library) and return the library. Raises OSError or subprocess.SubprocessError on failure."""
    lib = library_path(name, src.read_bytes(), (*flags, *libs))
    if not lib.exists():
        lib.parent.mkdir(parents=True, exist_ok=True)
        out = lib.with_name(f"{lib.stem}.{os.getpid()}.tmp")
        try:
            subprocess.run([cc, *flags, str(src), "-o", str(out), *libs], check=True, capture_output=True, timeout=900)
        except subprocess.CalledProcessError as exc:
            tail = exc.stderr.decode(errors="replace").strip().splitlines()[-3:]
            raise subprocess.SubprocessError(f"{cc} failed on {src.name}: " + " | ".join(tail)) from None
        os.replace(out, lib)
    return lib


def _library(name: str, write_source) -> Path | None:
    """A cached shared library from the C file ``write_source(dir) -> path`` writes, or None."""
    cc = compiler()
    if cc is None:
        return None
    with tempfile.TemporaryDirectory(prefix="uvms_gym_cg_") as tmp:
        try:
            return build_library(name, Path(write_source(tmp)), cc, FLAGS)
        except (OSError, subprocess.SubprocessError) as exc:
            _log.warning("codegen of %s failed (%s); using CasADi's virtual machine", name, exc)
            return None


def compiled(fun: ca.Function) -> ca.Function:
    """``fun`` as compiled C (same name, inputs and outputs), or ``fun`` itself if that fails."""

    def write(tmp: str) -> Path:
        cg = ca.CodeGenerator(f"{fun.name()}.c", {"with_header": False})
        cg.add(fun)
        cg.generate(tmp + os.sep)
        return Path(tmp) / f"{fun.name()}.c"

    lib = _library(fun.name(), write)
    if lib is None:
        return fun
    try:
        return ca.external(fun.name(), str(lib))
    except RuntimeError as exc:
        _log.warning("loading %s failed (%s); using CasADi's virtual machine", lib, exc)
        return fun


def compiled_nlp(name: str, nlp: dict, probe_opts: dict | None = None) -> str | None:
    """Path of a compiled library of ``nlp``'s functions (f, g, their derivatives, the Lagrangian
    Hessian) for ``casadi.nlpsol(name, plugin, path, opts)``, or None (then pass ``nlp`` itself)."""

    def write(tmp: str) -> Path:
        probe = ca.nlpsol(name, "ipopt", nlp, probe_opts or {"ipopt.print_level": 0, "print_time": False})
        path = Path(tmp) / f"{name}.c"
        cwd = os.getcwd()
        try:  # generate_dependencies writes into the working directory
            os.chdir(tmp)
            probe.generate_dependencies(path.name)
        finally:
            os.chdir(cwd)
        return path

    lib = _library(name, write)
    return None if lib is None else str(lib)
