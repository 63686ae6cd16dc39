"""The planners' exact solves run the certified ``auto`` route by default, IPOPT behind it.

The paths start at the case-1 path's regular vertex (conftest.regular_vertex), the thesis's
wrist-limited branch: the global optimum at w = 0.9 is a degenerate force vertex, where neither the
tracker's theory (eqs. 3.42-3.58) nor a unique configuration to compare the two solvers' paths holds.
"""

import json

import numpy as np
import pytest

from uvms_gym.optim import TOLERANCE
from uvms_gym.optim import auto as auto_module
from uvms_gym.optim.polish import PolishResult
from uvms_gym.planning import plan

from .test_planner import _reverify

N_POSES = 25  # the pure predictor re-solves at most of these poses of the case-1 path
FORCED_ITERATIONS = 3


def _exact(res):
    return [s for s in res.steps if s.exact_solve]


def _same_results(a, b, same_pattern: bool = True):
    """Step by step the same status and objective (1e-6) and, if asked, the same tracked/exact pattern
    (points equal to solver tolerance can still put a borderline tracked step on the other side)."""
    assert [s.status for s in a.steps] == [s.status for s in b.steps]
    if same_pattern:
        assert [s.exact_solve for s in a.steps] == [s.exact_solve for s in b.steps]
    for s, t in zip(a.steps, b.steps, strict=True):
        assert abs(s.objective - t.objective) <= 1e-6 * max(1.0, abs(t.objective))


@pytest.fixture(scope="module")
def predictor_auto(problem, case1_path, case1_first):
    return plan(problem, case1_path[:N_POSES], method="sensitivity", w=0.9, corrector=False, start=case1_first)


@pytest.fixture(scope="module")
def predictor_ipopt(problem, case1_path, case1_first):
    poses = case1_path[:N_POSES]
    return plan(problem, poses, method="sensitivity", w=0.9, corrector=False, solver="ipopt", start=case1_first)


def test_resolves_use_auto_by_default_and_are_verified(problem, predictor_auto, case1_resolve):
    for res in (predictor_auto, case1_resolve):
        assert res.solver == "auto" and res.success
        assert all(s.route in ("interior", "ipopt") for s in _exact(res))
        assert all(s.route == "" for s in res.steps if not s.exact_solve)
        for step in _exact(res):  # the same independent verification as any other solve
            report = _reverify(problem, step)
            assert report.ok and report.max_violation == pytest.approx(step.max_violation, abs=1e-12)
        assert res.max_violation.max() <= TOLERANCE
    resolves = [s for k, s in enumerate(predictor_auto.steps) if s.exact_solve and k > 0]
    assert len(resolves) >= N_POSES // 2  # the pure predictor re-solves from its predictions
    # From a prediction (or the last optimum) the interior point certifies the re-solves here.
    assert all(s.route == "interior" for s in resolves)
    assert all(s.route == "interior" for s in case1_resolve.steps[1:])
    d = json.loads(json.dumps(predictor_auto.to_dict()))
    assert d["solver"] == "auto" and [s["route"] for s in d["steps"]] == [s.route for s in predictor_auto.steps]


def test_ipopt_stays_selectable_and_gives_the_same_path(
    problem, case1_path, case1_first, case1_resolve, predictor_auto, predictor_ipopt
):
    assert predictor_ipopt.solver == "ipopt" and predictor_ipopt.success
    assert all(s.route == "" for s in predictor_ipopt.steps)
    _same_results(predictor_auto, predictor_ipopt, same_pattern=False)
    ipopt = plan(problem, case1_path, method="resolve", w=0.9, solver="ipopt", start=case1_first)
    assert ipopt.success and all(s.route == "" for s in ipopt.steps)
    _same_results(case1_resolve, ipopt)
    np.testing.assert_allclose(case1_resolve.q, ipopt.q, atol=1e-6)
    with pytest.raises(ValueError, match="solver"):
        plan(problem, case1_path[:2], solver="magic")


class _Never:
    """An interior point that never certifies (after FORCED_ITERATIONS iterations)."""

    def __init__(self, problem):
        self.problem = problem

    def solve(self, x0, P):
        pr = self.problem
        x = np.asarray(x0, float)
        return PolishResult(x, np.zeros(pr.nx), np.zeros(pr.ng), FORCED_ITERATIONS, False, "forced", 1.0)


@pytest.mark.parametrize("method", ["resolve", "sensitivity"])
def test_forced_fallback_is_ipopt_and_labelled(problem, case1_path, case1_first, predictor_ipopt, monkeypatch, method):
    """With the interior point failing everywhere, every exact solve is IPOPT's from the same start."""
    kwargs = dict(method=method, w=0.9) | ({"corrector": False} if method == "sensitivity" else {})
    poses = case1_path[:N_POSES]
    ref = (
        predictor_ipopt
        if method == "sensitivity"
        else plan(problem, poses, solver="ipopt", start=case1_first, **kwargs)
    )
    monkeypatch.setattr(auto_module, "interior_point", _Never)
    res = plan(problem, poses, start=case1_first, **kwargs)
    assert res.solver == "auto" and res.success
    assert len(_exact(res)) > 1
    assert all(s.route == "ipopt" for s in _exact(res))
    _same_results(res, ref)
    for s, t in zip(res.steps, ref.steps, strict=True):
        if s.exact_solve:  # the failed attempt's iterations are counted (each solve succeeded at its first start)
            assert s.iterations == t.iterations + FORCED_ITERATIONS
