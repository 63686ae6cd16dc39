"""The re-solve and sensitivity-tracker planners (thesis sec. 3.3, 3.4.2, Fig. 3.2)."""

import json

import numpy as np
import pytest

from uvms_gym.optim import TOLERANCE, verify_configuration
from uvms_gym.planning import ee_path, plan

from .conftest import CASE1_GOAL


def _gap(a, b):
    return np.abs(a.objective - b.objective) / np.maximum(np.abs(b.objective), 1e-12)


def _reverify(problem, step):
    return verify_configuration(
        problem.numeric,
        step.eta,
        step.q,
        step.lam,
        step.pose,
        thrust=step.thrust,
        actuators=problem.actuators,
        scene=problem.scene,
        force_axis=problem.force_axis,
        moment_axis=problem.moment_axis,
        fix_roll_pitch=problem.fix_roll_pitch,
    )


def test_resolve_planner_on_case_study_1(problem, case1_path, case1_resolve):
    res = case1_resolve
    assert len(res.steps) == 100 and res.method == "resolve"
    assert res.success and res.n_exact_solves == 100
    assert all(s.status == "success" and s.exact_solve for s in res.steps)
    assert res.max_violation.max() <= TOLERANCE
    np.testing.assert_allclose(res.eta[:, 3:5], 0.0, atol=1e-12)  # roll and pitch held at 0
    np.testing.assert_array_equal(res.poses, case1_path)


def test_the_default_start_does_at_least_as_well_as_the_regular_branch(problem, case1_path, case1_resolve):
    """From the default start the planners find the force vertex at w = 0.9, a better optimum of the
    thesis's objective than its wrist-limited branch (conftest.regular_vertex): never a worse one."""
    for method in ("resolve", "sensitivity"):
        res = plan(problem, case1_path, method=method, w=0.9)
        assert res.success and res.max_violation.max() <= TOLERANCE
        assert np.all(res.objective >= case1_resolve.objective * (1 - 1e-6))


@pytest.mark.parametrize("corrector", [True, False], ids=["corrector", "pure-predictor"])
def test_tracker_on_case_study_1_path(problem, case1_path, case1_first, case1_resolve, corrector):
    """The tracker along the case-1 path on its regular (wrist-limited) branch, started there
    (conftest.regular_vertex): the global optimum at w = 0.9 is the degenerate force vertex, and the
    tracker's theory (eqs. 3.42-3.58) is that of a regular point."""
    trk = plan(problem, case1_path, method="sensitivity", w=0.9, corrector=corrector, start=case1_first)
    assert len(trk.steps) == 100 and trk.success
    for step in trk.steps:  # every step independently re-verified
        report = _reverify(problem, step)
        assert report.ok and report.max_violation == pytest.approx(step.max_violation, abs=1e-12)
    assert trk.max_violation.max() <= TOLERANCE
    assert _gap(trk, case1_resolve).max() <= 5e-3  # within 0.5 % of an exact re-solve at each pose
    tracked = [s for s in trk.steps if not s.exact_solve]
    if corrector:
        # Along the case-1 path the active set never changes: one exact solve, then tracking.
        assert trk.n_exact_solves <= 5
        assert len(tracked) >= 95
    else:
        # A first-order prediction misses 1e-6 feasibility wherever |dp| is not tiny: re-solves.
        assert trk.n_exact_solves > 10
    assert all(s.iterations == 0 for s in tracked)
    np.testing.assert_allclose(trk.eta[-1], case1_resolve.eta[-1], atol=1e-6)
    np.testing.assert_allclose(trk.q[-1], case1_resolve.q[-1], atol=1e-6)


def test_tracker_leaves_on_active_set_change(problem):
    # Between these poses the optimal active set changes (a thrust limit and a joint limit swap).
    a = [-0.19, 0.62, 0.02, -0.67, -0.47, -0.18]
    b = [-0.32, -0.88, 0.06, -0.72, 0.4, -0.68]
    poses = ee_path(a, b, 30)
    ref = plan(problem, poses, method="resolve")
    trk = plan(problem, poses, method="sensitivity", corrector=2)
    assert ref.success and trk.success
    reasons = [r for _, r in trk.resolves]
    assert any("inactive constraint" in r or "multiplier changes sign" in r for r in reasons), reasons
    assert trk.n_exact_solves < 10
    assert _gap(trk, ref).max() <= 5e-3
    assert trk.max_violation.max() <= TOLERANCE


def test_degenerate_optima_are_tracked(problem):
    # w = 0: LICQ fails at every optimum (reported by ``sensitivities``); the tracker keeps an
    # independent subset of the active rows and still follows the exact optimum.
    poses = ee_path([-0.5, 0.2, 0.1, 0, 0, 0], CASE1_GOAL, 12)
    ref = plan(problem, poses, method="resolve", w=0.0)
    trk = plan(problem, poses, method="sensitivity", w=0.0)
    assert ref.success and trk.success
    assert trk.n_exact_solves <= 3
    assert _gap(trk, ref).max() <= 5e-3
    for step in trk.steps:
        assert _reverify(problem, step).ok


def test_linf_tracker_follows_the_better_branch(spec):
    # linf = max(lam_f, lam_mu): the tracker follows both linear optima and reports the better one.
    from uvms_gym.optim import HoverProblem

    linf = HoverProblem(spec, norm="linf")
    poses = ee_path([-0.5, 0.2, 0.1, 0, 0, 0], CASE1_GOAL, 12)
    ref = plan(linf, poses, method="resolve")
    trk = plan(linf, poses, method="sensitivity")
    assert ref.success and trk.success
    assert trk.n_exact_solves < len(poses)
    assert _gap(trk, ref).max() <= 5e-3
    for step in trk.steps:
        assert step.objective == pytest.approx(max(step.lam), rel=1e-12)
        assert _reverify(linf, step).ok


def test_problem_variant_keeps_the_settings(problem):
    other = problem.variant(norm="linf")
    assert other.norm == "linf" and problem.norm == "l1"
    assert (other.w, other.actuators, other.fix_roll_pitch) == (problem.w, problem.actuators, problem.fix_roll_pitch)
    np.testing.assert_array_equal(other.moment_axis, problem.moment_axis)
    with pytest.raises(ValueError, match="unknown"):
        problem.variant(colour="red")


def test_start_is_passed_through(problem, case1_path, case1_first):
    """A start at a regular vertex (conftest.regular_vertex) is where a warm start should converge in a
    few iterations; at the degenerate force vertex (the global optimum at w = 0.9) it need not."""
    first = case1_first
    res = plan(problem, case1_path[:3], method="resolve", start=first, solver="ipopt")
    assert res.success and res.steps[0].iterations <= 5  # IPOPT's primal-dual warm start
    res = plan(problem, case1_path[:3], method="resolve", start=first)  # auto: the interior point, primal only
    assert res.success and res.steps[0].route == "interior" and res.steps[0].iterations <= 8
    res = plan(problem, case1_path[:3], method="sensitivity", start=first.x)
    assert res.success


def test_plan_to_dict_is_json(problem, case1_path):
    res = plan(problem, case1_path[:4], method="sensitivity")
    d = json.loads(json.dumps(res.to_dict()))
    assert d["method"] == "sensitivity" and d["n_exact_solves"] == res.n_exact_solves
    keys = {"pose", "eta", "q", "lam", "thrust", "joint_torque", "status", "exact_solve", "time_s", "objective"}
    assert keys <= set(d["steps"][0])
    assert len(d["steps"][0]["q"]) == 4 and len(d["steps"][0]["thrust"]) == 5


@pytest.mark.parametrize(
    "poses",
    [np.zeros((3, 5)), np.zeros((0, 6)), [[0, 0, 0, 0, 0, np.nan]], "not poses", [[0, 0, 0, 0, 0, np.inf]] * 2],
)
def test_bad_poses_raise(problem, poses):
    with pytest.raises(ValueError, match="poses"):
        plan(problem, poses)


def test_bad_arguments_raise(problem, case1_path):
    with pytest.raises(ValueError, match="method"):
        plan(problem, case1_path[:2], method="magic")
    with pytest.raises(ValueError, match="w"):
        plan(problem, case1_path[:2], w=1.5)
    with pytest.raises(ValueError, match="corrector"):
        plan(problem, case1_path[:2], method="sensitivity", corrector=-1)


@pytest.mark.parametrize("norm", ["l1", "linf"])
def test_a_normalised_problem_reports_its_own_objective_along_a_path(spec, case1_path, norm):
    from uvms_gym.optim import HoverProblem
    from uvms_gym.statics import wrench_norm

    normalised = HoverProblem(spec, objective="normalised", norm=norm)
    poses = case1_path[:4]
    exact = normalised.solve(poses[0])
    for method in ("resolve", "sensitivity"):
        res = plan(normalised, poses, method=method)
        assert res.success
        assert res.steps[0].objective == pytest.approx(exact.objective, rel=1e-6)
        if method == "sensitivity":
            assert any(not s.exact_solve for s in res.steps)  # tracked steps report it too
        for step in res.steps:  # the norm of lam / (F_ref, M_ref), not of lam in N and N m
            expected = wrench_norm(step.lam / np.asarray(normalised.reference), res.w, norm)
            assert step.objective == pytest.approx(expected, rel=1e-12)
