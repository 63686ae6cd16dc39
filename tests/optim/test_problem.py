"""The hovering NLP: optimality (KKT), the thesis's case-study goals, actuator models, bad input."""

import numpy as np
import pytest

from uvms_gym.eval.case_studies import CASES
from uvms_gym.optim import HoverProblem, verify
from uvms_gym.statics import box_limits, max_wrench

from ..planning.conftest import regular_vertex

# The goal pose (a path's last pose) and weight w of the thesis's case studies 1-3 (secs. 4.2.1-4.2.3), as
# uvms_gym.eval.case_studies.CASES holds them.
CASE_GOALS = {n: (list(CASES[n].goal_pose), CASES[n].w) for n in (1, 2, 3)}


@pytest.fixture(scope="module")
def problem(spec):
    return HoverProblem(spec)


@pytest.fixture(scope="module")
def box_problem(spec):
    return HoverProblem(spec, actuators="box")


@pytest.fixture(scope="module")
def goal_solution(problem):
    sol = problem.solve(CASE_GOALS[1][0])
    assert sol.success, sol.message
    return sol


def test_box_limits_are_thesis_eq_4_8(spec):
    umin, umax = spec.thrusters.u_min[0], spec.thrusters.u_max[0]
    dv, dh = 0.559, 0.259
    lo, hi = box_limits(spec)
    t = spec.arm.torque_limits
    np.testing.assert_allclose(
        lo, [-2 * umax, umin, -2 * umax, 0, dv * (umin - umax), dh * (umin - umax), *(-t)], atol=1e-12
    )
    np.testing.assert_allclose(
        hi, [-2 * umin, umax, -2 * umin, 0, dv * (umax - umin), dh * (umax - umin), *t], atol=1e-12
    )


def _kkt_residuals(problem, sol, P):
    x, lam_x, lam_g = sol.x, sol.lam_x, sol.lam_g
    grad_f = np.asarray(problem.grad_f_fun(x, P)).ravel()
    Jg = np.asarray(problem.jac_g_fun(x, P))
    g = np.asarray(problem.g_fun(x, P)).ravel()
    stationarity = grad_f + Jg.T @ lam_g + lam_x
    return x, g, stationarity


@pytest.mark.parametrize("case", [1, 2, 3])
def test_kkt_conditions_hold_at_the_optimum(problem, case):
    pose, w = CASE_GOALS[case]
    # The property is optimality at a solution, not that one particular start reaches it: the
    # shipped policy's start (cold IPOPT stalls in local infeasibility at case 2's goal).
    sol = problem.solve(pose, w=w, start="policy")
    assert sol.success, sol.message
    P = problem.parameters(pose, w=w)
    x, g, stat = _kkt_residuals(problem, sol, P)
    scale = 1 + np.abs(sol.lam_g).max() + np.abs(sol.lam_x).max()
    assert np.abs(stat).max() < 1e-6 * scale
    # Complementarity and multiplier signs (CasADi: lam > 0 pushes on an upper bound, < 0 on a lower one).
    for val, lo, hi, mult in ((g, problem.lbg, problem.ubg, sol.lam_g), (x, problem.lbx, problem.ubx, sol.lam_x)):
        eq = lo == hi
        at_lo = np.isclose(val, lo, atol=1e-7) & ~eq
        at_hi = np.isclose(val, hi, atol=1e-7) & ~eq
        inactive = ~(eq | at_lo | at_hi)
        assert np.all(np.abs(mult[inactive]) < 1e-6 * scale)
        assert np.all(mult[at_lo] <= 1e-7 * scale)
        assert np.all(mult[at_hi] >= -1e-7 * scale)


@pytest.mark.parametrize("case", [1, 2, 3])
def test_case_study_goals_solve_with_level_vehicle(problem, spec, case):
    pose, w = CASE_GOALS[case]
    sol = problem.solve(pose, w=w, start="policy")  # the goals' feasibility, whatever start reaches it
    assert sol.success and sol.status == "success", sol.message
    assert sol.max_violation <= 1e-6
    np.testing.assert_allclose(sol.eta[3:5], 0.0, atol=1e-9)
    assert np.all(sol.q >= spec.arm.joint_lower - 1e-9) and np.all(sol.q <= spec.arm.joint_upper + 1e-9)
    if sol.lam[1] > 1e-6:
        # a moment about the EE x-axis is carried by the wrist roll joint, which then saturates
        assert abs(sol.joint_torque[3]) == pytest.approx(spec.arm.torque_limits[3], abs=1e-6)
    # an optimum of a linear objective in lam leaves some actuator at its limit
    t, u = spec.arm.torque_limits, sol.thrust
    at_limit = np.isclose(np.abs(sol.joint_torque), t, atol=1e-6).any()
    at_limit |= (
        np.isclose(u, spec.thrusters.u_min, atol=1e-6).any() | np.isclose(u, spec.thrusters.u_max, atol=1e-6).any()
    )
    assert at_limit
    report = verify(spec, sol, pose)
    assert report.ok and report.position_error < 1e-6


def test_cases_1_and_2_differ_mainly_in_wrist_roll(problem):
    """Thesis observation: same goal position, EE rolled by pi/2 -> mostly q4 changes.

    The thesis made it on its optimum, the wrist-limited vertex (lam_mu at the wrist roll's torque
    limit), so it is checked there (tests.planning.conftest.regular_vertex pins that branch). At
    w = 0.9 the default start now finds the force vertex (lam_mu = 0), a better optimum of the same
    objective: the default solve must never do worse than the thesis's branch.
    """
    s1 = regular_vertex(problem, CASE_GOALS[1][0], w=CASE_GOALS[1][1])
    s2 = regular_vertex(problem, CASE_GOALS[2][0], w=CASE_GOALS[2][1])
    dq = np.abs(s2.q - s1.q)
    assert dq[3] == pytest.approx(np.pi / 2, abs=0.05)
    assert np.all(dq[:3] < 0.05)
    for case, regular in ((1, s1), (2, s2)):
        pose, w = CASE_GOALS[case]
        default = problem.solve(pose, w=w)
        assert default.success, default.message
        assert default.objective >= regular.objective - 1e-6 * regular.objective


def test_box_objective_dominates_allocation(problem, box_problem, goal_solution):
    # every allocation-feasible point is box-feasible, so the box relaxation can only do better
    pose = CASE_GOALS[1][0]
    x0 = box_problem.pack(goal_solution.eta, goal_solution.q, goal_solution.lam)
    box = box_problem.solve(pose, start=x0)
    assert box.success, box.message
    assert box.objective >= goal_solution.objective - 1e-6


def test_dual_warm_start_converges_fast(problem, goal_solution):
    warm = problem.solve(CASE_GOALS[1][0], start=goal_solution)
    assert warm.success
    assert warm.iterations <= 5
    assert warm.objective == pytest.approx(goal_solution.objective, rel=1e-7)


@pytest.mark.parametrize("norm", ["l1", "l2", "linf"])
@pytest.mark.parametrize("actuators", ["allocation", "box"])
def test_fixed_configuration_lp_agrees_with_the_nlp(spec, norm, actuators, goal_solution):
    prob = HoverProblem(spec, norm=norm, actuators=actuators)
    start = prob.pack(goal_solution.eta, goal_solution.q, goal_solution.lam, goal_solution.thrust)
    sol = prob.solve(CASE_GOALS[1][0], start=start)
    assert sol.success, sol.message
    fixed = max_wrench(prob.numeric, sol.eta, sol.q, w=0.9, norm=norm, actuators=actuators)
    assert fixed.feasible
    assert fixed.objective == pytest.approx(sol.objective, rel=1e-6, abs=1e-6)


def test_unreachable_pose_is_infeasible_never_success(problem):
    for pose in ([0, 0, 5.0, 0, 0, 0], [0, 0, 1.95, 0, 0, 0]):
        sol = problem.solve(pose)
        assert not sol.success
        assert sol.status == "infeasible"


def test_verification_rejects_a_perturbed_solution(spec, goal_solution):
    import copy

    bad = copy.copy(goal_solution)
    bad.q = goal_solution.q + np.array([0.0, 0.0, 0.0, 1e-3])
    assert not verify(spec, bad, CASE_GOALS[1][0]).ok
    bad = copy.copy(goal_solution)
    bad.lam = goal_solution.lam * 1.01  # more wrench than the actuators can hold
    assert not verify(spec, bad, CASE_GOALS[1][0]).ok


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(pose=[0, 0, np.nan, 0, 0, 0]), "pose: non-finite"),
        (dict(pose=[0, 0, 0]), r"pose: expected shape \(6,\)"),
        (dict(pose=[0] * 6, solver="fmincon"), "solver: expected one of"),
        (dict(pose=[0] * 6, start="warm"), "start: expected"),
        (dict(pose=[0] * 6, start=np.zeros(3)), r"start: expected shape"),
        (dict(pose=[0] * 6, w=1.5), r"w: expected a number in \[0, 1\]"),
        (dict(pose=[0] * 6, force_axis=[0, 0, 0]), "force_axis: must be non-zero"),
    ],
)
def test_bad_input_gives_a_clear_error(problem, kwargs, match):
    with pytest.raises(ValueError, match=match):
        problem.solve(**kwargs)


def test_bad_problem_options(spec):
    with pytest.raises(ValueError, match="norm"):
        HoverProblem(spec, norm="l3")
    with pytest.raises(ValueError, match="actuators"):
        HoverProblem(spec, actuators="magic")
    with pytest.raises(ValueError, match="scene"):
        HoverProblem(spec, scene="moon")


@pytest.mark.parametrize("x", [0.3, 0.5])
def test_an_ee_behind_the_panel_is_proven_infeasible(problem, x):
    # Before: "success" with the arm through the wall (only the hull corners were kept off it).
    sol = problem.solve([x, 0, 0, 0, 0, 0])
    assert sol.status == "infeasible" and sol.proven_infeasible and not sol.success
    assert "panel" in sol.message


def test_no_arm_point_crosses_the_panel_at_an_optimum(problem, spec):
    from uvms_gym.models.pinocchio_model import PinocchioModel

    model, panel_x = PinocchioModel(spec), problem.scene.panel_x
    for pose in ([0.15, 0, 0, 0, 0, 0], [0.1, 0.2, 0.1, 0.5, 0.3, -0.4], [0.0, -0.3, 0.2, -1.2, -0.4, 0.6]):
        sol = problem.solve(pose, start="policy")
        if not sol.success:
            continue
        o = model.frame_positions(sol.eta, sol.q, [f"frame{i}" for i in range(spec.n_joints + 1)])
        assert o[:, 0].max() <= panel_x + 1e-6
        assert sol.report.violations["arm_panel"] <= 1e-6
