"""The set-point controller's gain bounds: stable on a light platform, unchanged on the default one."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import uvms_gym  # noqa: F401  (registers the envs)
from uvms_gym.envs.setpoint_controller import RHO_MAX, SetpointController, hold_scale, hold_spectral_radius


def test_spectral_radius_of_a_damping_dominated_dof_is_the_relaxation_factor():
    # I << c T: q relaxes by T kp / c per hold, so the radius is |1 - T kp / c| (P only).
    c, T = 0.5, 0.04
    for kp in (5.0, 20.0, 40.0):
        assert hold_spectral_radius(1e-7, c, T, kp, 0.0) == pytest.approx(abs(1 - T * kp / c), abs=1e-3)


def test_spectral_radius_of_a_coupled_loop_is_not_the_worst_single_dof():
    # Two DOFs each stable alone can be unstable together through off-diagonal inertia.
    M = np.array([[0.0155, -0.00775], [-0.00775, 0.00475]])  # a heavy link and a light one
    c, T, kp, kd = np.array([0.333, 0.103]), 0.04, np.array([2.91, 5.03]), np.array([0.053, 0.112])
    alone = max(hold_spectral_radius(M[i, i], c[i], T, kp[i], kd[i]) for i in range(2))
    assert alone < 1.0 < hold_spectral_radius(M, c, T, kp, kd)
    s = hold_scale(M, c, T, kp, kd)
    assert s < 1.0 and hold_spectral_radius(M, c, T, s * kp, s * kd) <= RHO_MAX


def test_default_spec_keeps_the_reference_gains():
    env = gym.make("uvms_gym/ValveTurn-v1")
    ctl = env.unwrapped.controller
    np.testing.assert_array_equal(ctl.gain_scale, 1.0)
    np.testing.assert_array_equal(ctl.kp_vehicle, SetpointController.KP_VEHICLE)
    np.testing.assert_array_equal(ctl.kd_vehicle, SetpointController.KD_VEHICLE)
    np.testing.assert_array_equal(ctl.kp_q, [40.0, 40.0, 20.0, 10.0])
    env.close()


@pytest.mark.parametrize("scene", ["valve_panel", "bluerov2_heavy_alpha5"])
def test_light_platform_holds_still_under_zero_action(scene):
    """The BlueROV2's Alpha 5 wrist oscillated into its torque limits with the reference gains."""
    env = gym.make("uvms_gym/ValveTurn-v1", spec="bluerov2_heavy_alpha5", scene=scene)
    env.reset(seed=0, options={"current": [0.0, 0.0, 0.0]})
    sim = env.unwrapped.sim
    eta0, q0, _ = sim.state()
    for _ in range(150):
        _, _, terminated, _, _ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert not terminated
    eta, q, _ = sim.state()
    assert np.abs(q - q0).max() < 0.02
    assert np.abs(eta[:3] - eta0[:3]).max() < 0.01
    assert np.abs(eta[3:5]).max() < 0.02  # roll (actuated on this vehicle) and pitch held level
    env.close()
