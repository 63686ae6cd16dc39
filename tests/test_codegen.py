"""Compiled CasADi functions: identical to the virtual machine's, a clean fallback without a compiler,
and a cache that heals itself when a library in it is damaged."""

import json
import os
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from tests.cache_helpers import codegen_warnings, replace_bytes
from uvms_gym import codegen


def _function(name="uvms_test_fun"):
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    return ca.Function(name, [x, p], [ca.vertcat(ca.sin(x[0]) * p[0], ca.dot(x, x) * p[1], ca.exp(x[2]))])


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("UVMS_GYM_CACHE", str(tmp_path))
    return tmp_path


@pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")
def test_compiled_function_equals_the_virtual_machine(cache):
    fun = _function()
    fast = codegen.compiled(fun)
    assert fast is not fun and fast.is_a("External")
    assert len(list((cache / "codegen").glob("uvms_test_fun_*.so"))) == 1
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, p = rng.normal(size=3), rng.normal(size=2)
        np.testing.assert_array_equal(np.asarray(fast(x, p)), np.asarray(fun(x, p)))
    assert codegen.compiled(fun).is_a("External")  # the cached library is loaded again


def test_codegen_can_be_switched_off(cache, monkeypatch):
    monkeypatch.setenv("UVMS_GYM_CODEGEN", "0")
    fun = _function()
    assert codegen.compiler() is None and codegen.compiled(fun) is fun


def test_a_failing_compiler_falls_back(cache, monkeypatch):
    monkeypatch.setenv("CC", "false")  # on PATH, exits 1
    fun = _function("uvms_test_fallback")
    assert codegen.compiled(fun) is fun
    assert not list((cache / "codegen").glob("*.so"))


@pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")
def test_compiled_nlp_gives_the_same_iterates(spec):
    from uvms_gym.optim import HoverProblem
    from uvms_gym.tasks import sample_tasks

    plain, fast = HoverProblem(spec), HoverProblem(spec, compiled=True)
    assert isinstance(fast.nlp_source(), str) and isinstance(plain.nlp_source(), dict)
    for task in sample_tasks(3, seed=4):
        a = plain.solve(task.pose, w=task.w)
        b = fast.solve(task.pose, w=task.w)
        assert (a.status, a.iterations) == (b.status, b.iterations)
        np.testing.assert_allclose(a.x, b.x, atol=1e-10)
    # SQP keeps the symbolic NLP: compiled or not, the same run
    a, b = plain.solve(np.zeros(6), solver="sqp"), fast.solve(np.zeros(6), solver="sqp")
    assert (a.status, a.iterations) == (b.status, b.iterations) and a.iterations > 0
    np.testing.assert_array_equal(a.x, b.x)


def test_compiled_problem_without_a_compiler_stays_symbolic(spec, cache, monkeypatch):
    from uvms_gym.optim import HoverProblem

    monkeypatch.setenv("UVMS_GYM_CODEGEN", "0")
    problem = HoverProblem(spec, compiled=True)
    assert isinstance(problem.nlp_source(), dict)
    assert problem.solve(np.zeros(6)).success


# ---------------------------------------------------------------- a damaged cache heals itself
# Every damaged library here is first built in a subprocess (as an earlier run would have): a
# library this process had loaded would stay mapped under its name, hiding what is on disk.

_ROOT = Path(__file__).resolve().parents[1]
_X, _P = [0.3, -1.2, 0.7], [2.0, -0.5]
_PROBE = """
import json, sys
from tests.test_codegen import _function, _tiny_nlp, _X, _P
from uvms_gym import codegen
codegen._notice = lambda name: None  # stderr: the warnings only (the compile notices have their own test)
if sys.argv[1] == "fun":
    fast = codegen.compiled(_function())
    print(json.dumps({"external": fast.is_a("External"), "y": fast(_X, _P).full().ravel().tolist()}))
elif sys.argv[1] == "chord":
    from tests.test_codegen import _tiny_residual
    from uvms_gym.planning._chord import chord_library
    print(json.dumps({"chord": chord_library(_tiny_residual()) is not None}))
else:
    print(json.dumps({"path": codegen.compiled_nlp("uvms_test_nlp", _tiny_nlp())}))
"""


def _tiny_nlp():
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 1)
    return {"x": x, "p": p, "f": (1 - x[0]) ** 2 + p * (x[1] - x[0] ** 2) ** 2, "g": x[0] + x[1]}


def _tiny_residual():
    z, P, lam = ca.SX.sym("z", 2), ca.SX.sym("P", 1), ca.SX.sym("lam", 1)
    return ca.Function("uvms_test_residual", [z, P, lam], [ca.vertcat(z[0] ** 2 - P, z[1] + lam, z[0] * z[1])])


def _probe(cache, what="fun"):
    """The probe above in a fresh interpreter: (exit code, its JSON or None, stderr)."""
    env = dict(os.environ, UVMS_GYM_CACHE=str(cache))
    run = subprocess.run(
        [sys.executable, "-c", _PROBE, what], cwd=_ROOT, env=env, capture_output=True, text=True, timeout=300
    )
    return run.returncode, (json.loads(run.stdout) if run.returncode == 0 else None), run.stderr


def _only_library(cache, pattern="uvms_test_fun_*.so") -> Path:
    (lib,) = (cache / "codegen").glob(pattern)
    return lib


def _solve(nlp_or_path):
    solver = ca.nlpsol("t", "ipopt", nlp_or_path, {"ipopt.print_level": 0, "print_time": False})
    res = solver(x0=[-1.0, 2.0], p=10.0, lbg=-1.0, ubg=1.0)
    return np.asarray(res["x"]).ravel(), solver.stats()["iter_count"]


needs_cc = pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")


@needs_cc
def test_a_truncated_library_is_rebuilt_not_loaded(cache):
    code, out, err = _probe(cache)
    assert code == 0, err
    lib = _only_library(cache)
    os.truncate(lib, lib.stat().st_size // 2)  # in place, as a full disk or a killed copy leaves it
    code, out, err = _probe(cache)
    assert code == 0, f"exit status {code} (135 / -7: SIGBUS in the dynamic loader): {err}"
    assert out["external"]
    np.testing.assert_array_equal(out["y"], np.asarray(_function()(_X, _P)).ravel())
    lines = [ln for ln in err.splitlines() if "uvms_test_fun" in ln]
    assert len(lines) == 1 and "truncated or overwritten" in lines[0] and "rebuilt" in lines[0], err
    assert codegen.check_library(lib) is None


@needs_cc
def test_a_garbage_library_is_rebuilt_with_one_warning(cache, caplog):
    assert _probe(cache)[0] == 0
    lib = _only_library(cache)
    replace_bytes(lib, b"not a shared library\n" * 400)
    fun = _function()
    fast = codegen.compiled(fun)
    assert fast.is_a("External")
    np.testing.assert_array_equal(np.asarray(fast(_X, _P)), np.asarray(fun(_X, _P)))
    (warning,) = codegen_warnings(caplog)
    assert lib.name in warning and "rebuilt" in warning
    assert lib.read_bytes()[:4] == b"\x7fELF"


@needs_cc
def test_a_library_without_its_hash_record_is_rebuilt(cache, caplog):
    assert _probe(cache)[0] == 0
    lib = _only_library(cache)
    record = lib.with_name(lib.name + ".sha256")
    record.unlink(missing_ok=True)
    inode = lib.stat().st_ino
    fun = _function()
    fast = codegen.compiled(fun)
    assert fast.is_a("External")
    np.testing.assert_array_equal(np.asarray(fast(_X, _P)), np.asarray(fun(_X, _P)))
    (warning,) = codegen_warnings(caplog)
    assert "no hash record" in warning and "rebuilt" in warning
    assert lib.stat().st_ino != inode and record.is_file()  # replaced, not trusted


_FAKE_CC = r"""#!/bin/sh
for a in "$@"; do case "$a" in *.c) src="$a";; esac; done
while [ "$1" != "-o" ]; do shift; done
{ printf 'not a library '; grep -o 'UVMS_GYM_CACHE_KEY=[^"]*' "$src" | tr -d '\n'; printf '\000'; } > "$2"
"""


@needs_cc
def test_a_library_that_never_loads_falls_back_once_and_is_not_kept(cache, monkeypatch, caplog, tmp_path):
    fake = tmp_path / "fake-cc"  # "compiles" every source into garbage that carries its key, so it passes the checks
    fake.write_text(_FAKE_CC)
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    fun = _function("uvms_test_never_loads")
    assert codegen.compiled(fun) is fun
    (warning,) = codegen_warnings(caplog)
    assert "loading" in warning and "virtual machine" in warning
    assert not list((cache / "codegen").glob("*.so"))  # nothing left for the next process to load


@needs_cc
def test_a_garbage_nlp_library_is_rebuilt(cache, caplog):
    code, out, err = _probe(cache, "nlp")
    assert code == 0, err
    path = _only_library(cache, "uvms_test_nlp_*.so")
    assert Path(out["path"]).name.endswith(path.name)  # the probe's private copy of the cached library
    replace_bytes(path, b"\x7fELF" + b"\0" * 4000)
    again = codegen.compiled_nlp("uvms_test_nlp", _tiny_nlp())
    assert again is not None and Path(again).read_bytes() == path.read_bytes()  # the rebuilt library's bytes
    assert path.read_bytes()[:4] == b"\x7fELF" and codegen.check_library(path) is None
    (warning,) = codegen_warnings(caplog)
    assert path.name in warning and "rebuilt" in warning
    x, iters = _solve(again)
    x_ref, iters_ref = _solve(_tiny_nlp())
    assert iters == iters_ref
    np.testing.assert_allclose(x, x_ref, atol=1e-12)


@needs_cc
def test_hover_problem_keeps_its_checked_nlp_library_when_the_cache_is_damaged(spec, cache, caplog):
    from uvms_gym.optim import HoverProblem

    problem = HoverProblem(spec, compiled=True)
    problem.scaled.nlp = _tiny_nlp()  # stands in for the (scaled) hovering NLP nlp_source compiles: a second, not ten
    path = problem.nlp_source()
    assert isinstance(path, str) and not codegen_warnings(caplog)
    lib = _only_library(cache, "uvms_hover_nlp_*.so")
    good = lib.read_bytes()
    assert Path(path).read_bytes() == good and Path(path).resolve() != lib.resolve()  # a private copy is loaded
    replace_bytes(lib, b"garbage" * 1000)  # damaged after the problem compiled it
    again = problem.nlp_source()
    assert again == path and Path(again).read_bytes() == good  # what the solver loads is what was checked
    assert not codegen_warnings(caplog)
    x, iters = _solve(again)
    x_ref, iters_ref = _solve(_tiny_nlp())
    assert iters == iters_ref
    np.testing.assert_allclose(x, x_ref, atol=1e-12)
    other = HoverProblem(spec, compiled=True)  # a new problem checks the cache again, and repairs it
    other.scaled.nlp = _tiny_nlp()
    assert Path(other.nlp_source()).read_bytes() == lib.read_bytes() and lib.read_bytes()[:4] == b"\x7fELF"
    (warning,) = codegen_warnings(caplog)
    assert lib.name in warning and "rebuilt" in warning


@needs_cc
def test_a_garbage_chord_library_is_rebuilt(cache, caplog):
    from uvms_gym.planning._chord import chord_library

    code, out, err = _probe(cache, "chord")
    assert code == 0 and out["chord"], err
    lib = _only_library(cache, "uvms_test_residual_chord_*.so")
    replace_bytes(lib, b"\x7fELF" + b"garbage" * 500)
    residual = _tiny_residual()
    chord = chord_library(residual)
    assert chord is not None
    (warning,) = codegen_warnings(caplog)
    assert lib.name in warning and "rebuilt" in warning
    z, P, lam = [0.4, -0.3], [0.2], [1.5]
    np.testing.assert_array_equal(np.asarray(chord.residual()(z, P, lam)), np.asarray(residual(z, P, lam)))
    # The driver's chord loop on r(z) = (z0^2 - P, z1) against the same loop in numpy.
    z0, tol, U_inv = np.array(z), np.full(2, 1e-12), np.linalg.inv([[2 * z[0], 0.0], [0.0, 1.0]])
    ctx = chord.context(np.zeros(0), np.array([0, 1]), np.zeros(2), tol, U_inv)
    k = ctx.run(z0, np.array(P), 0, 100)
    zn, kn = z0.copy(), 0
    while np.any(np.abs(r := np.asarray(residual(zn, P, [0.0])).ravel()[:2]) > tol):
        zn, kn = zn - U_inv @ r, kn + 1
    assert k == kn > 0
    np.testing.assert_allclose(ctx.z, zn, rtol=0, atol=1e-14)


@pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")
def test_a_compile_is_announced_once_and_a_cache_hit_is_quiet(cache, capfd, tmp_path):
    fun = _function("uvms_test_notice")
    cg = ca.CodeGenerator("uvms_test_notice.c", {"with_header": False})
    cg.add(fun)
    cg.generate(str(tmp_path) + os.sep)  # the source codegen.compiled writes
    source = (tmp_path / "uvms_test_notice.c").read_bytes()
    assert codegen.needs_compiling("uvms_test_notice", source)
    before = len(codegen.compile_events())
    codegen.compiled(fun)
    err = capfd.readouterr().err
    assert err.count("uvms-gym: compiling") == 1 and "uvms_test_notice" in err, err
    assert [name for name, _ in codegen.compile_events()[before:]] == ["uvms_test_notice"]
    assert not codegen.needs_compiling("uvms_test_notice", source)
    codegen.compiled(fun)  # the cache hits: nothing is said
    assert "compiling" not in capfd.readouterr().err
    assert len(codegen.compile_events()) == before + 1


def test_the_notice_names_what_is_compiled():
    assert codegen.describe_library("uvms_hover_nlp")[0] == "the NLP's C code"
    assert codegen.describe_library("uvms_verify_ext")[0] == "the C++ verification kernel"
    assert codegen.describe_library("uvms_ipl_loop")[0] == "the interior point loop"
    assert codegen.describe_library("uvms_kkt_residual_chord")[0] == "the tracker's chord corrector"
    assert "minute" in codegen.describe_library("uvms_verify_ext")[1]
