"""The CasADi, Pinocchio and MuJoCo models agree, and each is right on its own terms.

The ``every_spec`` tests also run on the test fixture specs of :data:`FIXTURE_SPECS` (a URDF arm
whose gripper is a side branch, a tool offset off the tip axis, a vehicle with inertia products
and 6x6 matrices written in flu).
"""

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import random_configurations
from uvms_gym.geometry import integrate, link_points, rpy_to_matrix, so3_log
from uvms_gym.models.casadi_model import CasadiModel
from uvms_gym.models.mujoco_model import MujocoModel
from uvms_gym.models.pinocchio_model import numeric_model

DATA = Path(__file__).parent / "data"
# Fixture specs every model-level every_spec test runs on too; SOLVED_FIXTURE_SPECS also solve the default goal.
SOLVED_FIXTURE_SPECS = [str(DATA / "girona500_grip6_tool_offset.toml")]
FIXTURE_SPECS = [*SOLVED_FIXTURE_SPECS, str(DATA / "flu_vehicle.toml")]


def on_fixture_specs(names: list[str]):
    """Parametrize ``spec`` (the conftest fixture, indirectly) over fixture spec files."""
    return pytest.mark.parametrize("spec", names, ids=[Path(n).stem for n in names], indirect=True, scope="session")


@pytest.fixture(scope="module")
def models(spec):
    return CasadiModel(spec), numeric_model(spec), MujocoModel(spec, scene=None)


@pytest.fixture(scope="module")
def girona_models(girona):
    return CasadiModel(girona), numeric_model(girona), MujocoModel(girona, scene=None)


def test_ee_at_zero_configuration(girona, girona_models):
    spec, models = girona, girona_models
    # thesis table 4.1 / eq. 4.2: with q = 0 the EE is straight below frame {3}, x_E pointing down
    for m in models:
        p, R = m.fk(np.zeros(6), np.zeros(4))
        np.testing.assert_allclose(p, [0.75 + 0.1 + 0.26 + 0.09, 0.0, 0.45 + 0.29], atol=1e-12)
        np.testing.assert_allclose(R[:, 0], [0.0, 0.0, 1.0], atol=1e-12)
    pts = link_points(spec, np.zeros(6), np.zeros(4))
    np.testing.assert_allclose(pts[-1][:2], pts[-2][:2], atol=1e-12)


@pytest.mark.every_spec
def test_three_models_agree_at_100_configurations(spec, models):
    _three_models_agree(spec, models)


@on_fixture_specs(FIXTURE_SPECS)
def test_three_models_agree_on_the_fixture_specs(spec, models):
    assert np.any(spec.arm.ee_translation != 0)  # what the EE check below must handle
    _three_models_agree(spec, models)


def _three_models_agree(spec, models):
    reference = models[1]  # Pinocchio
    R_nE, t_nE = rpy_to_matrix(spec.arm.ee_rpy), spec.arm.ee_translation
    for eta, q in random_configurations(spec, 100, seed=1):
        p_ref, R_ref = reference.fk(eta, q)
        J_ref, g_ref = reference.jacobian(eta, q), reference.restoring(eta, q)
        # the EE is the tip {n} moved by the tool offset, which is given in {n}: R_In = R_IE R_nE^T
        np.testing.assert_allclose(p_ref, link_points(spec, eta, q)[-1] + R_ref @ R_nE.T @ t_nE, atol=1e-9)
        for m in (models[0], models[2]):
            p, R = m.fk(eta, q)
            np.testing.assert_allclose(p, p_ref, atol=1e-9)
            np.testing.assert_allclose(R, R_ref, atol=1e-9)
            np.testing.assert_allclose(m.jacobian(eta, q), J_ref, atol=1e-9)
            np.testing.assert_allclose(m.restoring(eta, q), g_ref, atol=1e-9)
    for m in models:
        np.testing.assert_allclose(m.tcm, spec.thrusters.tcm, atol=1e-12)


@pytest.mark.every_spec
def test_jacobian_matches_finite_differences(spec, models):
    _jacobian_matches_finite_differences(spec, models)


@on_fixture_specs(FIXTURE_SPECS)
def test_jacobian_matches_finite_differences_on_the_fixture_specs(spec, models):
    _jacobian_matches_finite_differences(spec, models)


def _jacobian_matches_finite_differences(spec, models):
    rng = np.random.default_rng(2)
    h = 1e-6
    for eta, q in random_configurations(spec, 20, seed=3):
        zeta = rng.normal(size=spec.nv)
        (pp, Rp), (pm, Rm) = (models[1].fk(*integrate(eta, q, zeta, s * h)) for s in (1, -1))
        twist_fd = np.concatenate([(pp - pm) / (2 * h), so3_log(Rp @ Rm.T) / (2 * h)])
        for m in models[:2]:  # MuJoCo's Jacobian is checked against these in the agreement test
            np.testing.assert_allclose(m.jacobian(eta, q) @ zeta, twist_fd, atol=1e-6)


@pytest.mark.every_spec
def test_restoring_is_the_gradient_of_the_hydrostatic_potential(spec, models):
    _restoring_is_the_gradient_of_the_potential(spec, models)


@on_fixture_specs(FIXTURE_SPECS)
def test_restoring_is_the_gradient_of_the_potential_on_the_fixture_specs(spec, models):
    _restoring_is_the_gradient_of_the_potential(spec, models)


def _restoring_is_the_gradient_of_the_potential(spec, models):
    # g . zeta = dU/dt along a motion with body velocity zeta (thesis eqs. 2.63-2.71)
    rng = np.random.default_rng(4)
    h = 1e-5
    pin_ = models[1]
    for eta, q in random_configurations(spec, 20, seed=5):
        zeta = rng.normal(size=spec.nv)
        dU = (pin_.potential(*integrate(eta, q, zeta, h)) - pin_.potential(*integrate(eta, q, zeta, -h))) / (2 * h)
        for m in models[:2]:
            assert abs(m.restoring(eta, q) @ zeta - dU) < 1e-5 * (1 + abs(dU))


def test_restoring_at_rest_is_net_weight(girona, girona_models):
    # upright vehicle: heave row is -(W - B) of the whole system; no sway or roll load with q1 = 0
    spec, models = girona, girona_models
    f = spec.fluid
    net = (spec.vehicle.mass + spec.arm.link_mass.sum()) - f.rho * (spec.vehicle.volume + spec.arm.link_volume.sum())
    for m in models:
        g = m.restoring(np.zeros(6), np.array([0.0, 0.3, -0.2, 1.0]))
        assert g[2] == pytest.approx(-net * f.g, abs=1e-9)
        assert abs(g[1]) < 1e-12 and abs(g[3]) < 1e-12


@pytest.mark.parametrize("bad", [dict(eta=[0.0] * 5), dict(q=[0.0, np.nan, 0.0, 0.0]), dict(eta="abc")])
def test_bad_configuration_is_rejected(girona_models, bad):
    models = girona_models
    args = dict(eta=np.zeros(6), q=np.zeros(4)) | bad
    for m in models:
        with pytest.raises(ValueError, match="eta|q"):
            m.fk(args["eta"], args["q"])


# Poses each shipped spec reaches (a user's spec, $UVMS_GYM_SPEC, is held at the first one).
HOLD_POSES = {
    "girona500_arm5e": (([0, 0, 0, 0, 0, 0], 0.9), ([-0.5, 0.3, 0.2, 0.4, 0.1, -0.3], 0.5)),
    "bluerov2_heavy_alpha5": (([0, 0, 0, 0, 0, 0], 0.9), ([-0.3, 0.2, 0.1, 0.4, 0.1, -0.3], 0.5)),
}


@pytest.mark.every_spec
def test_mujoco_holds_the_nlp_optimum_with_its_wrench(spec):
    _mujoco_holds_the_nlp_optimum(spec)


@on_fixture_specs(SOLVED_FIXTURE_SPECS)
def test_mujoco_holds_the_nlp_optimum_on_the_fixture_specs(spec):
    _mujoco_holds_the_nlp_optimum(spec)


def _mujoco_holds_the_nlp_optimum(spec):
    # The optimiser's thrusts and joint torques, with h_e applied at the EE, hold
    # the UVMS still in MuJoCo (hydrostatics applied explicitly): the statics are physics.
    # (at poses the spec reaches, from whichever start finds them: the statics are under test, not a start)
    from uvms_gym.optim import HoverProblem
    from uvms_gym.optim.multistart import find_configuration

    problem = HoverProblem(spec)
    sim = MujocoModel(spec, scene=None)
    for pose, w in HOLD_POSES.get(spec.name, (([0, 0, 0, 0, 0, 0], 0.9),)):
        sol = find_configuration(problem, pose, w=w)
        assert sol.success, f"{sol.route}: {sol.message}"
        _, R_E = problem.numeric.fk(sol.eta, sol.q)
        h_e = np.concatenate([sol.lam[0] * R_E[:, 0], sol.lam[1] * R_E[:, 0]])
        sim.set_state(sol.eta, sol.q)
        acc = sim.accelerations(np.concatenate([sol.thrust, sol.joint_torque]), ee_wrench=h_e)
        assert np.abs(acc).max() < 1e-6
        # without the wrench the same actuation does not balance: the check has teeth
        acc_free = sim.accelerations(np.concatenate([sol.thrust, sol.joint_torque]))
        assert np.abs(acc_free).max() > 1e-2


def test_one_pass_statics_equal_the_separate_queries(spec, models):
    pin_ = models[1]
    names = ("frame0", "frame2", "ee")
    for eta, q in random_configurations(spec, 10, seed=9):
        st = pin_.statics(eta, q, names)
        p, R = pin_.fk(eta, q)
        np.testing.assert_allclose(st["p"], p, atol=1e-12)
        np.testing.assert_allclose(st["R"], R, atol=1e-12)
        np.testing.assert_array_equal(st["J"], pin_.jacobian(eta, q))
        # buoyancy from the reversed-gravity model vs the sum of CB Jacobians: equal to rounding
        np.testing.assert_allclose(st["g"], pin_.restoring(eta, q), rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(st["frames"], pin_.frame_positions(eta, q, list(names)), atol=1e-12)
        np.testing.assert_array_equal(pin_.statics(eta, q, list(names))["frames"], st["frames"])
    assert pin_.statics(eta, q)["frames"].shape == (0, 3)
    for query in (pin_.statics, pin_.frame_positions):
        with pytest.raises(ValueError, match="frames: unknown frame 'frame9'"):
            query(eta, q, ("frame0", "frame9"))


def test_statics_results_are_not_overwritten_by_the_next_call(spec, models):
    pin_ = models[1]
    (eta, q), (eta2, q2) = random_configurations(spec, 2, seed=12)
    st = pin_.statics(eta, q, ("frame1",))
    kept = {k: v.copy() for k, v in st.items()}
    pin_.statics(eta2, q2, ("frame1",))
    pin_.restoring(eta2, q2)
    for k, v in kept.items():
        np.testing.assert_array_equal(st[k], v)


def test_statics_buoyancy_with_neutral_and_dry_links(spec):
    # A neutrally buoyant link (m = rho V, zero net mass) and a volume-less one (zero buoyant mass).
    import dataclasses

    from uvms_gym.models.pinocchio_model import PinocchioModel

    volume = spec.arm.link_volume.copy()
    volume[0] = spec.arm.link_mass[0] / spec.fluid.rho
    volume[2] = 0.0
    odd = PinocchioModel(dataclasses.replace(spec, arm=dataclasses.replace(spec.arm, link_volume=volume)))
    for eta, q in random_configurations(spec, 10, seed=13):
        np.testing.assert_allclose(odd.statics(eta, q)["g"], odd.restoring(eta, q), rtol=1e-13, atol=1e-12)


def test_pinocchio_configuration_quaternion_is_pinocchios_own(spec, models):
    # the numeric model builds its quaternion in float math: it must be Pinocchio's rpy convention
    import pinocchio as pin

    rng = np.random.default_rng(8)
    for _ in range(50):
        rpy = rng.uniform(-np.pi, np.pi, 3)
        ref = pin.Quaternion(pin.rpy.rpyToMatrix(rpy)).coeffs()
        qpin = models[1].configuration(np.r_[0.1, -0.2, 0.3, rpy], np.zeros(spec.n_joints))
        quat = qpin[3:7]
        assert abs(np.linalg.norm(quat) - 1.0) < 1e-12
        assert min(np.abs(quat - ref).max(), np.abs(quat + ref).max()) < 1e-12  # q and -q: one rotation
