"""optim/scaling.py: the solvers run on the NLP scaled by the platform's own magnitudes, so their
tolerances (IPOPT's, the interior point's certificate) mean the same on a small and a large vehicle.

The platforms here are the Girona500 with its forces multiplied: every force-like number (thrust and
torque limits, and gravity, hence weight and buoyancy) times K gives the same optimum with lam and
the thrusts times K. The "large vehicle" scales thrust, masses and volumes, and the arm's torque
limits by different factors, as a work-class ROV differs from the Girona500.
"""

import dataclasses as dc

import numpy as np
import pytest

from uvms_gym.eval.case_studies import CASES
from uvms_gym.optim import HoverProblem
from uvms_gym.optim.scaling import NLPScaling, power_of_two
from uvms_gym.tasks import sample_tasks

TASKS = sample_tasks(10, seed=2024)


def forces_times(spec, k: float):
    """``spec`` with every force scaled by k: thrust and torque limits, and gravity (weight, buoyancy)."""
    thr, arm = spec.thrusters, spec.arm
    return dc.replace(
        spec,
        fluid=dc.replace(spec.fluid, g=spec.fluid.g * k),
        thrusters=dc.replace(thr, u_min=thr.u_min * k, u_max=thr.u_max * k),
        arm=dc.replace(arm, torque_limits=arm.torque_limits * k),
    )


def large_vehicle(spec):
    """A copy scaled like a work-class ROV: thrust x15, masses and volumes x12.6, joint torques x10 (same geometry)."""
    veh, thr, arm = spec.vehicle, spec.thrusters, spec.arm
    return dc.replace(
        spec,
        vehicle=dc.replace(veh, mass=veh.mass * 12.6, volume=veh.volume * 12.6),
        thrusters=dc.replace(thr, u_min=thr.u_min * 15, u_max=thr.u_max * 15),
        arm=dc.replace(
            arm,
            link_mass=arm.link_mass * 12.6,
            link_volume=arm.link_volume * 12.6,
            torque_limits=arm.torque_limits * 10,
        ),
    )


def scaled_start(problem, x0, k: float) -> np.ndarray:
    """A start of ``problem`` with its wrench and thrusts times k (the same start on the K-times platform)."""
    x = np.array(x0, float)
    x[problem.idx["lam"]] *= k
    x[problem.idx["u"]] *= k
    return x


@pytest.fixture(scope="module")
def base(girona):
    return HoverProblem(girona)


def test_conversions_are_exact_and_multipliers_keep_casadis_convention(base):
    sc = base.scaling
    assert np.all(np.log2(sc.D) % 1 == 0) and np.all(np.log2(sc.s_g) % 1 == 0) and np.log2(sc.s_f) % 1 == 0
    rng = np.random.default_rng(0)
    x = rng.normal(0.0, 100.0, base.nx)
    assert np.array_equal(sc.x_to_si(sc.x_to_scaled(x)), x)
    sp = base.scaled
    assert np.array_equal(sp.lbx * sc.D, base.lbx) and np.array_equal(sp.ubg * sc.s_g, base.ubg)
    sol = base.solve(CASES[1].goal_pose, start="policy", solver="ipopt")
    assert sol.success
    P = base.parameters(CASES[1].goal_pose)
    # stationarity of the scaled NLP with the converted SI multipliers
    f, g, grad_f, jac_g = sp.functions()
    lam_x_s, lam_g_s = sc.duals_to_scaled(sol.lam_x, sol.lam_g)
    x_s = sc.x_to_scaled(sol.x)
    r = np.asarray(grad_f(x_s, P)).ravel() + np.asarray(jac_g(x_s, P)).T @ lam_g_s + lam_x_s
    assert np.abs(r).max() <= 1e-8
    assert float(f(x_s, P)) * sc.s_f == pytest.approx(float(base.f_fun(sol.x, P)), rel=1e-14)
    np.testing.assert_allclose(
        np.asarray(g(x_s, P)).ravel() * sc.s_g, np.asarray(base.g_fun(sol.x, P)).ravel(), atol=1e-12
    )


def test_a_large_vehicle_solves_with_its_scaled_rows_and_variables_of_order_one(base, girona):
    big = HoverProblem(large_vehicle(girona))
    goal = CASES[1].goal_pose
    start = base.solve(goal, start="policy", solver="ipopt")  # the Girona500's optimum: a start in the right pose
    sol = big.solve(goal, start=start.x, solver="ipopt")
    assert sol.success, sol.message
    assert sol.thrust.max() > 500 and sol.lam[0] > 1000  # the SI numbers are large
    sc = big.scaling
    x_s = sc.x_to_scaled(sol.x)
    lam_x_s, lam_g_s = sc.duals_to_scaled(sol.lam_x, sol.lam_g)
    assert np.abs(x_s).max() <= 4.0, x_s
    assert np.abs(lam_g_s).max() <= 10.0 and np.abs(lam_x_s).max() <= 10.0
    # the terms of the allocation and joint-torque rows, not only their residual, are O(1)
    S = big.spec.thrusters.tcm
    rows = big.blocks
    assert np.abs(S @ sol.thrust / sc.s_g[rows["allocation"]]).max() <= 4.0
    assert np.abs(sol.joint_torque / sc.s_g[rows["joint_torque"]]).max() <= 2.0


@pytest.mark.parametrize("k", [1000.0, 1024.0])
def test_the_certificate_does_not_depend_on_the_force_scale(base, girona, k):
    """Same verdicts and routes, and the same optimum up to the scale; for a power of two, the interior point's
    iterates are the same (IPOPT's differ: its constraint tolerance also keeps the SI rows within verification's)."""
    big = HoverProblem(forces_times(girona, k))
    routes = []
    for task in TASKS:
        x0 = base.provider("policy").start(base, task)
        for solver in ("ipopt", "auto"):
            a = base.solve(task.pose, w=task.w, start=x0, solver=solver)
            b = big.solve(task.pose, w=task.w, start=scaled_start(base, x0, k), solver=solver)
            assert (a.status, a.route) == (b.status, b.route), (task, solver, a.message, b.message)
            routes.append(b.route)
            if a.success:
                assert b.objective / k == pytest.approx(a.objective, rel=1e-9)
                if k == 1024.0 and solver == "auto":  # exact: the scaled NLPs are the same
                    assert a.iterations == b.iterations and np.array_equal(a.x[:10], b.x[:10])
    assert routes.count("interior") >= 6


def test_power_of_two_rounding():
    np.testing.assert_array_equal(power_of_two([104.659, 10.0, 0.0, -3.0, np.inf, 1.0]), [128, 8, 1, 1, 1, 1])
    ident = NLPScaling.identity(3, 2)
    assert ident.is_identity and ident.nlp({"x": 1}) == {"x": 1}
