"""The env's fast statics agree with the Pinocchio model and the general LP of uvms_gym.statics."""

import sys
from importlib import resources

import numpy as np
import pytest
import scipy.linalg

from uvms_gym.geometry import rot_z
from uvms_gym.models.pinocchio_model import PinocchioModel
from uvms_gym.spec import spec_from_dict
from uvms_gym.statics import LevelStatics, WrenchLP, max_wrench, wrench_map

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _random_q(spec, rng, roll_balanced: bool = False):
    q = rng.uniform(spec.arm.joint_lower, spec.arm.joint_upper)
    if roll_balanced:
        q[0] = 0.0
    return q


def test_level_statics_match_the_pinocchio_model(spec):
    pm = PinocchioModel(spec)
    ls = LevelStatics(pm)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = _random_q(spec, rng)
        eta = np.array([*rng.uniform(-2, 2, 3), 0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        st = ls.at(q)
        Rz = rot_z(eta[5])
        p, R = pm.fk(eta, q)
        assert np.allclose(p, eta[:3] + Rz @ st.p_E, atol=1e-12)
        assert np.allclose(R, Rz @ st.R_E, atol=1e-12)
        assert np.allclose(pm.jacobian(eta, q), scipy.linalg.block_diag(Rz, Rz) @ st.J, atol=1e-12)
        assert np.allclose(pm.restoring(eta, q), st.g, atol=1e-9)  # level vehicle: g is yaw/position invariant
        origins = pm.frame_positions(np.zeros(6), q, [f"frame{i}" for i in range(spec.n_joints + 1)])
        assert np.allclose(origins, st.origins, atol=1e-12)


@pytest.mark.parametrize("norm", ["l1", "l2", "linf"])
def test_closed_form_lp_equals_max_wrench(spec, norm):
    pm = PinocchioModel(spec)
    ls, lp = LevelStatics(pm), WrenchLP(spec, norm)
    assert not lp.redundant
    rng = np.random.default_rng(2)
    feasible = 0
    for k in range(60):
        q = _random_q(spec, rng, roll_balanced=k % 4 == 0)
        w = float(rng.choice([0.0, 0.5, 0.9]))
        axes = ([1.0, 0.0, 0.0], [1.0, 0.0, 0.0]) if k % 2 else (rng.normal(size=3), rng.normal(size=3))
        axes = tuple(np.asarray(a, float) / np.linalg.norm(a) for a in axes)
        eta = np.array([-1.0, 0.2, 0.1, 0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        st = ls.at(q)
        res = lp.solve(st.g, wrench_map(st.J, st.R_E, *axes), w)
        ref = max_wrench(pm, eta, q, w=w, norm=norm, force_axis=axes[0], moment_axis=axes[1])
        assert res.feasible == ref.feasible
        if ref.feasible:
            feasible += 1
            assert res.objective == pytest.approx(ref.objective, rel=1e-7, abs=1e-7)
            # the returned allocation holds the wrench: S u = g_v + E_v lam within limits
            E = wrench_map(st.J, st.R_E, *axes)
            assert np.allclose(spec.thrusters.tcm @ res.thrust, st.g[:6] + E[:6] @ res.lam, atol=1e-7)
            assert np.all(res.thrust <= spec.thrusters.u_max + 1e-6)
            assert np.all(res.thrust >= spec.thrusters.u_min - 1e-6)
            assert np.all(np.abs(res.joint_torque) <= spec.arm.torque_limits + 1e-6)
    assert feasible >= 20  # the comparison is not vacuous


def _spec_variant(spec, edit):
    data = tomllib.loads((resources.files("uvms_gym") / "data" / f"{spec.name}.toml").read_text(encoding="utf-8"))
    edit(data)
    return spec_from_dict(data, source="edited")


def test_roll_actuated_spec_uses_the_polygon_path(spec):
    def add_roll_thrusters(data):  # a vertical pair at +-y: roll becomes actuated, S is 6 x 6 invertible
        th = data["thrusters"]
        th["positions"] = [*th["positions"], [0.0, 0.4, 0.0]]
        th["directions"] = [*th["directions"], [0.0, 0.0, -1.0]]
        th["u_min"] = [*th["u_min"], -50.0]
        th["u_max"] = [*th["u_max"], 50.0]

    s6 = _spec_variant(spec, add_roll_thrusters)
    pm = PinocchioModel(s6)
    ls, lp = LevelStatics(pm), WrenchLP(s6, "l1")
    assert not lp.redundant and lp._N.shape[0] == 0
    rng = np.random.default_rng(3)
    for _ in range(15):
        q = _random_q(s6, rng)
        st = ls.at(q)
        res = lp.solve(st.g, wrench_map(st.J, st.R_E, [1, 0, 0], [1, 0, 0]), 0.5)
        ref = max_wrench(pm, np.zeros(6), q, w=0.5)
        assert res.feasible == ref.feasible
        if ref.feasible:
            assert res.objective == pytest.approx(ref.objective, rel=1e-7, abs=1e-7)


def test_redundant_thrusters_fall_back_to_the_general_lp(spec):
    def add_second_sway(data):
        th = data["thrusters"]
        th["positions"] = [*th["positions"], [0.3, 0.0, 0.0]]
        th["directions"] = [*th["directions"], [0.0, 1.0, 0.0]]
        th["u_min"] = [*th["u_min"], -50.0]
        th["u_max"] = [*th["u_max"], 50.0]

    s6 = _spec_variant(spec, add_second_sway)
    pm = PinocchioModel(s6)
    ls, lp = LevelStatics(pm), WrenchLP(s6, "l1")
    assert lp.redundant
    q = np.array([0.4, 0.8, 0.7, 0.0])
    eta = np.array([-1.2, 0.3, -0.2, 0.0, 0.0, -0.4])
    st = ls.at(q)
    axes = (np.array([1.0, 0, 0]), np.array([1.0, 0, 0]))
    res = lp.solve(st.g, wrench_map(st.J, st.R_E, *axes), 0.9, model=pm, eta=eta, q=q, axes=axes)
    ref = max_wrench(pm, eta, q, w=0.9)
    assert res.feasible == ref.feasible and res.objective == pytest.approx(ref.objective)


def test_banded_lp_relaxes_only_the_unactuated_rows(spec):
    # slack > 0: a relaxation (objective never below the exact LP's), thrust and torque limits
    # still hold, and the unactuated rows stay within the band
    pm = PinocchioModel(spec)
    ls, lp = LevelStatics(pm), WrenchLP(spec, "l1")
    rng = np.random.default_rng(4)
    S, band = spec.thrusters.tcm, 2.0
    n_feasible = n_wrench = n_gain = 0
    for k in range(40):
        q = _random_q(spec, rng, roll_balanced=k % 3 == 0)
        st = ls.at(q)
        E = wrench_map(st.J, st.R_E, [1.0, 0.0, 0.0], [1.0, 0.0, 0.0])
        exact, relaxed = lp.solve(st.g, E, 0.5), lp.solve(st.g, E, 0.5, slack=band)
        if exact.feasible:
            n_feasible += 1
            assert relaxed.objective >= exact.objective * (1 - 1e-7) - 1e-9  # both within the LP tolerance
            n_gain += relaxed.objective > exact.objective + 1e-6
        if relaxed.objective > 0.0:
            n_wrench += 1
            u, tau = relaxed.thrust, st.g + E @ relaxed.lam
            assert np.all(u <= spec.thrusters.u_max + 1e-6) and np.all(u >= spec.thrusters.u_min - 1e-6)
            assert np.all(np.abs(tau[6:]) <= spec.arm.torque_limits + 1e-6)
            assert np.abs(lp._N @ (tau[:6] - S @ u)).max() <= band + 1e-6
            assert np.allclose(lp._S_pinv @ tau[:6], u, atol=1e-9)
    # the draw exercised each branch: feasible exact LPs, wrenches to check, and the band helping
    assert n_feasible >= 5 and n_wrench >= 10 and n_gain >= 1, (n_feasible, n_wrench, n_gain)
