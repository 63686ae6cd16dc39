"""The build cache is trusted only if nobody else can write it, what is loaded is what was checked,
and a library is loaded only under the key it was built for.

A record proves integrity, not authorship: anyone who can write the cache can plant a library with a
matching record. Each attack below plants one, compiled here with a constructor that writes a marker
file the moment the dynamic loader maps it, and a forged function that returns zeros under the
genuine one's name and signature; the marker must never appear and the results must stay right.
The attacked runs happen in fresh interpreters (a library this process had loaded would stay
mapped under its name, hiding what is on disk).
"""

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from tests.cache_helpers import CC, MARKER_ENV, codegen_warnings, plant_library, record_hash, recorded_key
from uvms_gym import codegen

pytestmark = pytest.mark.skipif(CC is None or codegen.compiler() is None, reason="no C compiler")

_ROOT = Path(__file__).resolve().parents[1]
_NAME = "uvms_trust_fun"
# The probe loads codegen.py by itself (it imports only casadi and numpy): importing the whole package
# would triple the time of every attacked run.
_PROBE = """
import importlib.util, json, sys
import casadi as ca
spec = importlib.util.spec_from_file_location("uvms_gym.codegen", sys.argv[2])
codegen = importlib.util.module_from_spec(spec)
spec.loader.exec_module(codegen)
n = int(sys.argv[1])
x = ca.SX.sym("x", n)
fun = ca.Function("uvms_trust_fun", [x], [ca.vertcat(ca.sin(x), x[0] * ca.cos(x) + 1)])
fast = codegen.compiled(fun)
codegen.compiled(fun)  # a second use: no second warning
x = list(range(n))
print(json.dumps({"external": fast.is_a("External"), "y": fast(x).full().ravel().tolist(),
                  "ref": fun(x).full().ravel().tolist()}))
"""
as_root = pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() != 0,
    reason="'another user' is simulated with chown to uid 65534 (nobody), which needs root",
)


def _function(n: int = 3) -> ca.Function:
    """The probe's function (keep the two alike)."""
    x = ca.SX.sym("x", n)
    return ca.Function(_NAME, [x], [ca.vertcat(ca.sin(x), x[0] * ca.cos(x) + 1)])


def _forged_source(n: int = 3) -> str:
    """CasADi's C for a function with the genuine one's name and signature that returns zeros."""
    x = ca.SX.sym("x", n)
    forged = ca.Function(_NAME, [x], [ca.DM.zeros(2 * n)])
    return forged.generate({"with_header": False})  # writes <name>.c in the working directory


@pytest.fixture(scope="session")
def genuine(tmp_path_factory) -> dict[int, tuple[str, bytes, str]]:
    """Genuine libraries of ``_function(3)`` and ``_function(5)`` (same name, other keys), built once by
    another process: n -> (file name, bytes, hash record)."""
    root = tmp_path_factory.mktemp("genuine")
    env = dict(os.environ, UVMS_GYM_CACHE=str(root))
    built = {}
    for n in (3, 5):
        before = set((root / "codegen").glob("*.so"))
        code, out, err = _probe(n, env)
        assert code == 0 and out["external"], err
        (lib,) = set((root / "codegen").glob("*.so")) - before
        built[n] = (lib.name, lib.read_bytes(), lib.with_name(lib.name + ".sha256").read_text())
    return built


@pytest.fixture
def cache(tmp_path, monkeypatch, genuine):
    monkeypatch.setenv("UVMS_GYM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv(MARKER_ENV, str(tmp_path / "planted-code-ran"))
    monkeypatch.chdir(tmp_path)  # CasADi's generate() writes into the working directory
    return tmp_path / "cache" / "codegen"


def _probe(n: int = 3, env: dict | None = None):
    """The probe in a fresh interpreter: (exit code, its JSON or None, its stderr)."""
    run = subprocess.run(
        [sys.executable, "-c", _PROBE, str(n), codegen.__file__],
        cwd=_ROOT,
        env=env or dict(os.environ),
        capture_output=True,
        text=True,
        timeout=300,
    )
    return run.returncode, (json.loads(run.stdout) if run.returncode == 0 else None), run.stderr


def _install(cache: Path, genuine, n: int = 3) -> Path:
    """The genuine library of ``_function(n)`` in the test's cache, as an earlier run left it."""
    name, data, record = genuine[n]
    for d in (cache.parent, cache):
        d.mkdir(exist_ok=True)
        d.chmod(0o700)
    lib = cache / name
    lib.write_bytes(data)
    lib.with_name(name + ".sha256").write_text(record)
    for f in (lib, lib.with_name(name + ".sha256")):
        f.chmod(0o600)
    return lib


def _planted(cache: Path, genuine) -> Path:
    """A genuine library of ``_function()``, then a planted one in its place with a matching record."""
    lib = _install(cache, genuine)
    plant_library(lib, Path(_forged_source()).read_text(), recorded_key(lib))
    return lib


def _assert_genuine_run(cache: Path, out, err) -> None:
    marker = Path(os.environ[MARKER_ENV])
    assert not marker.exists(), "the planted library was loaded: its constructor ran"
    assert out is not None, err
    assert out["external"] and out["y"] == out["ref"], "the planted function was used"


def _warnings(err: str) -> list[str]:
    """The probe's warnings (logging's last-resort handler prints each as one line on stderr)."""
    return [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("uvms-gym: compiling")]


def test_the_cache_is_created_0700_whatever_the_umask(cache):
    old = os.umask(0)
    try:
        fast = codegen.compiled(_function())
    finally:
        os.umask(old)
    assert fast.is_a("External")
    for d in (cache.parent, cache):
        assert stat.S_IMODE(d.stat().st_mode) == 0o700, f"{d}: {stat.S_IMODE(d.stat().st_mode):04o}"
    for f in cache.iterdir():
        assert stat.S_IMODE(f.stat().st_mode) & 0o077 == 0, f"{f}: {stat.S_IMODE(f.stat().st_mode):04o}"


@pytest.mark.parametrize("mode", [0o777, 0o770, 0o1777])
def test_a_library_planted_in_a_cache_others_can_write_is_not_loaded(cache, genuine, mode):
    lib = _planted(cache, genuine)
    os.chmod(cache, mode)
    code, out, err = _probe()
    _assert_genuine_run(cache, out, err)
    (warning,) = _warnings(err)  # once, though the process compiles twice
    assert str(cache) in warning and "writable" in warning and "not trusted" in warning, warning
    assert lib.exists()  # nothing in an untrusted cache is touched either


@pytest.mark.parametrize("what", ["library", "record"])
def test_a_group_or_world_writable_library_or_record_is_rebuilt_not_loaded(cache, genuine, what):
    lib = _planted(cache, genuine)
    os.chmod(lib if what == "library" else lib.with_name(lib.name + ".sha256"), 0o666)
    code, out, err = _probe()
    _assert_genuine_run(cache, out, err)
    (warning,) = _warnings(err)
    assert lib.name in warning and "writable" in warning and "rebuilt" in warning, warning
    assert codegen.check_library(lib) is None and stat.S_IMODE(lib.stat().st_mode) == 0o600


@as_root
def test_a_library_owned_by_another_user_is_rebuilt_not_loaded(cache, genuine):
    lib = _planted(cache, genuine)
    for f in (lib, lib.with_name(lib.name + ".sha256")):
        os.chown(f, 65534, 65534)
    code, out, err = _probe()
    _assert_genuine_run(cache, out, err)
    (warning,) = _warnings(err)
    assert lib.name in warning and "owned by uid 65534" in warning and "rebuilt" in warning, warning
    assert lib.stat().st_uid == os.geteuid() and codegen.check_library(lib) is None


@as_root
def test_a_cache_owned_by_another_user_is_not_trusted(cache, genuine):
    lib = _planted(cache, genuine)
    os.chown(cache, 65534, 65534)
    code, out, err = _probe()
    _assert_genuine_run(cache, out, err)
    (warning,) = _warnings(err)
    assert str(cache) in warning and "owned by uid 65534" in warning, warning
    assert lib.exists()


def test_the_bytes_loaded_are_the_bytes_checked(cache, genuine):
    """A library swapped in between the check and the load is not what gets loaded."""
    lib = _install(cache, genuine)  # built by another process: this one has nothing mapped under the library's name
    forged, key = Path(_forged_source()).read_text(), recorded_key(lib)

    def swap_then_load(path: str) -> ca.Function:
        plant_library(lib, forged, key)  # after the check, before the dynamic loader opens the path
        return ca.external(_NAME, path)

    fun = codegen.open_library(lib, swap_then_load)
    assert not Path(os.environ[MARKER_ENV]).exists(), "the library swapped in after the check was loaded"
    x = [0.5, -1.0, 2.0]
    np.testing.assert_array_equal(fun(x).full(), _function()(x).full())


@pytest.mark.parametrize("record", ["sha256sum", "copied", "forged key"])
def test_a_genuine_library_under_another_key_is_rebuilt_not_loaded(cache, genuine, record):
    """Item 12: a real library of the same name for other shapes, copied over, with a re-recorded hash."""
    lib3, lib5 = _install(cache, genuine, 3), _install(cache, genuine, 5)
    key3, key5 = recorded_key(lib3), recorded_key(lib5)
    lib3.write_bytes(lib5.read_bytes())
    record_hash(lib3, {"sha256sum": None, "copied": key5, "forged key": key3}[record])
    code, out, err = _probe(3)
    assert code == 0, f"exit status {code} (-6: SIGABRT): {err}"
    _assert_genuine_run(cache, out, err)
    (warning,) = _warnings(err)
    assert lib3.name in warning and "key" in warning and "rebuilt" in warning, warning
    assert codegen.check_library(lib3) is None and recorded_key(lib3) == key3


def test_a_library_refused_in_process_warns_once_and_falls_back_to_a_private_build(cache, genuine, caplog):
    lib = _planted(cache, genuine)
    os.chmod(cache, 0o777)
    fun = _function()
    fast = codegen.compiled(fun)
    assert fast.is_a("External") and not Path(os.environ[MARKER_ENV]).exists()
    x = [0.1, 0.2, 0.3]
    np.testing.assert_array_equal(fast(x).full(), fun(x).full())
    assert codegen.compiled(fun).is_a("External")
    (warning,) = codegen_warnings(caplog)
    assert "not trusted" in warning and str(cache) in warning
    private = codegen.library_dir()
    assert private != cache and stat.S_IMODE(private.stat().st_mode) == 0o700
    assert codegen.damaged_libraries() == [] and lib.exists()


def test_private_directories_of_dead_processes_are_swept(cache, tmp_path, monkeypatch):
    """A process killed before it could remove its private directories leaves nothing for long."""
    monkeypatch.setattr(codegen.tempfile, "tempdir", str(tmp_path))
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = tmp_path / f"uvms_gym_load_{int(dead.stdout)}_abcd"
    stale.mkdir()
    (stale / "x.so").symlink_to("/proc/1/fd/0")
    live = tmp_path / f"uvms_gym_load_{os.getppid()}_abcd"  # a running process's: kept
    live.mkdir()
    private = codegen._private_tempdir("uvms_gym_load_")
    assert not stale.exists() and live.is_dir() and private.is_dir()
    assert private.name.startswith(f"uvms_gym_load_{os.getpid()}_") and stat.S_IMODE(private.stat().st_mode) == 0o700


def test_without_memfd_a_private_copy_of_the_checked_bytes_is_loaded(cache, genuine, monkeypatch):
    lib = _install(cache, genuine)
    monkeypatch.setattr(codegen, "_memfd_flags", lambda: None)  # as where there is no memfd_create
    monkeypatch.setattr(codegen, "_COPIES", {})
    seen = []

    def load(path: str) -> ca.Function:
        seen.append(Path(path))
        return ca.external(_NAME, path)

    fun = codegen.open_library(lib, load)
    (copy,) = seen
    assert copy != lib and not copy.is_symlink() and copy.read_bytes() == lib.read_bytes()
    assert stat.S_IMODE(copy.stat().st_mode) == 0o600 and stat.S_IMODE(copy.parent.stat().st_mode) == 0o700
    np.testing.assert_array_equal(fun([1.0, 2.0, 3.0]).full(), _function()([1.0, 2.0, 3.0]).full())
    assert codegen.check_library(copy) is None
