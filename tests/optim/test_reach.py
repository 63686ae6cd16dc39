"""Certified orientation reach (uvms_gym.optim.reach): rigorous bounds, and unreachable tilts refused."""

import numpy as np
import pytest
from scipy.optimize import minimize

from uvms_gym.geometry import rpy_to_matrix
from uvms_gym.models.pinocchio_model import PinocchioModel
from uvms_gym.optim import HoverProblem
from uvms_gym.optim.reach import (
    ReachCheck,
    _lipschitz,
    _z_row,
    _z_rows,
    cached_tilt_range,
    tilt_range,
    unreachable_reason,
)


def _variables(spec, rng, n, level):
    att = np.zeros((n, 2)) if level else rng.uniform([-0.5, -0.5], [0.5, 0.5], (n, 2))
    return np.column_stack([att, rng.uniform(spec.arm.joint_lower, spec.arm.joint_upper, (n, spec.n_joints))])


def test_z_rows_match_pinocchio(spec):
    numeric = PinocchioModel(spec)
    rng = np.random.default_rng(0)
    v = _variables(spec, rng, 30, level=False)
    rows = _z_rows(spec, v)
    for k in range(len(v)):
        eta = np.array([0.3, -0.2, 0.1, v[k, 0], v[k, 1], rng.uniform(-3, 3)])  # position and yaw: no effect
        np.testing.assert_allclose(rows[k], numeric.fk(eta, v[k, 2:])[1][2], atol=1e-12)


@pytest.mark.parametrize("level", [True, False], ids=["level", "free-attitude"])
def test_lipschitz_bounds_hold(spec, level):
    # |d R_E[2, j] / d v_k| <= L[k, j], and L = 0 marks entries a variable cannot change (on a
    # level vehicle roll and pitch are held at 0, so their bound does not matter).
    rng = np.random.default_rng(1)
    L = _lipschitz(spec, level)
    v = _variables(spec, rng, 50, level)
    h = 1e-6
    for k in range(2 if level else 0, v.shape[1]):
        dv = np.zeros(v.shape[1])
        dv[k] = h
        deriv = (_z_rows(spec, v + dv) - _z_rows(spec, v - dv)) / (2 * h)
        assert np.all(np.abs(deriv) <= L[k] + 1e-6), (k, np.abs(deriv).max(axis=0), L[k])


def test_bounds_enclose_and_are_tight(spec):
    bounds = tilt_range(spec, (0.0, 0.0), (0.0, 0.0))
    rng = np.random.default_rng(2)
    rows = _z_rows(spec, _variables(spec, rng, 5000, level=True))
    assert np.all(rows >= bounds[:, 0] - 1e-12) and np.all(rows <= bounds[:, 1] + 1e-12)
    # The EE pitch limit of a level vehicle: a local optimiser gets within the search tolerance.
    lo, hi = spec.arm.joint_lower, spec.arm.joint_upper

    def r20(q):
        return _z_rows(spec, np.concatenate([[0.0, 0.0], q])[None, :])[0, 0]

    found = min(minimize(r20, rng.uniform(lo, hi), bounds=list(zip(lo, hi, strict=True))).fun for _ in range(10))
    assert bounds[0, 0] <= found <= bounds[0, 0] + 1e-4


def test_unreachable_pitch_is_proven_infeasible(spec):
    problem = HoverProblem(spec)
    max_pitch = float(np.arcsin(-cached_tilt_range(spec, (0.0, 0.0), (0.0, 0.0))[0, 0]))
    assert 0.4 < max_pitch < 0.5  # the ARM 5E on a level vehicle
    sol = problem.solve([-0.5, 0.0, 0.0, 0.0, max_pitch + 0.01, 0.0])
    assert sol.status == "infeasible" and sol.proven_infeasible and not sol.success
    assert sol.iterations == 0 and "orientation out of reach" in sol.message
    # With roll and pitch free the vehicle can tilt the arm: not refused by the tilt test.
    free = HoverProblem(spec, fix_roll_pitch=False)
    pose = np.array([-0.5, 0.0, 0.0, 0.0, max_pitch + 0.01, 0.0])
    assert "orientation" not in unreachable_reason(spec, free.scene, False, pose)
    # Just inside the limit the tilt test says nothing.
    assert unreachable_reason(spec, problem.scene, True, np.array([-0.5, 0.0, 0.0, 0.0, max_pitch - 0.01, 0.0])) == ""


def test_unreachable_checks_are_those_of_reach(spec):
    # ReachCheck (HoverProblem's, one per problem) keeps unreachable_reason's numbers; its verdicts and
    # messages stay unreachable_reason's: behind the panel, too deep, an EE tilt out of reach, or none.
    v = spec.vehicle
    rng = np.random.default_rng(12)
    poses = [
        rng.uniform([-1.5, -1.5, -1.5, -np.pi, -np.pi / 2, -np.pi], [0.6, 1.5, 3.0, np.pi, np.pi / 2, np.pi])
        for _ in range(300)
    ]
    for problem in (HoverProblem(spec), HoverProblem(spec, fix_roll_pitch=False), HoverProblem(spec, scene=None)):
        sc = problem.scene
        check = ReachCheck(spec, sc, problem.fix_roll_pitch)
        if sc is not None:  # just behind/in front of the panel plane, just above/below the deepest reach
            z = sc.seabed_z - sc.seabed_clearance - problem.spec.vehicle.hull_max[2]
            for x in (sc.panel_x, np.nextafter(sc.panel_x, np.inf)):
                poses.append(np.array([x, 0.0, 0.0, 0.0, 0.0, 0.0]))
            poses += [np.array([0.0, 0.0, z + dz, 0.0, 0.0, 0.0]) for dz in (0.5, 1.0, 1.5, 2.0, 3.0)]
        # EE pitches within 0.5e-9 of the tilt test's thresholds (R_d[2, 0] = -sin(pitch))
        tilt = cached_tilt_range(
            spec, *(((0.0, 0.0),) * 2 if problem.fix_roll_pitch else (v.roll_limits, v.pitch_limits))
        )
        edges = [b + s * (1e-9 + e) for b, s in ((tilt[0, 0], -1.0), (tilt[0, 1], 1.0)) for e in (-5e-10, 5e-10)]
        near = [np.array([-0.5, 0.0, 0.0, 0.0, -np.arcsin(z), 0.0]) for z in edges if abs(z) < 1.0]
        verdicts = set()
        for pose in poses + near:
            want = unreachable_reason(spec, sc, problem.fix_roll_pitch, pose)
            assert problem.unreachable_reason(pose) == want
            assert check.reason(pose) == want
            verdicts.add(want.split(" ")[1] if want else "")
        assert {"", "x", "depth", "orientation"} <= verdicts or sc is None


def test_the_tilt_row_is_that_of_rpy_to_matrix():
    rng = np.random.default_rng(13)
    special = [0.0, -0.0, np.pi / 2, -np.pi / 2, np.pi, -np.pi, 1e-300]
    rpys = [rng.uniform(-np.pi, np.pi, 3) for _ in range(2000)]
    rpys += [np.array([r, p, y]) for r in special for p in special for y in (0.0, 1.0)]
    for rpy in rpys:
        assert np.array_equal(_z_row(rpy[0], rpy[1]), rpy_to_matrix(rpy)[2])  # (-0.0 == 0.0)
