"""The models on a vehicle with a full inertia tensor and 6x6 damping: MuJoCo's fullinertia, Pinocchio's
inertia, and Fossen's coupled damping D_l nu + D_q diag(|nu|) nu in the hydrodynamics."""

import dataclasses

import numpy as np
import pytest

from uvms_gym.geometry import rpy_to_matrix
from uvms_gym.models.mujoco_build import build_model
from uvms_gym.models.mujoco_model import MujocoModel
from uvms_gym.models.pinocchio_model import PinocchioModel

INERTIA = np.array([[24.75, 0.4, -1.2], [0.4, 40.2188, 0.3], [-1.2, 0.3, 40.2188]])


def _vehicle(spec, **matrices):
    v = spec.vehicle
    diagonals = {
        "inertia_tensor": "inertia",
        "linear_damping_matrix": "linear_damping",
        "quadratic_damping_matrix": "quadratic_damping",
    }
    changes = {name: m for name, m in matrices.items()} | {
        diagonals[k]: np.diagonal(m).copy() for k, m in matrices.items()
    }
    return dataclasses.replace(spec, vehicle=dataclasses.replace(v, **changes))


def test_mujoco_and_pinocchio_get_the_full_inertia(girona):
    spec = _vehicle(girona, inertia_tensor=INERTIA)
    model = build_model(spec, scene=None)
    R = np.zeros(9)
    import mujoco

    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "vehicle")
    mujoco.mju_quat2Mat(R, model.body_iquat[body])
    R = R.reshape(3, 3)
    np.testing.assert_allclose(R @ np.diag(model.body_inertia[body]) @ R.T, INERTIA, atol=1e-10)
    pm = PinocchioModel(spec)
    np.testing.assert_allclose(pm.model.inertias[1].inertia, INERTIA, atol=1e-14)
    # a diagonal tensor compiles to the very model of the principal moments
    diag = build_model(girona, scene=None)
    again = build_model(_vehicle(girona, inertia_tensor=np.diag(girona.vehicle.inertia)), scene=None)
    np.testing.assert_array_equal(diag.body_inertia, again.body_inertia)
    np.testing.assert_array_equal(diag.body_iquat, again.body_iquat)


def test_coupled_damping_is_fossens_form(girona):
    v = girona.vehicle
    D_l = np.diag(v.linear_damping) + 0.0
    D_l[0, 4], D_l[1, 5], D_l[5, 1] = 5.0, -7.0, 3.0
    D_q = np.diag(v.quadratic_damping) + 0.0
    D_q[2, 4], D_q[4, 0] = 11.0, -2.5
    full = MujocoModel(_vehicle(girona, linear_damping_matrix=D_l, quadratic_damping_matrix=D_q), scene=None)
    diag = MujocoModel(girona, scene=None)
    rng = np.random.default_rng(0)
    for _ in range(20):
        R = rpy_to_matrix(rng.uniform(-0.6, 0.6, 3))
        qvel, current = rng.normal(size=6), rng.normal(scale=0.3, size=3)
        nu = np.concatenate([R.T @ (qvel[:3] - current), qvel[3:]])
        args = (R.reshape(9).tolist(), qvel.tolist(), current.tolist())
        diff = np.array(full._hydro.vehicle_wrench(*args)) - np.array(diag._hydro.vehicle_wrench(*args))
        off_l, off_q = D_l - np.diag(np.diagonal(D_l)), D_q - np.diag(np.diagonal(D_q))
        tau = -(off_l @ nu + off_q @ (np.abs(nu) * nu))  # the coupling terms alone, body frame
        np.testing.assert_allclose(diff, np.concatenate([R @ tau[:3], R @ tau[3:]]), rtol=1e-12, atol=1e-9)
        # the coupled form on diagonal matrices is the per-DOF form (to rounding)
        per_dof = -(v.linear_damping + v.quadratic_damping * np.abs(nu)) * nu
        full._hydro._d_full = (np.diag(v.linear_damping), np.diag(v.quadratic_damping))
        np.testing.assert_allclose(full._hydro.coupled_damping(nu.tolist()), per_dof, rtol=1e-13, atol=1e-12)
        full._hydro._d_full = (D_l, D_q)


def test_a_diagonal_spec_steps_bit_identically_whatever_its_form(girona):
    v = girona.vehicle
    same = _vehicle(
        girona,
        inertia_tensor=np.diag(v.inertia),
        linear_damping_matrix=np.diag(v.linear_damping),
        quadratic_damping_matrix=np.diag(v.quadratic_damping),
    )
    runs = []
    for spec in (girona, same):
        sim = MujocoModel(spec, scene=None)
        sim.current = np.array([0.2, -0.1, 0.05])
        sim.set_state(np.array([0.0, 0.0, 0.0, 0.1, -0.05, 0.3]), np.zeros(spec.n_joints))
        sim.data.qvel[:6] = [0.3, -0.2, 0.1, 0.05, -0.1, 0.2]
        sim.step(np.concatenate([np.full(spec.n_thrusters, 10.0), np.zeros(spec.n_joints)]), n_steps=50)
        runs.append(sim.data.qpos.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("bad", ["added_mass", "inertia"])
def test_replacing_only_the_diagonal_vector_is_refused(girona, bad):
    # a stale matrix beside a new diagonal is a bug, refused where it is made
    with pytest.raises(ValueError, match=f"diagonal differs from Vehicle.{bad}"):
        dataclasses.replace(girona.vehicle, **{bad: getattr(girona.vehicle, bad) + 1.0})
