"""Fixtures of the planning tests: the Girona500 case-1 path at w = 0.9, and its regular vertices.

At w = 0.9 the global optimum of the thesis's objective along the case-1 path is the force vertex
lam = [lam_f, 0]: lam_mu sits at its bound and, near the goal, LICQ fails there, so the KKT
sensitivities of thesis eqs. 3.42-3.58 (which need a regular point) are not defined at it. The
thesis's own branch, the wrist-limited vertex (lam_mu at the wrist roll's torque cap), is a
regular local optimum: :func:`regular_vertex` pins a solve on it with an explicit start, so the
tests of the sensitivities and the tracker test them where their theory holds.
"""

import numpy as np
import pytest

from uvms_gym.eval.case_studies import CASES
from uvms_gym.optim import HoverProblem, Solution
from uvms_gym.planning import ee_path

CASE1_START = np.array(CASES[1].start_pose, dtype=float)
CASE1_GOAL = np.array(CASES[1].goal_pose, dtype=float)


def regular_vertex(problem: HoverProblem, pose, w: float = 0.9) -> Solution:
    """The optimum at ``pose`` on the wrist-limited (regular) branch: solve at w = 1, where the
    moment is the whole objective and the wrist roll's torque limit caps it, then at ``w`` from that
    point (primal and dual warm start), which keeps the moment at that cap."""
    moment_first = problem.solve(pose, w=1.0)
    assert moment_first.success, moment_first.message
    sol = problem.solve(pose, w=w, start=moment_first)
    assert sol.success, sol.message
    return sol


@pytest.fixture(scope="package")
def problem(spec):
    return HoverProblem(spec, w=0.9)


@pytest.fixture(scope="package")
def case1_path():
    return ee_path(CASE1_START, CASE1_GOAL, 100)


@pytest.fixture(scope="package")
def case1_first(problem, case1_path):
    """The regular vertex at the case-1 path's first pose: the start of the paths planned on that branch."""
    return regular_vertex(problem, case1_path[0])


@pytest.fixture(scope="package")
def case1_resolve(problem, case1_path, case1_first):
    """Exact re-solves along the case-1 path on the regular branch (each from the previous optimum)."""
    from uvms_gym.planning import plan

    return plan(problem, case1_path, method="resolve", w=0.9, start=case1_first)
