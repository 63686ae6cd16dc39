"""optim/auto.py and optim/polish.py: the certified fast path, its fallback to IPOPT and its path label."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uvms_gym.optim import SOLVERS, HoverProblem
from uvms_gym.optim import auto as auto_module
from uvms_gym.optim.polish import TOL, PolishResult, interior_point
from uvms_gym.optim.solvers import SolverOutput, run_solver
from uvms_gym.tasks import Task, sample_tasks

TASKS = sample_tasks(12, seed=17)


@pytest.fixture(scope="module")
def problem(spec):
    return HoverProblem(spec)


def _kwargs(task: Task) -> dict:
    return dict(w=task.w, force_axis=task.force_axis, moment_axis=task.moment_axis)


def _params(problem, task: Task) -> np.ndarray:
    return problem.parameters(task.pose, task.w, task.force_axis, task.moment_axis)


def _policy_start(problem, task: Task) -> np.ndarray:
    return problem.provider("policy").start(problem, task)


def _kkt_residuals(problem, x, lam_x, lam_g, P) -> tuple[float, float, float]:
    """(stationarity, worst constraint violation, worst wrongly signed multiplier) in CasADi's convention,
    of the scaled NLP the solvers run on (``problem.scaled``: where the interior point's certificate is
    stated) at the SI point and multipliers."""
    sp, sc = problem.scaled, problem.scaling
    x = sc.x_to_scaled(x)
    lam_x, lam_g = sc.duals_to_scaled(lam_x, lam_g)
    _, g_fun, grad_f_fun, jac_g_fun = sp.functions()
    grad = np.asarray(grad_f_fun(x, P)).ravel()
    jac = np.asarray(jac_g_fun(x, P).full())
    g = np.asarray(g_fun(x, P)).ravel()
    stat = float(np.max(np.abs(grad + jac.T @ lam_g + lam_x)))
    viol = float(max(np.max(sp.lbg - g), np.max(g - sp.ubg), np.max(sp.lbx - x), np.max(x - sp.ubx)))
    # a multiplier pushing on a bound that is not there (infinite) or from the wrong side
    wrong = 0.0
    for lam, lo, hi in ((lam_g, sp.lbg, sp.ubg), (lam_x, sp.lbx, sp.ubx)):
        wrong = max(wrong, float(np.max(np.where(np.isinf(hi), np.maximum(lam, 0), 0), initial=0)))
        wrong = max(wrong, float(np.max(np.where(np.isinf(lo), np.maximum(-lam, 0), 0), initial=0)))
    return stat, viol, wrong


def test_auto_is_a_solver_and_the_policy_default(problem):
    assert "auto" in SOLVERS
    task = TASKS[0]
    sol = problem.solve(task.pose, start="policy", **_kwargs(task))
    assert sol.solver == "auto" and sol.route in auto_module.ROUTES
    assert problem.solve(task.pose, start="cold", max_iter=3, **_kwargs(task)).solver == "ipopt"
    with pytest.raises(ValueError, match="route"):
        run_solver(problem, "auto", problem.cold_start(), _params(problem, task), None, 10)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), start=st.sampled_from(["policy", "nearest", "cold"]))
def test_auto_never_reports_an_unverified_success(problem, seed, start):
    task = sample_tasks(1, seed=seed)[0]
    sol = problem.solve(task.pose, start=start, solver="auto", **_kwargs(task))
    if sol.success:
        report = problem.verify(sol, task.pose, **_kwargs(task))
        assert report.ok and report.max_violation <= 1e-6, report.worst
        if sol.route == "interior":  # the fast path's point is also a KKT point
            stat, viol, wrong = _kkt_residuals(problem, sol.x, sol.lam_x, sol.lam_g, _params(problem, task))
            assert stat <= 1e-6 and viol <= 1e-8 and wrong == 0.0, (stat, viol, wrong)
    else:
        assert sol.route in ("ipopt", "")  # a failure is IPOPT's verdict (or proven before any solve)


@pytest.mark.parametrize("task", TASKS[:6], ids=lambda t: f"w{t.w}")
def test_the_path_label_says_which_path_produced_the_point(problem, task):
    sol = problem.solve(task.pose, start="policy", solver="auto", **_kwargs(task))
    if sol.proven_infeasible:
        assert sol.route == ""
        return
    fast = interior_point(problem).solve(_policy_start(problem, task), _params(problem, task))
    verified = fast.certified and problem.verify_point(
        fast.x[problem.idx["eta"]], fast.x[problem.idx["q"]], fast.x[problem.idx["lam"]], task.pose,
        fast.x[problem.idx["u"]], task.force_axis, task.moment_axis,
    ).ok  # fmt: skip
    assert sol.route == ("interior" if verified else "ipopt")
    if verified:
        assert np.allclose(sol.x[6:], fast.x[6:]) and sol.iterations == fast.iterations
        assert fast.kkt_error <= TOL


def _failing(*args, **kwargs) -> PolishResult:
    raise AssertionError("replaced in the test")


@pytest.mark.parametrize("start", ["policy", "cold"])
def test_every_fallback_returns_ipopts_optimum_from_the_same_start(problem, monkeypatch, start):
    """With the fast path forced to fail everywhere, auto is IPOPT from the same start."""

    class Never:
        def solve(self, x0, P):
            return PolishResult(
                np.asarray(x0, float), np.zeros(problem.nx), np.zeros(problem.ng), 3, False, "forced", 1.0
            )

    monkeypatch.setattr(auto_module, "interior_point", lambda p: Never())
    for task in TASKS[:5]:
        x0 = _policy_start(problem, task) if start == "policy" else start
        a = problem.solve(task.pose, start=x0, solver="auto", **_kwargs(task))
        b = problem.solve(task.pose, start=x0, solver="ipopt", **_kwargs(task))
        assert a.route == ("ipopt" if not a.proven_infeasible else "")
        assert a.status == b.status and a.success == b.success
        assert abs(a.objective - b.objective) <= 1e-6 * max(1.0, abs(b.objective))
        if not a.proven_infeasible:
            assert a.iterations == b.iterations + 3  # the failed attempt's iterations are counted
            assert "forced" in a.message


def test_natural_fallbacks_match_ipopt(problem):
    """From the cold start the fast path often cannot certify; each such fallback is IPOPT's solve."""
    fallbacks = 0
    for task in TASKS:
        a = problem.solve(task.pose, start="cold", solver="auto", **_kwargs(task))
        if a.route != "ipopt":
            continue
        fallbacks += 1
        b = problem.solve(task.pose, start="cold", solver="ipopt", **_kwargs(task))
        assert (a.status, a.success) == (b.status, b.success)
        assert abs(a.objective - b.objective) <= 1e-6 * max(1.0, abs(b.objective))
    assert fallbacks > 0  # the cold start exercises the fallback


def test_multistart_fallback_is_labelled(problem, monkeypatch):
    """auto.solve(multistart=k): when the fast path and IPOPT both fail, the best of k random IPOPT starts."""

    class Never:
        def solve(self, x0, P):
            return PolishResult(
                np.asarray(x0, float), np.zeros(problem.nx), np.zeros(problem.ng), 0, False, "forced", 1.0
            )

    def failed_ipopt(problem, solver, x0, P, duals, max_iter, cold=False):
        return SolverOutput(np.asarray(x0, float), None, None, 1, False, False, "forced failure")

    monkeypatch.setattr(auto_module, "interior_point", lambda p: Never())
    monkeypatch.setattr(auto_module, "run_solver", failed_ipopt)  # the fallback inside auto only
    task = next(t for t in TASKS if not problem.unreachable_reason(t.pose))
    assert auto_module.solve(problem, task.pose, start="policy", **_kwargs(task)).route == "ipopt"
    sol = auto_module.solve(problem, task.pose, start="policy", multistart=6, **_kwargs(task))
    assert sol.solver == "auto" and sol.route == "multistart" and sol.success
    assert problem.verify(sol, task.pose, **_kwargs(task)).ok
