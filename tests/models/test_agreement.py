"""The CasADi, Pinocchio and MuJoCo models agree, and each is right on its own terms."""

import numpy as np
import pytest

from tests.conftest import random_configurations
from uvms_gym.geometry import integrate, link_points, so3_log
from uvms_gym.models.casadi_model import CasadiModel
from uvms_gym.models.pinocchio_model import numeric_model


@pytest.fixture(scope="module")
def models(spec):
    return CasadiModel(spec), numeric_model(spec)


def test_ee_at_zero_configuration(spec, models):
    # thesis table 4.1 / eq. 4.2: with q = 0 the EE is straight below frame {3}, x_E pointing down
    for m in models:
        p, R = m.fk(np.zeros(6), np.zeros(4))
        np.testing.assert_allclose(p, [0.75 + 0.1 + 0.26 + 0.09, 0.0, 0.45 + 0.29], atol=1e-12)
        np.testing.assert_allclose(R[:, 0], [0.0, 0.0, 1.0], atol=1e-12)
    pts = link_points(spec, np.zeros(6), np.zeros(4))
    np.testing.assert_allclose(pts[-1][:2], pts[-2][:2], atol=1e-12)


def test_casadi_and_pinocchio_agree_at_100_configurations(spec, models):
    cas, pin_ = models
    for eta, q in random_configurations(spec, 100, seed=1):
        p1, R1 = cas.fk(eta, q)
        p2, R2 = pin_.fk(eta, q)
        np.testing.assert_allclose(p1, p2, atol=1e-9)
        np.testing.assert_allclose(R1, R2, atol=1e-9)
        np.testing.assert_allclose(cas.jacobian(eta, q), pin_.jacobian(eta, q), atol=1e-9)
        np.testing.assert_allclose(cas.restoring(eta, q), pin_.restoring(eta, q), atol=1e-9)
        np.testing.assert_allclose(p1, link_points(spec, eta, q)[-1], atol=1e-9)
    np.testing.assert_array_equal(cas.tcm, pin_.tcm)


def test_jacobian_matches_finite_differences(spec, models):
    rng = np.random.default_rng(2)
    h = 1e-6
    for eta, q in random_configurations(spec, 20, seed=3):
        zeta = rng.normal(size=spec.nv)
        (pp, Rp), (pm, Rm) = (models[1].fk(*integrate(eta, q, zeta, s * h)) for s in (1, -1))
        twist_fd = np.concatenate([(pp - pm) / (2 * h), so3_log(Rp @ Rm.T) / (2 * h)])
        for m in models:
            np.testing.assert_allclose(m.jacobian(eta, q) @ zeta, twist_fd, atol=1e-6)


def test_restoring_is_the_gradient_of_the_hydrostatic_potential(spec, models):
    # g . zeta = dU/dt along a motion with body velocity zeta (thesis eqs. 2.63-2.71)
    rng = np.random.default_rng(4)
    h = 1e-5
    pin_ = models[1]
    for eta, q in random_configurations(spec, 20, seed=5):
        zeta = rng.normal(size=spec.nv)
        dU = (pin_.potential(*integrate(eta, q, zeta, h)) - pin_.potential(*integrate(eta, q, zeta, -h))) / (2 * h)
        for m in models:
            assert abs(m.restoring(eta, q) @ zeta - dU) < 1e-5 * (1 + abs(dU))


def test_restoring_at_rest_is_net_weight(spec, models):
    # upright vehicle: heave row is -(W - B) of the whole system; no sway or roll load with q1 = 0
    f = spec.fluid
    net = (spec.vehicle.mass + spec.arm.link_mass.sum()) - f.rho * (spec.vehicle.volume + spec.arm.link_volume.sum())
    for m in models:
        g = m.restoring(np.zeros(6), np.array([0.0, 0.3, -0.2, 1.0]))
        assert g[2] == pytest.approx(-net * f.g, abs=1e-9)
        assert abs(g[1]) < 1e-12 and abs(g[3]) < 1e-12


@pytest.mark.parametrize("bad", [dict(eta=[0.0] * 5), dict(q=[0.0, np.nan, 0.0, 0.0]), dict(eta="abc")])
def test_bad_configuration_is_rejected(spec, models, bad):
    args = dict(eta=np.zeros(6), q=np.zeros(4)) | bad
    for m in models:
        with pytest.raises(ValueError, match="eta|q"):
            m.fk(args["eta"], args["q"])
