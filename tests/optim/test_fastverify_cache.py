"""The C++ verification kernel's cached library: checked before it is loaded, repaired by ``uvms-gym build``.

Compiling the real kernel takes over a minute, so these tests build a stub exporting its three entry
points through the same path (``fastverify.build`` -> ``codegen.build_library``), or truncate a copy
of the kernel already built in the user's cache; they never damage the user's cache itself.
"""

import hashlib
import os
import shutil
import subprocess
import sys
from types import SimpleNamespace

import pytest

from tests.cache_helpers import MARKER_ENV, codegen_warnings, plant_library, recorded_key, replace_bytes
from tests.test_codegen import _function, _tiny_nlp
from uvms_gym import codegen
from uvms_gym.optim import fastverify

_STUB = b"""
#ifdef __cplusplus
extern "C" {
#endif
void* uvms_verifier_new(const char* a, long na, const char* b, long nb, long ee, void* frames, int n, int p, int m,
                        void* limits) { return 0; }
void uvms_verifier_free(void* handle) {}
int uvms_verify(void* handle, void* in, long flags, void* out) { return 0; }
#ifdef __cplusplus
}
#endif
"""
_CXX = next((c for c in ("c++", "g++", "clang++") if shutil.which(c)), None)


@pytest.fixture
def stub_kernel(tmp_path, monkeypatch):
    """A temporary cache, and a kernel "source" that compiles in a fraction of a second."""
    if _CXX is None or codegen.compiler() is None:
        pytest.skip("no C/C++ compiler")
    monkeypatch.setenv("UVMS_GYM_CACHE", str(tmp_path))
    monkeypatch.delenv("UVMS_GYM_FAST_VERIFY", raising=False)
    monkeypatch.setattr(fastverify, "_command", lambda: (_CXX, codegen.FLAGS, (), ""))
    monkeypatch.setattr(fastverify, "_source", lambda: _STUB)
    monkeypatch.setattr(fastverify, "_LIB", [])  # this process's loaded kernel is left alone
    return tmp_path


def test_a_damaged_kernel_is_not_loaded_and_build_repairs_it(stub_kernel, caplog):
    path = fastverify.build()
    replace_bytes(path, b"not a shared library\n" * 200)
    assert not fastverify.available()  # the Python checks stand in
    (warning,) = codegen_warnings(caplog)
    assert path.name in warning and "uvms-gym build" in warning
    assert not fastverify.available() and len(codegen_warnings(caplog)) == 1  # once per process
    assert fastverify.build() == path  # rebuilt, not returned as it was
    assert path.read_bytes()[:4] == b"\x7fELF" and codegen.check_library(path) is None
    assert fastverify.available()


def test_a_truncated_kernel_does_not_kill_the_process(tmp_path):
    built = fastverify._library_file()  # the user's, if `uvms-gym build` has run; only copied
    if built is None:
        pytest.skip("the C++ verification is not built here")
    lib = tmp_path / "codegen" / built.name
    lib.parent.mkdir()
    data = built.read_bytes()
    lib.write_bytes(data[: len(data) // 2])
    lib.with_name(lib.name + ".sha256").write_text(f"{hashlib.sha256(data).hexdigest()}  {lib.name}\n")
    env = dict(os.environ, UVMS_GYM_CACHE=str(tmp_path))
    env.pop("UVMS_GYM_FAST_VERIFY", None)
    script = "from uvms_gym.optim import fastverify; print(fastverify.available())"
    run = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, f"exit status {run.returncode} (135 / -7: SIGBUS in the dynamic loader): {run.stderr}"
    assert run.stdout.strip() == "False"
    lines = [ln for ln in run.stderr.splitlines() if built.name in ln]
    assert len(lines) == 1 and "truncated or overwritten" in lines[0] and "Python checks" in lines[0]


@pytest.fixture
def tiny_build(stub_kernel, monkeypatch):
    """``uvms-gym build`` on the stub kernel, with tiny stand-ins for the NLP and tracker functions."""
    import uvms_gym.optim
    import uvms_gym.planning

    class TinyProblem:  # the hovering NLP and the tracker are slow to compile; tiny ones take the same path
        def __init__(self, spec, compiled):
            self.spec = spec

        def nlp_source(self):
            return codegen.compiled_nlp("uvms_hover_nlp", _tiny_nlp()) or {}

    def kkt_functions(problem):
        fast = codegen.compiled(_function())
        return SimpleNamespace(chord=fast if fast.is_a("External") else None)

    monkeypatch.setattr(uvms_gym.optim, "HoverProblem", TinyProblem)
    monkeypatch.setattr(uvms_gym.planning, "kkt_functions", kkt_functions)
    return stub_kernel


def test_build_command_reports_and_repairs_damaged_libraries(tiny_build, capsys):
    from uvms_gym.cli import main

    stub_kernel = tiny_build
    assert main(["build"]) == 0
    first = capsys.readouterr().out
    assert "C++ verification:" in first and "compiled C" in first and "repaired" not in first
    root = stub_kernel / "codegen"
    (kernel,) = root.glob("uvms_verify_ext_*.so")
    (nlp,) = root.glob("uvms_hover_nlp_*.so")
    (fun,) = root.glob("uvms_test_fun_*.so")
    replace_bytes(kernel, kernel.read_bytes()[:1000])
    replace_bytes(nlp, b"garbage" * 100)
    fun.with_name(fun.name + ".sha256").unlink(missing_ok=True)
    stale = root / "uvms_other_0123456789abcdef.so"  # damaged, and nothing here builds it
    stale.write_bytes(b"garbage")
    assert main(["build"]) == 0
    out = capsys.readouterr().out
    for lib in (kernel, nlp, fun):
        assert f"repaired {lib}" in out
        assert codegen.check_library(lib) is None
    assert f"removed {stale}" in out and not stale.exists()
    assert f"C++ verification: {kernel}" in out and "compiled C" in out


@pytest.mark.parametrize("attack", ["group-writable kernel", "kernel owned by nobody", "world-writable cache"])
def test_build_does_not_call_a_planted_kernel_healthy(tiny_build, monkeypatch, capsys, attack):
    """A kernel planted with a matching record is neither loaded nor reported healthy by `uvms-gym build`."""
    from uvms_gym.cli import main

    if attack == "kernel owned by nobody" and (not hasattr(os, "geteuid") or os.geteuid() != 0):
        pytest.skip("'another user' is simulated with chown to uid 65534 (nobody), which needs root")
    marker = tiny_build / "planted-code-ran"
    monkeypatch.setenv(MARKER_ENV, str(marker))
    kernel = fastverify.build()  # genuine, not loaded by this process
    plant_library(kernel, _STUB.decode(), recorded_key(kernel))
    if attack == "group-writable kernel":
        kernel.chmod(0o664)
    elif attack == "kernel owned by nobody":
        os.chown(kernel, 65534, 65534)
    else:
        kernel.parent.chmod(0o777)
    assert main(["build"]) == 0
    out = capsys.readouterr().out
    assert not marker.exists(), "the planted kernel was loaded: its constructor ran"
    assert "C++ verification:" in out
    if attack == "world-writable cache":  # built and loaded in a private directory; the cache is left alone
        assert f"C++ verification: {kernel}" not in out and kernel.exists()
    else:  # repaired in place
        assert f"repaired {kernel}" in out and f"C++ verification: {kernel}" in out
        assert codegen.check_library(kernel) is None and kernel.stat().st_uid == os.geteuid()


def test_needs_build_says_whether_build_compiles_and_build_announces_it(stub_kernel, capfd):
    assert fastverify.needs_build()
    fastverify.build()
    err = capfd.readouterr().err
    assert "uvms-gym: compiling the C++ verification kernel (about a minute" in err, err
    assert not fastverify.needs_build()
    fastverify.build()  # a cache hit: quiet
    assert "compiling" not in capfd.readouterr().err
