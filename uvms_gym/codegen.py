"""CasADi functions compiled to C with the system's C compiler, cached on disk, and evaluated on buffers.

Generated C evaluates a function several times faster than CasADi's virtual machine, which matters
for the small functions the tracker and the interior point call at every step. :func:`compiled`
generates C, compiles it once into a shared library (kept in ``$UVMS_GYM_CACHE/codegen`` or
``~/.cache/uvms_gym/codegen``, named by a hash of the source, so a changed model never loads a stale
library) and loads it with ``casadi.external``. Without a C compiler, or with ``UVMS_GYM_CODEGEN=0``, the function is
returned unchanged: results are identical either way, only slower.

The cache heals itself. A library is written atomically (compiled in a private directory, written
through ``mkstemp`` in the cache, fsynced, renamed into place), and then ``<library>.sha256``
records its SHA-256 and its *key*: the name and source hash it was built for, which the library
also carries in its own bytes. Every cached library is opened through :func:`open_library`
(``ctypes.CDLL``, ``casadi.external``, ``casadi.nlpsol``), which reads it once, checks those bytes
against the record and the expected key, and hands the dynamic loader a sealed in-memory copy of
exactly those bytes (a private copy where there is no ``memfd_create``): the bytes loaded are the
bytes hashed, whatever happens to the cache meanwhile. A truncated or overwritten library (a
truncated ELF file kills the process with SIGBUS in the loader), one without a record, or a genuine
library under another key (its functions have other shapes: CasADi aborts) is never loaded but
rebuilt; if it still does not load, the caller's fallback (CasADi's virtual machine, the Python
checks) is used, with one warning either way.

The cache is trusted only if nobody else can write it, as ssh, pip and gnupg do. It is created
0700 whatever the umask, and its libraries and records 0600. A cache directory owned by another
user, or group- or world-writable, is refused as a whole (one warning; this process builds in a
private temporary directory instead), and a library or record in it owned by another user, or
group- or world-writable, is refused and rebuilt, never loaded: a record proves integrity, not
authorship, and anyone who can write the cache could plant a library with a matching record.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import fcntl
import hashlib
import logging
import os
import re
import shutil
import stat
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import casadi as ca
import numpy as np

from .fileio import atomic_write

__all__ = [
    "Buffered",
    "compiled",
    "compiled_nlp",
    "compiled_library",
    "cache_dir",
    "library_dir",
    "compiler",
    "build_library",
    "library_key",
    "library_path",
    "hash_record",
    "check_library",
    "open_library",
    "load_prebuilt",
    "damaged_libraries",
    "discard_library",
    "DamagedLibrary",
    "NOT_BUILT",
    "MAX_LIBRARY_BYTES",
    "describe_library",
    "needs_compiling",
    "compile_events",
]

_log = logging.getLogger(__name__)
FLAGS = ("-O1", "-fPIC", "-shared")  # -O1: much faster code than -O0 at a fraction of -O2's compile time
NOT_BUILT = "not built"  # check_library's verdict on a library that is simply not there
MAX_LIBRARY_BYTES = 512 * 2**20  # a cached library larger than this is refused unread
_MAX_RECORD_BYTES = 4096
_KEY_MARK = b"UVMS_GYM_CACHE_KEY="  # the key a library carries in its own bytes (see _key_source)
T = TypeVar("T")


class DamagedLibrary(OSError):
    """A cached library that failed its check (it is not opened); ``why`` says how."""

    def __init__(self, lib: str | os.PathLike[str], why: str):
        super().__init__(f"{Path(lib).name}: {why}")
        self.lib, self.why = Path(lib), why


# ---------------------------------------------------------------- what is compiled, said before it is
# (name prefix or suffix, what it is, roughly how long its compile takes); the first match wins.
_KNOWN = (
    ("uvms_verify_ext", "the C++ verification kernel", "about a minute, once per Pinocchio version"),
    ("uvms_hover_nlp", "the NLP's C code", "10-20 s, once per spec and problem settings"),
    ("uvms_ipl", "the interior point loop", "a few seconds, once per spec"),
    ("uvms_ip", "the interior point functions", "a few seconds, once per spec"),
    ("_chord", "the tracker's chord corrector", "a few seconds, once per spec"),
    ("uvms_kkt", "the tracker's KKT functions", "a few seconds, once per spec"),
)
_EVENTS: list[tuple[str, float]] = []  # (library name, seconds) compiled by this process


def describe_library(name: str) -> tuple[str, str]:
    """(what the library ``name`` is, roughly how long compiling it takes) for the compile notice."""
    for key, what, duration in _KNOWN:
        if name.startswith(key) or name.endswith(key):
            return what, duration
    return f"the C code of {name}", "a few seconds"


def _notice(name: str) -> None:
    """One line on stderr before a compile (a cache miss); a cache hit prints nothing."""
    what, duration = describe_library(name)
    print(f"uvms-gym: compiling {what} ({duration})...", file=sys.stderr, flush=True)


def compile_events() -> list[tuple[str, float]]:
    """Every library this process compiled so far, as (name, seconds), oldest first (a copy): what
    a caller reports as set-up."""
    return list(_EVENTS)


def needs_compiling(name: str, source: bytes, command: tuple[str, ...] = FLAGS) -> bool:
    """Whether the library ``name`` built from ``source`` with ``command`` (flags and libraries;
    :data:`FLAGS` for the C code) would be compiled now: a compiler is configured and the cache holds
    no library of that key passing :func:`check_library`. Nothing is compiled or loaded."""
    if compiler() is None:
        return False
    return check_library(library_path(name, source, command), library_key(name, source, command)) is not None


# ---------------------------------------------------------------- where the cache is, and whether to trust it


def cache_dir() -> Path:
    """The configured build cache (``$UVMS_GYM_CACHE/codegen``, else ``~/.cache/uvms_gym/codegen``);
    :func:`library_dir` says whether this process uses it."""
    return Path(os.environ.get("UVMS_GYM_CACHE", Path.home() / ".cache" / "uvms_gym")) / "codegen"


def _untrusted(st: os.stat_result) -> str | None:
    """Why a file or directory with status ``st`` may have been written by someone else, or None.

    Trusted: owned by this user (or root, who can write anything anyway) and writable by nobody else."""
    if not hasattr(os, "geteuid"):
        return None
    me = os.geteuid()
    if st.st_uid not in (me, 0):
        return f"owned by uid {st.st_uid}, not by this user (uid {me})"
    bits = st.st_mode & 0o022
    if bits:
        who = {0o020: "group-writable", 0o002: "world-writable"}.get(bits, "group- and world-writable")
        return f"{who} (mode {stat.S_IMODE(st.st_mode):04o})"
    return None


_OWNED: list[tuple[int, Path]] = []  # temporary directories this process made, removed when it exits
_PRIVATE: dict[str, Path] = {}  # a refused cache -> this process's private build directory


@atexit.register
def _remove_owned() -> None:
    for pid, path in _OWNED:
        if pid == os.getpid():  # not a forked child's inherited copy: the parent removes it
            shutil.rmtree(path, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # it exists (another user's)
        return True
    return True


def _sweep(prefix: str) -> None:
    """Remove this user's ``<prefix><pid>_*`` temporary directories whose process is gone (killed,
    or ended in ``os._exit``, before it could remove them)."""
    pattern = re.compile(re.escape(prefix) + r"(\d+)_")
    with contextlib.suppress(OSError), os.scandir(tempfile.gettempdir()) as entries:
        for entry in entries:
            m = pattern.match(entry.name)
            if m is None or int(m[1]) == os.getpid() or _alive(int(m[1])):
                continue
            with contextlib.suppress(OSError):
                if entry.is_dir(follow_symlinks=False) and entry.stat(follow_symlinks=False).st_uid == os.geteuid():
                    shutil.rmtree(entry.path, ignore_errors=True)


def _private_tempdir(prefix: str) -> Path:
    """A new directory only this user can use (``mkdtemp``: 0700, exclusively created, in a sticky
    /tmp), named after this process, removed when it exits."""
    if hasattr(os, "geteuid"):
        _sweep(prefix)
    path = Path(tempfile.mkdtemp(prefix=f"{prefix}{os.getpid()}_"))
    _OWNED.append((os.getpid(), path))
    return path


def _make_dirs(path: Path) -> None:
    """Create ``path`` and its missing parents exactly 0700 (``mkdir``'s mode is cut by the umask, and a
    umask such as 0777 would leave a directory even its owner cannot use, so each is chmod-ed)."""
    missing = []
    while not path.exists() and path != path.parent:
        missing.append(path)
        path = path.parent
    for d in reversed(missing):
        try:
            os.mkdir(d, 0o700)
        except FileExistsError:  # another process made it meanwhile; the checks judge it
            continue
        os.chmod(d, 0o700)


def library_dir(create: bool = False) -> Path:
    """Where this process builds and loads libraries: :func:`cache_dir` (created 0700 when ``create``)
    if nobody else can write it; otherwise, after one warning, a private temporary directory that
    lives as long as the process (nothing in a cache others can write is ever loaded)."""
    root = cache_dir()
    private = _PRIVATE.get(str(root))
    if private is not None:
        return private
    if create:
        _make_dirs(root)
    try:
        why = _untrusted(os.stat(root))
    except OSError:  # not there (yet): nothing to load, and what is built is checked when loaded
        return root
    if why is None:
        return root
    private = _PRIVATE[str(root)] = _private_tempdir("uvms_gym_codegen_")
    _log.warning(
        "build cache %s is %s: not trusted, nothing in it is loaded; this process builds in %s instead "
        "(make the cache yours alone, e.g. chmod 700 %s, or set UVMS_GYM_CACHE to a directory only you can write)",
        root,
        why,
        private,
        root,
    )
    return private


def compiler() -> str | None:
    """The C compiler to use ($CC, else cc/gcc/clang on PATH), or None when code generation is off."""
    if os.environ.get("UVMS_GYM_CODEGEN", "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    return None


# ---------------------------------------------------------------- names, keys and records


def library_key(name: str, source: bytes, command: tuple[str, ...]) -> str:
    """What the library built from ``source`` with ``command`` (flags and libraries) is for:
    ``name:<SHA-256 of source and command>``. Its file name holds the first 16 hex digits; its
    hash record and its own bytes hold all of it."""
    return f"{name}:{hashlib.sha256(source + ' '.join(command).encode()).hexdigest()}"


def library_path(name: str, source: bytes, command: tuple[str, ...]) -> Path:
    """Where the library built from ``source`` with ``command`` (flags and libraries) is cached."""
    digest = library_key(name, source, command).rsplit(":", 1)[1]
    return library_dir() / f"{name}_{digest[:16]}.so"


def hash_record(lib: str | os.PathLike[str]) -> Path:
    """The file holding ``lib``'s SHA-256 (first line, ``sha256sum`` format) and its key
    (``key <name>:<hash>``), written after the library."""
    lib = Path(lib)
    return lib.with_name(lib.name + ".sha256")


def _key_source(key: str) -> bytes:
    """C (or C++) appended to a library's source so that the library's bytes carry its key."""
    return (
        "\n/* uvms_gym: the key this library is built for, checked in its bytes before it is loaded */\n"
        f'static const char uvms_gym_cache_key[] __attribute__((used)) = "{_KEY_MARK.decode()}{key}";\n'
    ).encode()


def _key_of_name(lib: Path, key: str) -> bool:
    """Whether ``key`` is the one ``lib``'s file name (``<name>_<16 hex digits>.so``) stands for."""
    m = re.fullmatch(r"(.+)_([0-9a-f]{16})\.so", lib.name)
    name, _, digest = key.rpartition(":")
    if m is None:
        return False
    return name == m[1] and re.fullmatch(r"[0-9a-f]{64}", digest) is not None and digest.startswith(m[2])


_O_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_O_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
_O_DIRECTORY = getattr(os, "O_DIRECTORY", 0)


def _read_trusted(dir_fd: int, name: str, limit: int, what: str) -> bytes:
    """The bytes of the regular file ``name`` in the directory ``dir_fd``, read through one descriptor
    whose owner and mode are checked first. Raises FileNotFoundError, or ValueError saying why not."""
    try:
        fd = os.open(name, os.O_RDONLY | _O_NOFOLLOW | _O_CLOEXEC | getattr(os, "O_NONBLOCK", 0), dir_fd=dir_fd)
    except OSError as exc:
        if exc.errno == errno.ENOENT:
            raise
        if exc.errno == errno.ELOOP:
            raise ValueError(f"{what} is a symbolic link: not trusted, not loaded") from None
        raise ValueError(f"{what} is unreadable ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{what} is not a regular file: not loaded")
        why = _untrusted(st)
        if why is not None:
            raise ValueError(f"{what} is {why}: not trusted, not loaded")
        if st.st_size > limit:
            raise ValueError(f"{what} is larger than {limit} bytes: not loaded")
        chunks: list[bytes] = []
        total = 0
        while True:
            chunk = os.read(fd, min(1 << 22, limit + 1 - total))
            if not chunk:
                return b"".join(chunks)
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise ValueError(f"{what} is larger than {limit} bytes: not loaded")
    except OSError as exc:
        raise ValueError(f"{what} is unreadable ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def _short(key: str) -> str:
    name, _, digest = key.rpartition(":")
    return f"{name}:{digest[:16]}" if name else key[:40]


def _checked_bytes(lib: Path, key: str | None) -> tuple[bytes, str]:
    """(bytes, SHA-256) of ``lib`` once they pass every check; raises :class:`DamagedLibrary` naming the
    first that fails. Directory, library and record are each checked on the descriptor they are read
    through, so a file swapped in meanwhile is either what is checked or not read at all. ``key``: the
    expected key (:func:`library_key`); None accepts the key ``lib``'s file name stands for."""
    try:
        dir_fd = os.open(lib.parent, os.O_RDONLY | _O_DIRECTORY | _O_CLOEXEC)
    except FileNotFoundError:
        raise DamagedLibrary(lib, NOT_BUILT) from None
    except OSError as exc:
        raise DamagedLibrary(lib, f"its directory is unreadable ({exc.strerror or exc})") from None
    try:
        why = _untrusted(os.fstat(dir_fd))
        if why is not None:
            raise DamagedLibrary(lib, f"its directory {lib.parent} is {why}: not trusted, not loaded")
        try:
            data = _read_trusted(dir_fd, lib.name, MAX_LIBRARY_BYTES, "the library")
        except FileNotFoundError:
            raise DamagedLibrary(lib, NOT_BUILT) from None
        try:
            record = _read_trusted(dir_fd, hash_record(lib).name, _MAX_RECORD_BYTES, "its hash record")
        except FileNotFoundError:
            raise DamagedLibrary(lib, "no hash record") from None
    except ValueError as exc:
        raise DamagedLibrary(lib, str(exc)) from None
    finally:
        os.close(dir_fd)
    try:
        lines = record.decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise DamagedLibrary(lib, "unreadable hash record") from None
    digest = hashlib.sha256(data).hexdigest()
    if not lines or not lines[0].split() or lines[0].split()[0] != digest:
        raise DamagedLibrary(lib, "truncated or overwritten since it was built (content differs from its hash record)")
    recorded = next((ln.split(None, 1)[1].strip() for ln in lines[1:] if ln.startswith("key ")), None)
    if recorded is None:
        raise DamagedLibrary(lib, "no key in its hash record (built by an older version)")
    if (recorded != key) if key is not None else not _key_of_name(lib, recorded):
        expected = _short(key) if key is not None else f"the key of its name {lib.name}"
        raise DamagedLibrary(lib, f"built for another key ({_short(recorded)}, expected {expected}): not loaded")
    if _KEY_MARK + recorded.encode() + b"\0" not in data:
        raise DamagedLibrary(lib, "its bytes do not carry the key of its hash record (a library built for another key)")
    return data, digest


# ---------------------------------------------------------------- what the loader gets: exactly the bytes checked

_COPIES: dict[str, str] = {}  # SHA-256 -> this process's loadable copy of those bytes


def _memfd_flags() -> int | None:
    """memfd_create flags for an executable sealed copy, or None where memfds cannot be mapped
    executable (no memfd_create, no /proc, or vm.memfd_noexec = 2)."""
    if not hasattr(os, "memfd_create") or not os.path.isdir("/proc/self/fd"):
        return None
    flags = os.MFD_CLOEXEC | os.MFD_ALLOW_SEALING
    try:
        with open("/proc/sys/vm/memfd_noexec", encoding="ascii") as f:
            if f.read().strip() == "2":
                return None
        flags |= getattr(os, "MFD_EXEC", 0x0010)  # a kernel with the sysctl knows the flag
    except OSError:
        pass
    return flags


def _load_dir() -> Path:
    """This process's private directory of loadable copies (a forked child shares its parent's, which
    the parent removes when it exits: a child that ends in ``os._exit`` leaves nothing behind)."""
    mine = sorted(_OWNED, key=lambda owned: owned[0] != os.getpid())  # this process's own first
    path = next((p for _, p in mine if p.name.startswith("uvms_gym_load_") and p.is_dir()), None)
    return path if path is not None else _private_tempdir("uvms_gym_load_")


def _loadable(name: str, data: bytes, digest: str) -> str:
    """A path the dynamic loader can open that holds exactly ``data`` for the life of this process.

    On Linux: a sealed memfd (nobody, this process included, can change it), reached through a
    symbolic link ``<private dir>/<unique>_<name>`` (CasADi wants a ``.so`` name; a unique name keeps
    the loader from handing back another library already loaded under the same one). Elsewhere: a
    0600 copy in a private 0700 directory. Made once per content; removed when the process exits."""
    path = _COPIES.get(digest)
    if path is not None and os.path.exists(path):
        return path
    dest = _load_dir() / f"{uuid.uuid4().hex[:12]}_{name}"
    flags = _memfd_flags()
    fd = None
    if flags is not None:
        with contextlib.suppress(OSError):
            fd = os.memfd_create(name, flags)
    if fd is not None:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
        seals = ("F_SEAL_SEAL", "F_SEAL_SHRINK", "F_SEAL_GROW", "F_SEAL_WRITE")
        with contextlib.suppress(OSError, AttributeError):
            fcntl.fcntl(fd, fcntl.F_ADD_SEALS, sum(getattr(fcntl, s) for s in seals))
        # The fd stays open, so the copy lives as long as the process (and a forked child, which inherits it).
        os.symlink(f"/proc/self/fd/{fd}", dest)
    else:
        out = os.open(dest, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _O_NOFOLLOW | _O_CLOEXEC, 0o600)
        with os.fdopen(out, "wb") as fh:
            fh.write(data)
    _COPIES[digest] = str(dest)
    return str(dest)


def check_library(lib: str | os.PathLike[str], key: str | None = None) -> str | None:
    """None when ``lib`` is trusted and holds exactly the bytes recorded when it was built for
    ``key`` (None: the key its file name stands for), else why not (:data:`NOT_BUILT` when there is
    no library). Reads the files; never loads them. A loadable copy :func:`open_library` made in
    this process passes while it exists (nothing can change it)."""
    lib = Path(lib)
    if str(lib) in _COPIES.values():
        return None if os.path.exists(lib) else NOT_BUILT
    try:
        _checked_bytes(lib, key)
    except DamagedLibrary as exc:
        return exc.why
    return None


def open_library(lib: str | os.PathLike[str], opener: Callable[[str], T], key: str | None = None) -> T:
    """``opener(path)``, where ``path`` holds exactly the bytes of ``lib`` that passed
    :func:`check_library` (a private copy, never ``lib`` itself): the one place a cached library
    reaches the dynamic loader (``ctypes.CDLL``, ``casadi.external``, ``casadi.nlpsol``). Raises
    :class:`DamagedLibrary` instead when it fails the check, or whatever ``opener`` raises."""
    lib = Path(lib)
    data, digest = _checked_bytes(lib, key)
    return opener(_loadable(lib.name, data, digest))


def _reason(exc: BaseException) -> str:
    """One line of a loader's error (CasADi's lists every directory it searched)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    codes = [ln for ln in lines if ln.startswith("Error code:") and "No such file" not in ln]
    return (codes or lines or [type(exc).__name__])[-1 if codes else 0]


def load_prebuilt(
    lib: str | os.PathLike[str], opener: Callable[[str], T], fallback: str, key: str | None = None
) -> T | None:
    """``open_library(lib, opener, key)`` for a library this process does not rebuild (the C++
    kernel, slow to compile); None, after one warning naming ``fallback``, if it fails the check
    or will not load."""
    try:
        return open_library(lib, opener, key)
    except (OSError, RuntimeError, AttributeError) as exc:
        why = exc.why if isinstance(exc, DamagedLibrary) else f"it does not load: {_reason(exc)}"
        _log.warning("cached %s: %s; using %s", Path(lib).name, why, fallback)
        return None


def damaged_libraries() -> list[tuple[Path, str]]:
    """Every library in the cache (:func:`library_dir`) that fails :func:`check_library`, with why."""
    root = library_dir()
    found = ((lib, check_library(lib)) for lib in sorted(root.glob("*.so"))) if root.is_dir() else ()
    return [(lib, why) for lib, why in found if why is not None and why != NOT_BUILT]


def discard_library(lib: str | os.PathLike[str]) -> None:
    """Remove a cached library and its hash record (it is rebuilt when next needed)."""
    lib = Path(lib)
    lib.unlink(missing_ok=True)
    hash_record(lib).unlink(missing_ok=True)


# ---------------------------------------------------------------- building


def _publish(dest: Path, data: bytes) -> None:
    """Make ``data`` appear as ``dest`` in one step, mode 0600 whatever the umask (a world-writable
    library is one the checks above rightly refuse)."""
    atomic_write(dest, data, permissions=0o600)


def _compile(
    lib: Path, src: Path, cc: str, flags: tuple[str, ...], libs: tuple[str, ...], key: str, name: str = ""
) -> None:
    """Compile ``src`` (with ``key`` embedded) in a private directory, then publish the library and its
    hash record (the library first: a reader never finds a record without its library). Says what
    it compiles on stderr first (``name``, see :func:`describe_library`) and records it."""
    name = name or lib.stem
    _notice(name)
    t0 = time.perf_counter()
    _make_dirs(lib.parent)
    with tempfile.TemporaryDirectory(prefix="uvms_gym_cc_") as work:
        keyed = Path(work) / src.name
        keyed.write_bytes(src.read_bytes() + _key_source(key))
        out = Path(work) / lib.name
        try:
            subprocess.run(
                [cc, *flags, str(keyed), "-o", str(out), *libs], check=True, capture_output=True, timeout=900
            )
        except subprocess.CalledProcessError as exc:
            tail = exc.stderr.decode(errors="replace").strip().splitlines()[-3:]
            raise subprocess.SubprocessError(f"{cc} failed on {src.name}: " + " | ".join(tail)) from None
        data = out.read_bytes()
    _publish(lib, data)
    _publish(hash_record(lib), f"{hashlib.sha256(data).hexdigest()}  {lib.name}\nkey {key}\n".encode("ascii"))
    _EVENTS.append((name, time.perf_counter() - t0))


def build_library(name: str, src: Path, cc: str, flags: tuple[str, ...], libs: tuple[str, ...] = ()) -> Path:
    """The cached library compiled from ``src``: compiled (again) unless it passes
    :func:`check_library`, so a damaged or untrusted one is rebuilt; what is returned has passed the
    check. Raises OSError or subprocess.SubprocessError on failure."""
    source = src.read_bytes()
    key = library_key(name, source, (*flags, *libs))
    lib = library_path(name, source, (*flags, *libs))
    if check_library(lib, key) is not None:
        _compile(lib, src, cc, flags, libs, key, name)
        why = check_library(lib, key)
        if why is not None:
            raise OSError(f"{lib.name} fails its check right after building: {why}")
    return lib


def compiled_library(
    name: str,
    write_source: Callable[[str], str | os.PathLike[str]],
    opener: Callable[[str], T],
    fallback: str = "CasADi's virtual machine",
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
            source = src.read_bytes()
            key = library_key(name, source, FLAGS)
            lib = library_path(name, source, FLAGS)
            built = False
            for attempt in range(3):  # at most two builds
                try:
                    result = open_library(lib, opener, key)
                    break
                except DamagedLibrary as exc:
                    if built:  # what the compiler made fails the check: nothing to gain from another build
                        trouble.append(f"{lib.name} fails its check right after building ({exc.why})")
                        discard_library(lib)
                        break
                    if exc.why != NOT_BUILT:
                        trouble.append(f"cached {lib.name}: {exc.why}")
                except (OSError, RuntimeError, AttributeError) as exc:
                    trouble.append(f"loading {lib.name} failed ({_reason(exc)})")
                    discard_library(lib)  # never left to be loaded again
                if attempt < 2:
                    _compile(lib, src, cc, FLAGS, (), key, name)
                    built = True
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

    fast = compiled_library(fun.name(), write, lambda path: ca.external(fun.name(), path))
    return fun if fast is None else fast


def compiled_nlp(name: str, nlp: dict, probe_opts: dict | None = None) -> str | None:
    """Path of a compiled library of ``nlp``'s functions (f, g, their derivatives, the Lagrangian
    Hessian) for ``casadi.nlpsol(name, plugin, path, opts)``, or None (then pass ``nlp`` itself).
    The path is this process's sealed copy of the bytes that passed the check (:func:`open_library`)
    and loaded into an IPOPT solver; it stays valid, and passes :func:`check_library`, for the life
    of the process, whatever happens to the cache."""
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

    return compiled_library(name, write, load)


class Buffered:
    """A CasADi Function evaluated in place on numpy buffers (no DM conversion per call)."""

    def __init__(self, fun: ca.Function):
        self.fun = fun
        self.args = [np.zeros(fun.numel_in(i)) for i in range(fun.n_in())]
        self.out = np.zeros(fun.numel_out(0))
        self._buf, self._eval = fun.buffer()
        # (stubs: numpy arrays are buffers, and CasADi's SWIG wrapper takes the size from the memoryview)
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))  # type: ignore[call-arg, arg-type]
        self._buf.set_res(0, memoryview(self.out))  # type: ignore[call-arg, arg-type]

    def __call__(self, *args) -> np.ndarray:
        for buf, a in zip(self.args, args, strict=True):
            buf[:] = np.asarray(a, dtype=float).ravel()
        self._eval()
        return self.out.copy()

    def evaluate(self) -> None:
        """Evaluate on whatever ``args`` hold now; the result is in ``out`` (overwritten next time)."""
        self._eval()
