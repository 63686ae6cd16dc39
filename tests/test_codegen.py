"""Compiled CasADi functions: identical to the virtual machine's, and a clean fallback without a compiler."""

import casadi as ca
import numpy as np
import pytest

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
    assert fast.solve(np.zeros(6), solver="sqp").status in {"success", "failed"}  # SQP keeps the symbolic NLP


def test_compiled_problem_without_a_compiler_stays_symbolic(spec, cache, monkeypatch):
    from uvms_gym.optim import HoverProblem

    monkeypatch.setenv("UVMS_GYM_CODEGEN", "0")
    problem = HoverProblem(spec, compiled=True)
    assert isinstance(problem.nlp_source(), dict)
    assert problem.solve(np.zeros(6)).success
