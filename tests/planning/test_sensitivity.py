"""KKT sensitivities (thesis eqs. 3.79-3.82) checked three ways, and degeneracy detection.

1. the thesis formula S = U^-1 V (and its vertex form, eq. 3.58);
2. CasADi's own derivative of the nlpsol solution: ``nlpsol.forward(14)``, CasADi's parametric
   sensitivity of IPOPT's solution, with the active set taken from the multiplier signs;
3. central finite differences of re-solved optima.

The points checked are regular vertices of the case-1 path on the wrist-limited branch
(:func:`~tests.planning.conftest.regular_vertex`), not the solver's default optimum there: at w = 0.9
the global optimum is the force vertex, where lam_mu sits at its bound and LICQ fails near the goal,
and the theory of eqs. 3.42-3.58 needs a regular point.
"""

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from uvms_gym.planning import Prediction, kkt_functions, linearize, newton_correct, sensitivities

from .conftest import CASE1_GOAL, CASE1_START, regular_vertex


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))


@pytest.fixture(scope="module", params=[0, 50, 99], ids=["start", "middle", "goal"])
def point(request, problem, case1_path):
    """A regular vertex on the case-1 path (the global optimum at w = 0.9 is degenerate: see the module)."""
    pose = case1_path[request.param]
    sol = regular_vertex(problem, pose)
    sens = sensitivities(problem, sol, pose, w=0.9)
    return pose, sol, sens


def test_case_study_optima_are_regular_vertices(problem, point):
    pose, sol, sens = point
    assert not sens.degenerate, sens.reasons
    # The l1 optimum is a vertex: as many active constraints as variables (thesis "case 1").
    assert sens.active.size == problem.nx
    assert sens.reduced_hessian_min_eig is None
    # The solvers stop at their tolerance on the scaled NLP, which leaves an active thrust ~1e-7 N inside
    # its bound: the vertex itself is one Newton step on that active set away (a tiny step), and there
    # the KKT residuals in SI vanish.
    vertex, _ = newton_correct(problem, sens.active, Prediction(x=sol.x, lam_x=sol.lam_x, lam_g=sol.lam_g, P=sens.P))
    assert np.max(np.abs(vertex.x - sol.x)) < 1e-6
    at_vertex = sensitivities(problem, replace(sol, x=vertex.x, lam_x=vertex.lam_x, lam_g=vertex.lam_g), pose, w=0.9)
    assert not at_vertex.degenerate, at_vertex.reasons
    np.testing.assert_array_equal(at_vertex.active.g_rows, sens.active.g_rows)
    np.testing.assert_array_equal(at_vertex.active.x_rows, sens.active.x_rows)
    assert at_vertex.stationarity < 1e-7 and at_vertex.constraint_residual < 1e-8


def test_vertex_formula_eq_3_58(problem, point):
    _, _, sens = point
    k = kkt_functions(problem)(sens.x, sens.P, sens.lam_g)
    act = sens.active
    Qx = np.vstack([k["jac_g"][act.g_rows], np.eye(problem.nx)[act.x_rows]])
    Qp = np.vstack([k["jac_g_p"][act.g_rows], np.zeros((act.x_rows.size, 14))])
    np.testing.assert_allclose(sens.dx_dp, -np.linalg.solve(Qx, Qp), atol=1e-9)


def test_against_casadi_nlpsol_derivatives(problem, point):
    """CasADi differentiates the IPOPT solution itself (Nlpsol::get_forward).

    CasADi infers the active set from the multiplier signs (|lam| > min_lam). At this optimum the
    position equalities have zero multipliers (the vehicle position enters nothing else), which
    CasADi would take for inactive rows and then face a singular KKT matrix (or, called through
    ``ca.jacobian`` of a symbolic nlpsol call, an "Evaluation failed" error). So the forward
    function is fed the solution with IPOPT's ~1e-10 noise on inactive rows removed and zero
    equality multipliers nudged to 1e-9 (a change far below the tolerance checked here).
    """
    _, _, sens = point
    solver = ca.nlpsol(
        "sens_check",
        "ipopt",
        problem.nlp,
        {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "min_lam": 1e-10},
    )
    fwd = solver.forward(14)
    lam_g = sens.lam_g.copy()
    eq = problem.lbg == problem.ubg
    lam_g[eq & (np.abs(lam_g) < 1e-9)] = 1e-9
    out = fwd(
        x0=sens.x,
        p=sens.P,
        lbx=problem.lbx,
        ubx=problem.ubx,
        lbg=problem.lbg,
        ubg=problem.ubg,
        out_x=sens.x,
        out_f=0.0,
        out_g=sens.g,
        out_lam_x=sens.lam_x,
        out_lam_g=lam_g,
        out_lam_p=np.zeros(14),
        fwd_p=np.eye(14),
    )
    assert _rel(np.asarray(out["fwd_x"]), sens.dx_dp) < 1e-5
    assert _rel(np.asarray(out["fwd_lam_g"]), sens.dlam_g_dp) < 1e-5
    assert _rel(np.asarray(out["fwd_lam_x"]), sens.dlam_x_dp) < 1e-5


def test_against_finite_differences_of_resolved_optima(problem, point):
    pose, sol, sens = point
    h = 1e-4
    fd_x, fd_g, fd_lx = np.zeros((problem.nx, 6)), np.zeros((problem.ng, 6)), np.zeros((problem.nx, 6))
    for j in range(6):
        e = h * np.eye(6)[j]
        plus, minus = problem.solve(pose + e, start=sol, w=0.9), problem.solve(pose - e, start=sol, w=0.9)
        assert plus.success and minus.success
        fd_x[:, j] = (plus.x - minus.x) / (2 * h)
        fd_g[:, j] = (plus.lam_g - minus.lam_g) / (2 * h)
        fd_lx[:, j] = (plus.lam_x - minus.lam_x) / (2 * h)
    assert _rel(fd_x, sens.dx_dpose) < 1e-5
    assert _rel(fd_g, sens.dlam_g_dp[:, :6]) < 1e-5
    assert _rel(fd_lx, sens.dlam_x_dp[:, :6]) < 1e-5
    # Objective (eq. 3.37): the NLP's f is minus the wrench norm.
    fd_f = [
        -(
            problem.solve(pose + h * e, start=sol, w=0.9).objective
            - problem.solve(pose - h * e, start=sol, w=0.9).objective
        )
        / (2 * h)
        for e in np.eye(6)
    ]
    assert _rel(np.array(fd_f), sens.df_dp[:6]) < 1e-5
    # The objective weight: P[6:8] = (1 - w, w); x stays put at a vertex, the multipliers move.
    plus, minus = problem.solve(pose, start=sol, w=0.9 + h), problem.solve(pose, start=sol, w=0.9 - h)
    d_w = sens.dlam_g_dp[:, 7] - sens.dlam_g_dp[:, 6]
    assert _rel((plus.lam_g - minus.lam_g) / (2 * h), d_w) < 1e-5
    assert _rel((plus.x - minus.x) / (2 * h), sens.dx_dp[:, 7] - sens.dx_dp[:, 6]) < 1e-5


def test_prediction_and_corrector(problem, point):
    pose, sol, sens = point
    dp = np.array([0.02, -0.02, 0.01, 0.02, -0.01, 0.03])
    exact = problem.solve(pose + dp, start=sol, w=0.9)
    assert exact.success
    pred = sens.predict(dp=dp)
    err_pred = np.max(np.abs(pred.x - exact.x))
    corrected, residual = newton_correct(problem, sens.active, pred)
    err_corr = np.max(np.abs(corrected.x - exact.x))
    assert err_pred < 1e-2  # first order: O(|dp|^2)
    assert err_corr < 1e-2 * err_pred  # Newton: quadratic
    assert residual > 0


def test_degenerate_w0_is_detected(problem):
    # w = 0: lam_mu sits at its bound, and the active gradients become dependent (LICQ fails),
    # so the multipliers (and U) are not determined.
    sol = problem.solve(CASE1_GOAL, w=0.0)
    assert sol.success
    sens = sensitivities(problem, sol, CASE1_GOAL, w=0.0)
    assert sens.degenerate
    assert any("LICQ" in r for r in sens.reasons)


def test_degenerate_w1_is_detected(problem):
    # w = 1: lam_f has no cost, so the optimum is not isolated (singular reduced Hessian).
    sol = problem.solve(CASE1_GOAL, w=1.0)
    assert sol.success
    sens = sensitivities(problem, sol, CASE1_GOAL, w=1.0)
    assert sens.degenerate
    assert any("reduced Hessian" in r for r in sens.reasons)


def test_weakly_active_constraint_is_reported(problem):
    # At the regular vertex every active bound carries a multiplier, so zeroing one is the only weak one.
    sol = regular_vertex(problem, CASE1_START)
    lam_x = sol.lam_x.copy()
    i = problem.idx["q"].start + 2  # q3 at its upper limit: zero its multiplier
    lam_x[i] = 0.0
    sens = sensitivities(problem, type(sol)(**{**sol.__dict__, "lam_x": lam_x}), CASE1_START, w=0.9)
    assert sens.degenerate
    assert any("weakly active" in r and "q[2]" in r for r in sens.reasons)


def test_not_a_kkt_point_is_reported(problem):
    sol = problem.solve(CASE1_START, w=0.9)
    lam_x = sol.lam_x.copy()
    lam_x[problem.idx["q"].start] = 1.0  # a multiplier on q1, which is not at a limit
    sens = sensitivities(problem, type(sol)(**{**sol.__dict__, "lam_x": lam_x}), CASE1_START, w=0.9)
    assert sens.degenerate
    assert any("not a KKT point" in r for r in sens.reasons)


def test_functions_are_cached_per_problem(problem):
    assert kkt_functions(problem) is kkt_functions(problem)
    assert not any("sensitivity" in name or "kkt" in name for name in vars(problem))  # not written onto it


def test_estimated_multipliers_give_the_same_sensitivities(problem, point):
    # Solvers without multipliers (SLSQP): least-squares estimates on the primal active set.
    pose, sol, sens = point
    bare = type(sol)(**{**sol.__dict__, "lam_x": None, "lam_g": None})
    est = sensitivities(problem, bare, pose, w=0.9)
    assert not est.degenerate, est.reasons
    np.testing.assert_allclose(est.dx_dp, sens.dx_dp, atol=1e-7)
    assert _rel(est.dlam_g_dp, sens.dlam_g_dp) < 1e-5


def test_predict_validates_its_input(point):
    _, _, sens = point
    with pytest.raises(ValueError, match="exactly one"):
        sens.predict()
    with pytest.raises(ValueError, match="dp"):
        sens.predict(dp=np.zeros(5))
    with pytest.raises(ValueError, match="P_new"):
        sens.predict(P_new=np.zeros(6))
    same = sens.predict(dp=np.zeros(6))
    np.testing.assert_array_equal(same.x, sens.x)


# ---------------------------------------------------------------------------------------- the tracker's linearization
def test_linearization_matches_the_sensitivities_at_regular_points(problem, point):
    pose, sol, sens = point
    lin = linearize(problem, sol.x, sol.lam_x, sol.lam_g, sens.P)
    assert not isinstance(lin, str), lin
    assert lin.dropped == () and lin.flat == 0
    np.testing.assert_array_equal(lin.active.g_rows, sens.active.g_rows)
    np.testing.assert_array_equal(lin.active.x_rows, sens.active.x_rows)
    assert _rel(lin.S[: problem.nx], sens.dx_dp) < 1e-6
    # Its residual vanishes at the optimum (to IPOPT's tolerance) and its Newton step fixes a nudge.
    r, _ = lin.residual(lin.z, sens.P)
    assert np.max(np.abs(r)) < 1e-6
    nudged = lin.z + 1e-4 * np.sin(np.arange(lin.z.size))
    r1, _ = lin.residual(nudged, sens.P)
    r2, _ = lin.residual(nudged + lin.newton_step(r1), sens.P)
    assert np.max(np.abs(r2)) < 1e-3 * np.max(np.abs(r1))


def test_linearization_keeps_an_independent_subset_where_licq_fails(problem):
    sol = problem.solve(CASE1_GOAL, w=0.0)
    P = problem.parameters(CASE1_GOAL, w=0.0)
    assert any("LICQ" in r for r in sensitivities(problem, sol, CASE1_GOAL, w=0.0).reasons)
    lin = linearize(problem, sol.x, sol.lam_x, sol.lam_g, P)
    assert not isinstance(lin, str), lin
    assert lin.dropped or lin.flat  # what was left out or pinned is on record
    A = np.vstack(
        [np.asarray(ca.densify(problem.jac_g_fun(sol.x, P)))[lin.active.g_rows], np.eye(problem.nx)[lin.active.x_rows]]
    )
    assert np.linalg.svd(A / np.linalg.norm(A, axis=1, keepdims=True), compute_uv=False)[-1] > 1e-6  # LICQ holds
    # The re-fitted multipliers make the point stationary and push the right way.
    r, _ = lin.residual(lin.z, P)
    assert np.max(np.abs(r[: problem.nx])) < 1e-6
    assert np.all(lin.mu * lin.sign >= -1e-6)


def test_linearization_refuses_a_non_kkt_point(problem):
    sol = problem.solve(CASE1_START, w=0.9)
    lam_x = sol.lam_x.copy()
    lam_x[problem.idx["q"].start] = 1.0  # a multiplier on q1, which is not at a limit
    P = problem.parameters(CASE1_START, w=0.9)
    why = linearize(problem, sol.x, lam_x, sol.lam_g, P)
    assert isinstance(why, str) and "not a KKT point" in why and "q[0]" in why


def test_compiled_chord_loop_equals_the_numpy_loop(problem, point, monkeypatch):
    pose, sol, sens = point
    lin = linearize(problem, sol.x, sol.lam_x, sol.lam_g, sens.P)
    fn = kkt_functions(problem)
    if fn.chord is None:
        pytest.skip("no C compiler: the tracker runs the numpy loop only")
    tol = np.concatenate([np.full(problem.nx, 1e-6), np.full(lin.mu.size, 1e-7)])
    cases = []
    for move in ([0.01, -0.005, 0.004], [0.15, 0.1, -0.08]):  # the next pose, and a far one
        P = sens.P.copy()
        P[:3] += move
        z0 = lin.z + lin.S @ (P - sens.P)
        for kmin, kmax in ((1, 5), (0, 1), (3, 3), (0, 8)):
            cases.append((z0, P, kmin, kmax))
    compiled = [lin.chord(z0.copy(), P, tol, kmin, kmax) for z0, P, kmin, kmax in cases]
    bad = cases[0][0].copy()
    bad[0] = np.nan
    assert lin.chord(bad, cases[0][1], tol, 1, 5)[0] == -2
    monkeypatch.setattr(fn, "chord", None)
    for (z0, P, kmin, kmax), (kc, zc, gc, rmaxc) in zip(cases, compiled, strict=True):
        k, z, g, rmax = lin.chord(z0.copy(), P, tol, kmin, kmax)
        assert k == kc and (k == -1 or kmin <= k <= kmax)
        np.testing.assert_allclose(zc, z, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(gc, g, rtol=1e-12, atol=1e-12)
        assert rmaxc == pytest.approx(rmax, rel=1e-6, abs=1e-14) and (rmax > 0) == (k == -1)
        if k >= 0:
            r, _ = lin.residual(z, P)
            assert np.all(np.abs(r) <= tol)
    assert {c[0] for c in compiled} & {1, 2, 3, 4, 5}  # some runs needed chord steps
    assert lin.chord(bad, cases[0][1], tol, 1, 5)[0] == -2
