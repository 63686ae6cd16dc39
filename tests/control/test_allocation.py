"""Limit-aware thrust allocation: exact when feasible, bounded least squares when not, never beyond a limit."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from uvms_gym.control.allocation import ThrustAllocator


@pytest.fixture(scope="module")
def alloc(spec):
    t = spec.thrusters
    return ThrustAllocator(t.tcm, t.u_min, t.u_max)


def test_unactuated_row_is_roll(alloc):
    assert alloc.rank == 5 and alloc.N.shape == (1, 6)
    assert abs(abs(alloc.N[0, 3]) - 1.0) < 1e-12  # the Girona500's roll


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=5, max_size=5), st.floats(-50.0, 50.0))
def test_exact_when_feasible(alloc, frac, roll):
    """Any tau_v made by in-limit thrusts (plus an unactuated roll demand) is delivered exactly."""
    f = np.array(frac)
    u_true = np.where(f >= 0, f * alloc.u_max, -f * alloc.u_min)
    tau = alloc.tcm @ u_true
    tau[3] += roll
    a = alloc.allocate(tau)
    assert a.exact
    np.testing.assert_allclose(alloc.tcm @ a.thrust, alloc.P @ tau, atol=1e-8)
    np.testing.assert_allclose(a.unactuated, alloc.N @ tau, atol=1e-9)
    assert np.all(a.thrust >= alloc.u_min) and np.all(a.thrust <= alloc.u_max)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-600.0, 600.0), min_size=6, max_size=6))
def test_bounded_least_squares_optimal_when_infeasible(alloc, tau):
    """Beyond the limits: within bounds, and no in-bounds thrust vector has a smaller residual."""
    tau = np.array(tau)
    a = alloc.allocate(tau)
    assert np.all(a.thrust >= alloc.u_min - 1e-12) and np.all(a.thrust <= alloc.u_max + 1e-12)

    def cost(u):
        r = alloc.tcm @ u - tau
        return float(r @ r)

    ref = minimize(
        cost,
        np.zeros(5),
        bounds=list(zip(alloc.u_min, alloc.u_max, strict=True)),
        method="L-BFGS-B",
        options={"ftol": 1e-15, "gtol": 1e-10, "maxiter": 2000},
    )
    assert cost(a.thrust) <= ref.fun + 1e-6 * (1 + ref.fun)
    # And it beats pseudo-inverse + clipping whenever that clips.
    clipped = np.clip(np.linalg.pinv(alloc.tcm) @ tau, alloc.u_min, alloc.u_max)
    assert cost(a.thrust) <= cost(clipped) + 1e-9


def test_saturated_demand_is_not_exact(alloc):
    tau = np.zeros(6)
    tau[0] = -3.0 * alloc.u_max.sum()  # far more surge than the pair can give
    a = alloc.allocate(tau)
    assert not a.exact and a.solver_used


def test_redundant_layout_uses_the_null_space():
    """A redundant layout (two extra surge thrusters) still allocates exactly within limits."""
    S = np.zeros((6, 3))
    S[0] = [1.0, 1.0, 1.0]
    lo, hi = np.full(3, -10.0), np.full(3, 10.0)
    alloc = ThrustAllocator(S, lo, hi)
    assert alloc.rank == 1 and alloc.N.shape == (5, 6)
    a = alloc.allocate([25.0, 0, 0, 0, 0, 0])  # the pseudo-inverse gives 8.33 each: within
    assert a.exact and np.isclose(a.thrust.sum(), 25.0)
    S2 = np.zeros((6, 2))
    S2[0] = [1.0, 2.0]
    alloc2 = ThrustAllocator(S2, np.full(2, -10.0), np.full(2, 10.0))
    a2 = alloc2.allocate([28.0, 0, 0, 0, 0, 0])  # pinv: [5.6, 11.2] clips; [8, 10] is exact
    assert a2.exact and a2.solver_used and np.isclose(a2.thrust @ [1.0, 2.0], 28.0)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"tcm": np.zeros((5, 5))}, "tcm"),
        ({"u_min": np.full(5, 1.0)}, "u_min"),
        ({"u_max": np.full(4, 1.0)}, "u_min, u_max"),
    ],
)
def test_bad_layout_is_refused(spec, kwargs, field):
    t = spec.thrusters
    args = {"tcm": t.tcm, "u_min": t.u_min, "u_max": t.u_max} | kwargs
    with pytest.raises(ValueError, match=field):
        ThrustAllocator(**args)
