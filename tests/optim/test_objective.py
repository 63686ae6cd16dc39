"""The objectives: the thesis's (eqs. 3.7-3.9 on lam in SI) and the normalised one (lam / (F_ref, M_ref)),
and the platform's reference wrench (statics/reference.py) that normalises it."""

import numpy as np
import pytest

from tests.optim.test_scaling import forces_times
from uvms_gym.errors import UserInputError
from uvms_gym.eval.case_studies import CASES
from uvms_gym.optim import HoverProblem
from uvms_gym.statics import reference_wrench, wrench_norm

GOAL = CASES[1].goal_pose


@pytest.fixture(scope="module")
def thesis(girona):
    return HoverProblem(girona)


@pytest.fixture(scope="module")
def normalised(thesis):
    return thesis.variant(objective="normalised")


def test_the_girona500_reference_wrench_by_hand(girona):
    # sway is pushed by one thruster (|S| = 1, max(|u_min|, |u_max|) = 104.659 N), surge and heave by two;
    # the wrist's 10 N m is the weakest joint, below the yaw capacity (2 x 0.259 x 104.659 N m); roll is unactuated
    f_ref, m_ref = reference_wrench(girona)
    assert f_ref == pytest.approx(104.659, rel=1e-12) and m_ref == 10.0


@pytest.mark.every_spec
def test_the_reference_wrench_follows_the_platforms_forces(spec):
    f_ref, m_ref = reference_wrench(spec)
    assert f_ref > 0 and m_ref > 0
    f_big, m_big = reference_wrench(forces_times(spec, 1000.0))
    assert f_big == pytest.approx(1000 * f_ref, rel=1e-12) and m_big == pytest.approx(1000 * m_ref, rel=1e-12)


def test_the_default_objective_is_the_thesis_norm(thesis):
    sol = thesis.solve(GOAL, start="policy")
    assert sol.success and thesis.objective == "thesis" and sol.objective_kind == "thesis"
    assert sol.objective == pytest.approx(wrench_norm(sol.lam, 0.9, "l1"), rel=1e-14)


def test_the_normalised_objective_is_the_norm_of_lam_over_the_reference(normalised):
    assert normalised.objective == "normalised" and normalised.variant(norm="l2").objective == "normalised"
    sol = normalised.solve(GOAL, start="policy")
    assert sol.success and sol.objective_kind == "normalised" and sol.to_dict()["objective_kind"] == "normalised"
    lam_n = sol.lam / np.array(normalised.reference)
    assert sol.objective == pytest.approx(wrench_norm(lam_n, 0.9, "l1"), rel=1e-14)


@pytest.mark.parametrize("w", [0.7, 0.9])
def test_a_normalised_weight_is_the_thesis_weight_of_the_reference_ratio(thesis, normalised, w):
    """(1 - w) lam_f / F + w lam_mu / M has the maximiser of the thesis norm at w' = (w / M) / ((1 - w) / F + w / M)."""
    f_ref, m_ref = normalised.reference
    w_thesis = (w / m_ref) / ((1 - w) / f_ref + w / m_ref)
    a = normalised.solve(GOAL, start="policy", w=w, solver="ipopt")
    b = thesis.solve(GOAL, start="policy", w=w_thesis, solver="ipopt")
    c = thesis.solve(GOAL, start="policy", w=w, solver="ipopt")
    assert a.success and b.success and c.success
    np.testing.assert_allclose(a.lam, b.lam, rtol=1e-6, atol=1e-6)
    # the thesis's w weighs N against N m: at these w it keeps the force vertex, the normalised one turns to the moment
    assert not np.allclose(a.lam, c.lam, rtol=1e-3)


def test_a_normalised_weight_means_the_same_at_any_scale(girona, normalised):
    big = HoverProblem(forces_times(girona, 1024.0), objective="normalised")
    a = normalised.solve(GOAL, start="policy", solver="ipopt")
    x0 = a.x.copy()
    b = big.solve(GOAL, start=np.concatenate([x0[:10], 1024 * x0[10:]]), solver="ipopt")
    c = normalised.solve(GOAL, start=x0, solver="ipopt")
    assert b.success and c.success
    assert b.objective == pytest.approx(c.objective, rel=1e-9)  # dimensionless: the same number
    np.testing.assert_allclose(b.lam, 1024 * c.lam, rtol=1e-8)


def test_a_bad_objective_names_the_field(girona):
    with pytest.raises(UserInputError, match="objective"):
        HoverProblem(girona, objective="scaled")
