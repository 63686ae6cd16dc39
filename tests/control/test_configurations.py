"""Grasp configurations: the nominal IK's seeded restarts, the optimal configuration's start route."""

import numpy as np

from uvms_gym.control.configurations import grasp_configuration, ik_configuration
from uvms_gym.geometry import rpy_to_matrix, so3_log
from uvms_gym.models.pinocchio_model import PinocchioModel

# An EE orientation the Girona500's arm reaches with a level vehicle, where SLSQP from the mid-range
# joints (the nominal rule's q_ref) stalls short of it: a single start reports no configuration.
HARD_POSE = np.array([0.0, 0.0, 0.0, 2.6206, -0.6375, 0.7145])


def test_the_nominal_ik_finds_with_seeded_restarts_what_a_single_start_misses(girona):
    model = PinocchioModel(girona)
    lo, hi = girona.arm.joint_lower, girona.arm.joint_upper
    mid, yaw = 0.5 * (lo + hi), float(HARD_POSE[5])
    assert ik_configuration(model, HARD_POSE, 0.0, 0.0, yaw, mid, restarts=0) is None  # the single-start rule
    eta, q = ik_configuration(model, HARD_POSE, 0.0, 0.0, yaw, mid)
    p, R = model.fk(eta, q)
    assert np.linalg.norm(p - HARD_POSE[:3]) < 1e-9
    assert np.abs(so3_log(rpy_to_matrix(HARD_POSE[3:]).T @ R)).max() < 1e-8
    assert np.all(q >= lo) and np.all(q <= hi) and np.allclose(eta[3:], [0.0, 0.0, yaw])
    again = ik_configuration(model, HARD_POSE, 0.0, 0.0, yaw, mid)
    assert np.array_equal(again[1], q)  # seeded: the same answer every time


def test_the_optimal_configuration_comes_from_the_policy_route(girona):
    """The grasp pose's optimum comes from find_configuration's routes (the shipped policy here), verified."""
    from uvms_gym.control.configurations import _seeded_solve
    from uvms_gym.optim import HoverProblem

    problem = HoverProblem(girona, w=1.0)
    sol, route = _seeded_solve(problem, np.zeros(6), 1.0)
    assert sol.success and route == sol.route == "policy" and sol.max_violation <= 1e-6
    p, R = PinocchioModel(girona).fk(sol.eta, sol.q)
    assert np.linalg.norm(p) < 1e-6 and np.linalg.norm(so3_log(R)) < 1e-6


def test_a_grasp_configuration_error_names_the_scene(girona):
    import pytest

    from uvms_gym.control.configurations import GraspPoseError
    from uvms_gym.scene import Scene

    far = Scene(name="far_panel", panel_x=-5.0)  # the panel behind the handle: the EE cannot reach it
    with pytest.raises(GraspPoseError, match=r"^spec 'girona500_arm5e', scene 'far_panel': no optimal"):
        grasp_configuration(girona, "optimal", scene=far)
