"""optim/solvers.py: the three solvers reach the same optimum; IPOPT instances are cached per problem."""

import gc
import weakref

import numpy as np
import pytest

from uvms_gym.eval.case_studies import CASES
from uvms_gym.optim import SOLVERS, HoverProblem
from uvms_gym.optim import solvers as solvers_module

GOAL = list(CASES[1].goal_pose)


@pytest.fixture(scope="module")
def problem(spec):
    return HoverProblem(spec)


@pytest.fixture(scope="module")
def optimum(problem):
    sol = problem.solve(GOAL, start="policy", solver="ipopt")  # the IPOPT optimum the others must reach
    assert sol.success, sol.message
    return sol


@pytest.mark.parametrize("solver", [s for s in SOLVERS if s != "ipopt"])
def test_other_solvers_reach_the_ipopt_optimum(problem, optimum, solver):
    start = optimum.x.copy()
    start[problem.idx["q"]] += 0.05
    sol = problem.solve(GOAL, start=start, solver=solver)
    assert sol.success, sol.message
    assert sol.solver == solver
    assert sol.objective == pytest.approx(optimum.objective, rel=1e-5)


def test_ipopt_instances_are_this_modules_cache_and_go_with_the_problem(spec):
    problem = HoverProblem(spec)
    problem.solve(GOAL, solver="ipopt")
    problem.solve(GOAL, solver="ipopt")  # reuses the instance
    assert len(solvers_module._IPOPT_INSTANCES[problem]) == 1
    assert not any("solver" in k for k in vars(problem))  # nothing written onto the problem
    ref = weakref.ref(problem)
    del problem
    gc.collect()
    assert ref() is None  # the cache does not keep a problem alive


def test_sqp_is_rebuilt_for_every_solve(problem):
    # sqpmethod carries its quasi-Newton state between calls: two identical solves must agree
    a, b = problem.solve(GOAL, solver="sqp"), problem.solve(GOAL, solver="sqp")
    assert (a.status, a.iterations) == (b.status, b.iterations)
    np.testing.assert_array_equal(a.x, b.x)
