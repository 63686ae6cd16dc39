"""The sensitivity tracker at a degenerate vertex (thesis sec. 3.4, Fig. 3.2).

From the default start the case-1 path's optimum at w = 0.9 is the force vertex lam = [lam_f, 0]:
near the goal more rows are active there than their rank (LICQ fails). The tracker keeps an
independent subset of them on which the point's multipliers keep their signs, and tracks the
optimum along the vertex as it does at a regular point: every tracked step verified and at an
exact re-solve's objective.
"""

import numpy as np
import pytest

from uvms_gym.optim import TOLERANCE
from uvms_gym.planning import linearize, plan
from uvms_gym.planning.kkt import TOL_MULT, kkt_functions, mult_tol

DEGENERATE_FROM = 61  # from this pose on the force vertex of the case-1 path is degenerate


@pytest.fixture(scope="module")
def force_vertex_plans(problem, case1_path):
    """The tracker and exact re-solves along the case-1 path, both from the default start."""
    trk = plan(problem, case1_path, method="sensitivity", w=0.9)
    res = plan(problem, case1_path, method="resolve", w=0.9)
    return trk, res


def test_the_force_vertex_is_degenerate_and_linearizes(problem, case1_path):
    """At the goal more rows are active than their rank; the linearization keeps an independent
    subset whose re-fitted multipliers keep the signs of their bounds and fit the gradient."""
    pose = case1_path[-1]
    sol = problem.solve(pose, w=0.9)
    assert sol.success
    assert sol.x[problem.idx["lam"]][1] == pytest.approx(0.0, abs=1e-6)  # lam_mu at its bound
    P = problem.parameters(pose, w=0.9)
    lin = linearize(problem, sol.x, sol.lam_x, sol.lam_g, P)
    assert not isinstance(lin, str), lin
    assert lin.dropped  # a dependent active row was left out
    k = kkt_functions(problem)(sol.x, P, sol.lam_g)
    A = lin.active.jacobian(k["jac_g"])
    assert np.linalg.matrix_rank(A / np.linalg.norm(A, axis=1, keepdims=True), 1e-8) == A.shape[0]
    tm = mult_tol(k["grad_f"], TOL_MULT)
    assert np.all(lin.mu * lin.sign >= -tm)
    np.testing.assert_allclose(k["grad_f"] + A.T @ lin.mu, 0.0, atol=1e-6 * max(1.0, np.abs(k["grad_f"]).max()))


def test_tracker_follows_the_degenerate_force_vertex(problem, force_vertex_plans):
    trk, res = force_vertex_plans
    assert trk.success and res.success
    tail = trk.steps[DEGENERATE_FROM:]
    assert not any("degenerate" in s.note for s in tail), [s.note for s in tail if s.note]
    # Along the vertex only a constraint becoming active may call for a re-solve.
    resolved = [s for s in tail if s.exact_solve]
    assert all(s.note.startswith("inactive constraint") for s in resolved), [s.note for s in resolved]
    assert len(resolved) <= len(tail) // 10
    tracked = [(k, s) for k, s in enumerate(trk.steps) if not s.exact_solve]
    assert len(tracked) >= 0.85 * len(trk.steps)
    for k, s in tracked:  # each tracked step verified and at the exact re-solve's optimum
        assert s.status == "success" and s.max_violation <= TOLERANCE
        ref = res.steps[k].objective
        assert abs(s.objective - ref) <= 1e-6 * max(abs(ref), 1e-12), (k, s.objective, ref)
