"""verify_configuration against a plain reference implementation, and its input checks."""

import itertools

import numpy as np
import pinocchio as pin
import pytest

from tests.conftest import random_configurations
from uvms_gym.geometry import so3_log
from uvms_gym.models.pinocchio_model import PinocchioModel
from uvms_gym.optim import HoverProblem, verify_configuration
from uvms_gym.optim.verify import _excess as _excess_fast
from uvms_gym.optim.verify import _nanmax
from uvms_gym.scene import get_scene
from uvms_gym.statics import box_limits, wrench_map
from uvms_gym.validation import check_vector


def _excess(value, lo, hi) -> float:
    value = np.atleast_1d(value)
    return float(np.max(np.maximum(0.0, np.maximum(lo - value, value - hi)), initial=0.0))


def reference_report(model, eta, q, lam, pose, thrust, actuators, scene, force_axis, moment_axis, fix_roll_pitch):
    """The checks written out with numpy and the model's separate queries (fk, jacobian, restoring, ...)."""
    spec, veh, n = model.spec, model.spec.vehicle, model.spec.n_joints
    eta, q, lam, pose = (np.asarray(a, float) for a in (eta, q, lam, pose))
    scene = get_scene(scene)
    p_E, R_E = model.fk(eta, q)
    v = {
        "position": float(np.max(np.abs(p_E - pose[:3]))),
        "orientation": float(np.linalg.norm(so3_log(pin.rpy.rpyToMatrix(pose[3:6]).T @ R_E))),
    }
    if fix_roll_pitch:
        v["attitude"] = float(np.max(np.abs(eta[3:5])))
    else:
        v["attitude"] = max(_excess(eta[3], *veh.roll_limits), _excess(eta[4], *veh.pitch_limits))
    v["joint_limits"] = _excess(q, spec.arm.joint_lower, spec.arm.joint_upper)
    v["lam_sign"] = float(np.max(np.maximum(0.0, -lam)))
    if scene is not None:
        R_V = pin.rpy.rpyToMatrix(eta[3:6])
        corners = eta[:3] + veh.hull_corners @ R_V.T
        v["panel"] = float(np.max(np.maximum(0.0, corners[:, 0] - (scene.panel_x - scene.panel_clearance))))
        v["seabed"] = float(np.max(np.maximum(0.0, corners[:, 2] - (scene.seabed_z - scene.seabed_clearance))))
        o = model.frame_positions(eta, q, [f"frame{i}" for i in range(n + 1)])
        pts = list(o[2:]) + [0.5 * (o[i] + o[i + 1]) for i in range(1, n)]
        local = [R_V.T @ (p - eta[:3]) for p in pts]
        dists = [np.linalg.norm(np.maximum(0.0, np.maximum(veh.hull_min - p, p - veh.hull_max))) for p in local]
        v["arm_hull"] = float(max(0.0, scene.arm_hull_clearance - min(dists)))
        v["arm_panel"] = float(max(0.0, max(p[0] for p in [*pts, p_E]) - scene.panel_x))
    a_f, a_mu = (np.asarray(a, float) / np.linalg.norm(a) for a in (force_axis, moment_axis))
    tau = model.restoring(eta, q) + wrench_map(model.jacobian(eta, q), R_E, a_f, a_mu) @ lam
    t = spec.arm.torque_limits
    v["joint_torque"] = _excess(tau[6:], -t, t)
    if actuators == "allocation":
        u = np.asarray(thrust, float)
        v["allocation"] = float(np.max(np.abs(spec.thrusters.tcm @ u - tau[:6])))
        v["thrust_limits"] = _excess(u, spec.thrusters.u_min, spec.thrusters.u_max)
    else:
        lo, hi = box_limits(spec)
        v["wrench_box"] = _excess(tau[:6], lo[:6], hi[:6])
    return v, tau, float(np.linalg.norm(p_E - pose[:3]))


@pytest.fixture(scope="module")
def model(spec):
    return PinocchioModel(spec)


@pytest.fixture(params=["python", "cpp"])
def backend(request, model):
    """Run a test on the Python checks and on the C++ kernel (optim/_verify_ext.cpp, if built)."""
    from uvms_gym.optim import fastverify
    from uvms_gym.optim.verify import verification_limits

    lim = verification_limits(model)
    fast = fastverify.fast_verifier(model, lim)
    if request.param == "cpp" and fast is None:
        pytest.skip("the C++ verification is not built (uvms-gym build)")
    with fastverify.using(model, lim, fast if request.param == "cpp" else None):
        yield request.param


@pytest.fixture(scope="module")
def solved(spec):
    """A few (eta, q, lam, pose, thrust) optima, and the same points perturbed off feasibility."""
    problem = HoverProblem(spec)
    rng = np.random.default_rng(3)
    out = []
    for pose in ([0, 0, 0, 0, 0, 0], [0.1, -0.2, 0.3, 0.3, -0.2, 0.5]):
        sol = problem.solve(pose)
        assert sol.success, sol.message
        point = (sol.eta, sol.q, sol.lam, np.asarray(pose, float), sol.thrust)
        out.append(point)
        for _ in range(2):
            out.append(tuple(a + rng.normal(0, 0.2, a.shape) * (1 + 50 * (a is sol.lam)) for a in point))
    return out


OPTIONS = [
    dict(actuators=a, scene=s, fix_roll_pitch=f)
    for a, s, f in itertools.product(("allocation", "box"), ("valve_panel", None), (True, False))
]


@pytest.mark.parametrize("options", OPTIONS)
def test_matches_the_reference_implementation(spec, model, solved, options, backend):
    rng = np.random.default_rng(7)
    points = list(solved)
    for eta, q in random_configurations(spec, 6, seed=11):  # far from hovering, clearances violated
        points.append((eta, q, rng.normal(0, 100, 2), rng.normal(0, 1, 6), rng.normal(0, 50, spec.n_thrusters)))
    for k, (eta, q, lam, pose, u) in enumerate(points):
        axes = ((1.0, 0.0, 0.0), (1.0, 0.0, 0.0)) if k % 2 else (rng.normal(size=3), [0.0, 2.0, -1.0])
        report = verify_configuration(model, eta, q, lam, pose, u, force_axis=axes[0], moment_axis=axes[1], **options)
        v, tau, pos_err = reference_report(
            model, eta, q, lam, pose, u, force_axis=axes[0], moment_axis=axes[1], **options
        )
        assert list(report.violations) == list(v)
        for name, value in v.items():
            assert type(report.violations[name]) is float
            assert report.violations[name] == pytest.approx(value, rel=1e-12, abs=1e-11), name
        np.testing.assert_allclose(report.tau, tau, rtol=1e-12, atol=1e-10)
        np.testing.assert_array_equal(report.joint_torque, report.tau[6:])
        assert report.position_error == pytest.approx(pos_err, rel=1e-14, abs=1e-15)
        assert report.orientation_error == report.violations["orientation"]


def _turned_by_pi(pose, axis):
    R = pin.rpy.rpyToMatrix(pose[3:6]) @ pin.exp3(np.pi * axis / np.linalg.norm(axis))
    return np.concatenate([pose[:3], pin.rpy.matrixToRpy(R)])


def test_an_orientation_turned_by_pi_is_never_ok(model, solved, backend):
    # |vee| * th / sin(th) is 0 at pi: the old formula passed 41 of 100 such points as ok.
    rng = np.random.default_rng(5)
    eta, q, lam, pose, u = solved[0]
    for _ in range(100):
        report = verify_configuration(model, eta, q, lam, _turned_by_pi(pose, rng.normal(size=3)), u)
        assert not report.ok
        assert report.orientation_error == pytest.approx(np.pi, abs=1e-6)


def test_python_and_cpp_agree_near_pi(model, solved):
    from uvms_gym.optim import fastverify
    from uvms_gym.optim.verify import verification_limits

    lim = verification_limits(model)
    fast = fastverify.fast_verifier(model, lim)
    if fast is None:
        pytest.skip("the C++ verification is not built (uvms-gym build)")
    rng = np.random.default_rng(6)
    eta, q, lam, pose, u = solved[0]
    for angle in (np.pi, np.pi - 1e-9, np.pi - 1e-6, 2.0):
        n = rng.normal(size=3)
        R = pin.rpy.rpyToMatrix(pose[3:6]) @ pin.exp3(angle * n / np.linalg.norm(n))
        p = np.concatenate([pose[:3], pin.rpy.matrixToRpy(R)])
        reports = []
        for impl in (None, fast):
            with fastverify.using(model, lim, impl):
                reports.append(verify_configuration(model, eta, q, lam, p, u))
        assert reports[0].orientation_error == pytest.approx(reports[1].orientation_error, abs=1e-12)
        assert reports[0].orientation_error == pytest.approx(angle, abs=1e-6)


def test_an_arm_through_the_panel_is_never_ok(spec, model, solved, backend):
    # Move an optimum forward until the arm crosses the panel plane but the hull stays clear.
    eta, q, lam, pose, u = solved[0]
    sc = get_scene("valve_panel")
    p_E, _ = model.fk(eta, q)
    shift = sc.panel_x - p_E[0] + 0.05
    eta2, pose2 = eta.copy(), pose.copy()
    eta2[0] += shift
    pose2[0] += shift
    report = verify_configuration(model, eta2, q, lam, pose2, u)
    assert report.violations["arm_panel"] == pytest.approx(0.05, abs=1e-9)
    assert not report.ok and report.worst.split()[0] in ("arm_panel", "panel")


def test_solutions_verify_and_perturbations_do_not(model, solved, backend):
    for k, (eta, q, lam, pose, u) in enumerate(solved):
        assert verify_configuration(model, eta, q, lam, pose, u).ok == (k % 3 == 0)


def test_lists_and_arrays_give_the_same_report(model, solved):
    eta, q, lam, pose, u = solved[1]
    a = verify_configuration(model, eta, q, lam, pose, u)
    b = verify_configuration(model, eta.tolist(), list(q), tuple(lam), pose.tolist(), u.tolist())
    assert a.violations == b.violations
    np.testing.assert_array_equal(a.tau, b.tau)


def test_an_overflowing_wrench_is_never_ok(model, solved, backend):
    eta, q, _, pose, u = solved[0]
    for lam in ([1e308, 1e308], [1.7e308, -1.7e308]):  # the second overflows tau to inf
        report = verify_configuration(model, eta, q, lam, pose, u, actuators="box")
        v, _, _ = reference_report(model, eta, q, lam, pose, u, "box", "valve_panel", (1, 0, 0), (1, 0, 0), True)
        assert not report.ok
        for name in ("joint_torque", "wrench_box"):
            np.testing.assert_allclose(report.violations[name], v[name], rtol=1e-12)


def test_a_nan_is_never_skipped():
    # Python's max() keeps its first argument against a NaN; np.max (the reference) propagates it.
    assert np.isnan(_excess_fast([0.5, np.nan, 0.1], [0.0] * 3, [1.0] * 3))
    assert np.isnan(_nanmax([0.0, np.nan]))
    assert _excess_fast([np.inf, 0.5], [0.0] * 2, [1.0] * 2) == np.inf
    assert _excess_fast([-0.5, 0.5, 1.25], [0.0] * 3, [1.0] * 3) == 0.5


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("eta", [0.0] * 5, r"eta: expected shape \(6,\)"),
        ("q", np.full(4, np.inf), "q: non-finite"),
        ("lam", [0.0, np.nan], "lam: non-finite"),
        ("pose", "origin", "pose: expected 6 numbers"),
        ("thrust", None, "thrust: the allocation model needs the thrusts"),
        ("thrust", np.zeros(4), r"thrust: expected shape \(5,\)"),
        ("force_axis", [1.0, np.nan, 0.0], "axis: non-finite"),
        ("moment_axis", [1.0, 0.0], r"axis: expected shape \(3,\)"),
    ],
)
def test_bad_input_names_the_field(model, solved, field, value, match):
    eta, q, lam, pose, u = solved[0]
    kwargs = dict(eta=eta, q=q, lam=lam, pose=pose, thrust=u)
    kwargs[field] = value
    with pytest.raises(ValueError, match=match):
        verify_configuration(model, **kwargs)


def test_vector_fast_path_returns_the_same_array_and_still_checks():
    a = np.array([1.0, 2.0, 3.0])
    assert check_vector(a, 3, "a") is a
    assert check_vector(np.array([1e308, 1e308]), 2, "big").tolist() == [1e308, 1e308]  # the sum overflows: full check
    for bad, match in ((np.array([1.0, np.inf]), "non-finite"), (np.array([np.nan, 1.0]), "non-finite")):
        with pytest.raises(ValueError, match=f"x: {match}"):
            check_vector(bad, 2, "x")
    with pytest.raises(ValueError, match=r"x: expected shape \(2,\)"):
        check_vector(a, 2, "x")
    assert check_vector([1, 2], 2, "x").dtype == np.float64


def test_a_nan_check_is_never_ok():
    from uvms_gym.optim.verify import VerificationReport

    for order in ([0.0, float("nan")], [float("nan"), 0.0]):
        report = VerificationReport(
            0.0, 0.0, dict(zip("ab", order, strict=True)), tau=np.zeros(1), joint_torque=np.zeros(1)
        )
        assert not report.ok and np.isnan(report.max_violation)


@pytest.mark.parametrize("which", ["python", "cpp"])
def test_a_one_joint_arm_verifies_on_both_backends(which, tmp_path):
    """A 1-joint arm has no arm point beyond its mount: no arm-hull term (as in the NLP), not a crash on min([])."""
    from importlib import resources

    from tests.envs.test_hover_config import ONE_JOINT_ARM
    from uvms_gym.optim import fastverify
    from uvms_gym.optim.verify import verification_limits
    from uvms_gym.spec import load_spec

    text = (resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text()
    (tmp_path / "one.toml").write_text(
        text[: text.index("[arm]")].replace("girona500_arm5e", "one_joint") + ONE_JOINT_ARM
    )
    spec = load_spec(tmp_path / "one.toml")
    model = PinocchioModel(spec)
    lim = verification_limits(model)
    fast = fastverify.fast_verifier(model, lim) if which == "cpp" else None
    if which == "cpp" and fast is None:
        pytest.skip("the C++ verification is not built (uvms-gym build)")
    eta, q = np.array([-1.0, 0.0, 0.0, 0.0, 0.0, 0.0]), np.zeros(1)
    p, R = model.fk(eta, q)
    pose = np.concatenate([p, pin.rpy.matrixToRpy(R)])
    with fastverify.using(model, lim, fast):
        report = verify_configuration(model, eta, q, [0.0, 0.0], pose, np.zeros(spec.n_thrusters), scene="valve_panel")
    assert report.violations["arm_hull"] == 0.0
    assert report.position_error < 1e-12
