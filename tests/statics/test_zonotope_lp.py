"""The closed-form allocation LP (ZonotopeLP) against scipy's linprog, the reference it replaces."""

import numpy as np
import pytest

import uvms_gym.statics as st
from uvms_gym.models.pinocchio_model import PinocchioModel
from uvms_gym.spec import load_spec
from uvms_gym.statics import ZonotopeLP, _lp, wrench_map

SPEC = load_spec("bluerov2_heavy_alpha5")
MODEL = PinocchioModel(SPEC)


def _configs(rng, count):
    lo, hi = SPEC.arm.joint_lower, SPEC.arm.joint_upper
    for _ in range(count):
        q = rng.uniform(lo, hi)
        eta = np.zeros(6)
        eta[5] = rng.uniform(-3, 3)
        fa, ma = rng.normal(size=3), rng.normal(size=3)
        g = MODEL.restoring(eta, q)
        _, R_E = MODEL.fk(eta, q)
        E = wrench_map(MODEL.jacobian(eta, q), R_E, fa / np.linalg.norm(fa), ma / np.linalg.norm(ma))
        yield g, E


def _reference(S, u_min, u_max, t, g, E, direction):
    """max_wrench's allocation LP on linprog (the same rows)."""
    n, p = len(t), S.shape[1]
    A_ub = np.hstack([np.vstack([E[6:], -E[6:]]), np.zeros((2 * n, p))])
    b_ub = np.concatenate([t - g[6:], t + g[6:]])
    A_eq, b_eq = np.hstack([-E[:6], S]), g[:6]
    bounds = [(0, None)] * 2 + list(zip(u_min, u_max, strict=True))
    c = np.zeros(2 + p)
    c[:2] = -np.asarray(direction, float)
    return _lp(c, A_ub, b_ub, A_eq, b_eq, bounds)


def _check_feasible(S, u_min, u_max, t, g, E, z):
    lam, u = z[:2], z[2:]
    x = g[:6] + E[:6] @ lam
    assert np.all(lam >= 0.0)
    assert np.all(u >= u_min - 1e-9) and np.all(u <= u_max + 1e-9)
    assert np.abs(S @ u - x).max() <= 1e-9 * (1.0 + np.abs(x).max())
    assert np.all(np.abs(g[6:] + E[6:] @ lam) <= t + 1e-9 * (1.0 + t))


def _variant(rng):
    """A generic redundant platform: the BlueROV2's TCM perturbed (no parallel columns),
    asymmetric thrust limits, weaker joints (some configurations cannot hover)."""
    S = SPEC.thrusters.tcm + 0.05 * rng.normal(size=SPEC.thrusters.tcm.shape)
    u_min = -rng.uniform(0.5, 20.0, S.shape[1])
    u_max = rng.uniform(0.5, 20.0, S.shape[1])
    t = rng.uniform(0.05, 3.0, SPEC.n_joints)
    return S, u_min, u_max, t


def _compare(S, u_min, u_max, t, cases, rng):
    zlp = ZonotopeLP(S, u_min, u_max, t)
    n_feasible = n_infeasible = 0
    for g, E in cases:
        poly = zlp.at(g, E)
        for _ in range(3):
            d = rng.uniform(0.0, 1.0, 2)
            ref = _reference(S, u_min, u_max, t, g, E, d)
            got = poly.best_along(d)
            assert (got is None) == (ref is None)
            if ref is None:
                n_infeasible += 1
                continue
            n_feasible += 1
            v_ref, v_got = d @ ref[:2], d @ got[:2]
            assert abs(v_got - v_ref) <= 1e-9 * max(1.0, abs(v_ref))
            _check_feasible(S, u_min, u_max, t, g, E, got)
    return n_feasible, n_infeasible


def test_bluerov2_matches_linprog():
    rng = np.random.default_rng(1)
    S, th = SPEC.thrusters.tcm, SPEC.thrusters
    n_feasible, _ = _compare(S, th.u_min, th.u_max, SPEC.arm.torque_limits, list(_configs(rng, 120)), rng)
    assert n_feasible > 300


def test_variant_matches_linprog_including_infeasible():
    rng = np.random.default_rng(2)
    cases = list(_configs(rng, 40))
    totals = np.zeros(2, int)
    for _ in range(5):
        S, u_min, u_max, t = _variant(rng)
        totals += _compare(S, u_min, u_max, t, cases, rng)
    assert totals[0] > 100 and totals[1] > 20  # both kinds were exercised


@pytest.mark.parametrize("norm", ["l1", "l2", "linf"])
def test_max_wrench_same_optimum_as_linprog(monkeypatch, norm):
    rng = np.random.default_rng(3)
    lo, hi = SPEC.arm.joint_lower, SPEC.arm.joint_upper
    runs = []
    for _ in range(30):
        q, w = rng.uniform(lo, hi), float(rng.uniform(0, 1))
        fa = rng.normal(size=3)
        runs.append((q, w, fa / np.linalg.norm(fa)))
    fast = [st.max_wrench(MODEL, np.zeros(6), q, w=w, norm=norm, force_axis=fa) for q, w, fa in runs]
    monkeypatch.setattr(ZonotopeLP, "of", classmethod(lambda cls, spec: None))
    ref = [st.max_wrench(MODEL, np.zeros(6), q, w=w, norm=norm, force_axis=fa) for q, w, fa in runs]
    for a, b in zip(fast, ref, strict=True):
        assert a.feasible == b.feasible
        assert abs(a.objective - b.objective) <= 1e-9 * max(1.0, b.objective)


def test_only_redundant_full_rank_thrusters():
    assert ZonotopeLP.of(load_spec()) is None  # the Girona500 keeps its own path
    assert ZonotopeLP.of(SPEC) is not None
