"""Decoding an action into an NLP start: the lean path gives exactly the numbers of the full one.

The start route (``problem.solve(start="policy")``) decodes through :meth:`ConfigurationDecoder.decode`,
which skips what a start does not use (the frame origins, the LP's diagnostics) and keeps the
strip LP's rows in buffers. These tests hold it, bit for bit, to the full path
(:meth:`~ConfigurationDecoder.configuration` + :meth:`~ConfigurationDecoder.wrench`) and the LP to
a transcription of its pairwise-vertex reference.
"""

import math

import numpy as np
import pytest

from uvms_gym.geometry import rpy_to_matrix
from uvms_gym.optim import HoverProblem
from uvms_gym.optim.starts import OBS_HIGH, OBS_LOW, START_SLACK, ConfigurationDecoder, pack
from uvms_gym.statics import wrench_map, wrench_norm
from uvms_gym.tasks import Task, sample_tasks


def _reference_polygon(lp, M, base, lo, hi):
    """The feasible pairwise intersections of the edges of {lo <= base + M lam <= hi}, as first written."""
    A = np.vstack([M, -M])
    b = np.concatenate([hi - base, base - lo])
    i, j = np.triu_indices(A.shape[0], k=1)
    a1, a2 = A[i], A[j]
    det = a1[:, 0] * a2[:, 1] - a1[:, 1] * a2[:, 0]
    ok = np.abs(det) > 1e-12
    a1, a2, b1, b2, det = a1[ok], a2[ok], b[i][ok], b[j][ok], det[ok]
    pts = np.column_stack([(b1 * a2[:, 1] - b2 * a1[:, 1]) / det, (a1[:, 0] * b2 - a2[:, 0] * b1) / det])
    tol = 1e-7 * (1.0 + np.maximum(np.abs(lo), np.abs(hi)))
    vals = pts @ M.T + base
    return pts[((vals >= lo - tol) & (vals <= hi + tol)).all(axis=-1)]


def _reference_strip(lp, g, E, w, slack):
    """(lam, thrust) of the banded LP (thrusters without redundancy), as first written."""
    p, n = lp._p, lp._n
    g_v, g_m, E_v, E_m = g[:6], g[6:], E[:6], E[6:]
    u0, Ng = lp._S_pinv @ g_v, lp._N @ g_v
    Uq, C = lp._S_pinv @ E_v, lp._N @ E_v
    M = np.zeros((p + n + 2, 2))
    M[:p], M[p : p + n], M[p + n :] = Uq, E_m, np.eye(2)
    base = np.zeros(p + n + 2)
    base[:p], base[p : p + n] = u0, g_m
    band = np.full(len(Ng), float(slack))
    d = -Ng
    lo, hi = np.concatenate([lp._lo, -band]), np.concatenate([lp._hi, band])
    pts = _reference_polygon(lp, np.vstack([M, C]), np.concatenate([base, -d]), lo, hi)
    if not len(pts):
        return np.zeros(2), u0
    values = [wrench_norm(v, w, lp.norm) for v in pts]
    lam = np.maximum(pts[values.index(max(values))], 0.0)
    return lam, u0 + Uq @ lam


def _cases(spec, n, seed, decoder):
    """(task, action) pairs: random tasks (weights, axes) and actions, some at the action box's faces."""
    rng = np.random.default_rng(seed)
    out = []
    for task in sample_tasks(n, seed=seed):
        fa, ma = rng.normal(size=3), rng.normal(size=3)
        task = Task(task.pose, float(rng.uniform()), fa / np.linalg.norm(fa), ma / np.linalg.norm(ma))
        a = rng.uniform(-1.0, 1.0, 1 + spec.n_joints)
        a[rng.uniform(size=a.size) < 0.1] = rng.choice([-1.0, 1.0])
        out.append((task, a))
    return out


@pytest.fixture(scope="module", params=["l1", "l2", "linf"])
def decoder(request, girona):
    return ConfigurationDecoder(girona, norm=request.param)


def _reference_level_state(ls, q):
    """(p_E, R_E, J, g, origins) of LevelStatics.at as first written (its own Pinocchio data)."""
    import pinocchio as pin

    m = ls._m
    d = m.createData()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    qpin = ls._qpin.copy()
    qpin[7:] = q
    pin.computeJointJacobians(m, d, qpin)
    pin.updateFramePlacements(m, d)
    J = pin.getFrameJacobian(m, d, ls._ee, lwa)
    g_buoy = sum(b * pin.getFrameJacobian(m, d, f, lwa)[2] for b, f in zip(ls._buoy, ls._cb, strict=True))
    oMe = d.oMf[ls._ee]
    origins = np.array([d.oMf[f].translation for f in ls._origins])
    g = pin.computeGeneralizedGravity(m, d, qpin) + g_buoy
    return oMe.translation.copy(), oMe.rotation.copy(), J, g, origins


def test_lean_statics_are_those_of_at(girona, decoder):
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.uniform(girona.arm.joint_lower, girona.arm.joint_upper)
        want = _reference_level_state(decoder.statics, q)
        full = decoder.statics.at(q)
        for a, b in zip((full.p_E, full.R_E, full.J, full.g, full.origins), want, strict=True):
            assert np.array_equal(a, b)
        for a, b in zip(decoder.statics.statics(q), want[:4], strict=True):
            assert np.array_equal(a, b)


def test_polygon_vertices_match_the_pairwise_reference(decoder):
    lp = decoder.lp
    rng = np.random.default_rng(2)
    for trial in range(300):
        r = int(rng.integers(3, 16))
        M = rng.normal(size=(r, 2)) * rng.choice([1e-3, 1.0, 1e3], size=(r, 1))
        if trial % 3 == 0:  # parallel, repeated and zero rows (det == 0 pairs)
            M[1] = 2.0 * M[0]
            M[2] = 0.0
        base = rng.normal(size=r)
        half = rng.uniform(0.0, 2.0, size=r)
        lo, hi = -half, half
        if trial % 5 == 0:
            lo[0] = hi[0]  # an equality row
        want = _reference_polygon(lp, M, base, lo, hi)
        assert np.array_equal(lp._polygon_vertices(M, base, lo, hi), want)
        tol = 1e-7 * (1.0 + np.maximum(np.abs(lo), np.abs(hi)))
        assert np.array_equal(lp._polygon_vertices(M, base, lo, hi, tol), want)
    # the LP's own rows (the default lo, hi): the same pairs
    M, base = rng.normal(size=(lp._lo.size, 2)), rng.normal(size=lp._lo.size)
    assert np.array_equal(lp._polygon_vertices(M, base), _reference_polygon(lp, M, base, lp._lo, lp._hi))


@pytest.mark.parametrize("slack", [START_SLACK, 0.5, 0.0])
def test_lam_thrust_is_the_lp_answer_bit_for_bit(girona, decoder, slack):
    lp = decoder.lp
    for task, a in _cases(girona, 40, 3, decoder):
        eta, q, st, _ = decoder.configuration(task, a)
        E = wrench_map(st.J, st.R_E, task.force_axis, task.moment_axis)
        lam, thrust = lp.lam_thrust(st.g, E, task.w, slack=slack)
        res = lp.solve(st.g, E, task.w, slack=slack)
        assert np.array_equal(lam, res.lam) and np.array_equal(thrust, res.thrust)
        if slack > 0:
            want_lam, want_thrust = _reference_strip(lp, st.g, E, task.w, slack)
            assert np.array_equal(lam, want_lam) and np.array_equal(thrust, want_thrust)


@pytest.mark.parametrize("slack", [START_SLACK, 0.0])
def test_decode_is_configuration_then_wrench(girona, decoder, slack):
    for task, a in _cases(girona, 40, 4, decoder):
        eta, q, st, _ = decoder.configuration(task, a)
        res = decoder.wrench(task, eta, q, st, slack)
        got = decoder.decode(task, a, slack)
        want = (eta, q, res.lam, np.clip(res.thrust, decoder.u_lo, decoder.u_hi))
        for x, y in zip(got, want, strict=True):
            assert np.array_equal(x, y)


def _reference_observation(decoder, task):
    pos = (task.pose[:3] - decoder.pos_mid) / decoder.pos_half
    R_d = rpy_to_matrix(task.pose[3:6])
    obs = np.concatenate([pos, R_d[:, 0], R_d[:, 1], [task.w], task.force_axis, task.moment_axis])
    return np.clip(obs.astype(np.float32), OBS_LOW, OBS_HIGH), bool(np.any(np.abs(pos) > 1.0 + 1e-9))


def test_observe_is_the_observation(girona, decoder):
    tasks = [t for t, _ in _cases(girona, 60, 5, decoder)]
    tasks.append(Task(np.array([9.0, -9.0, 0.0, 0.1, 0.2, 0.3]), 0.5))  # outside the box: clipped
    tasks.append(Task([0.0, 0.0, 0.0, 0.0, 0.0, math.pi], 1.0, [1, 0, 0], (0.0, 0.0, 1.0)))  # plain lists
    for task in tasks:
        obs, outside = _reference_observation(decoder, task)
        got, got_outside = decoder.observation(task)
        assert got.dtype == np.float32 and np.array_equal(got, obs) and got_outside == outside
        assert np.array_equal(decoder.observe(task), obs)


def test_start_packs_the_decoded_configuration(girona):
    problem = HoverProblem(girona)
    decoder = ConfigurationDecoder(girona, numeric=problem.numeric)
    for task, a in _cases(girona, 20, 6, decoder):
        eta, q, st, _ = decoder.configuration(task, a)
        res = decoder.wrench(task, eta, q, st, START_SLACK)
        want = pack(problem, eta, q, res.lam, np.clip(res.thrust, decoder.u_lo, decoder.u_hi))
        assert np.array_equal(decoder.start(problem, task, a), want)
    with pytest.raises(ValueError, match="action"):
        decoder.start(problem, task, np.full(1 + girona.n_joints, np.nan))


@pytest.mark.every_spec
def test_redundant_thrusters_take_the_general_lp(spec):
    # (the BlueROV2 Heavy's 8 thrusters: lam_thrust is solve's answer through max_wrench)
    decoder = ConfigurationDecoder(spec)
    for task, a in _cases(spec, 3, 7, decoder):
        eta, q, st, _ = decoder.configuration(task, a)
        E = wrench_map(st.J, st.R_E, task.force_axis, task.moment_axis)
        kw = dict(model=decoder.numeric, eta=eta, q=q, axes=(task.force_axis, task.moment_axis), slack=START_SLACK)
        lam, thrust = decoder.lp.lam_thrust(st.g, E, task.w, **kw)
        res = decoder.lp.solve(st.g, E, task.w, **kw)
        assert np.array_equal(lam, res.lam) and np.array_equal(thrust, res.thrust)
