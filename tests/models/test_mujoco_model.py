"""Tests of the MuJoCo UVMS model against the spec and the numpy geometry (hydrostatics, frames, stepping)."""

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")  # headless rendering; must precede the first mujoco import

import sys  # noqa: E402
from importlib import resources  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from uvms_gym.geometry import (  # noqa: E402
    dh_transform,
    ee_transform,
    link_offset,
    link_points,
    matrix_to_rpy,
    mount_transform,
    rot_z,
    rpy_to_matrix,
    transform,
)
from uvms_gym.models.mujoco_model import MujocoModel, build_mjspec  # noqa: E402
from uvms_gym.spec import load_spec, spec_from_dict  # noqa: E402

from ._render import hull_pixel, is_orange  # noqa: E402

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SPEC = load_spec()
N = SPEC.n_joints
LO, HI = SPEC.arm.joint_lower, SPEC.arm.joint_upper


@pytest.fixture(scope="module")
def model() -> MujocoModel:
    return MujocoModel(SPEC)


def random_config(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    eta = np.concatenate([rng.uniform(-3, 3, 3), rng.uniform(-0.5, 0.5, 2), rng.uniform(-np.pi, np.pi, 1)])
    return eta, rng.uniform(LO, HI)


def hover_config(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Roll = pitch = 0 and q1 = 0: the arm lies in the vehicle's x-z plane, so roll is balanced."""
    eta = np.array(
        [rng.uniform(-6, -4), rng.uniform(-2, 2), rng.uniform(-1, 0.5), 0.0, 0.0, rng.uniform(-np.pi, np.pi)]
    )
    margin = 0.1 * (HI - LO)
    q = rng.uniform(LO + margin, HI - margin)
    q[0] = 0.0
    return eta, q


def integrate(eta, q, zeta, h):
    """Move along the body velocity zeta for time h: eta1 += R v1 h, R <- R exp(S(v2) h), q += qdot h."""
    R = rpy_to_matrix(eta[3:6])
    p = eta[:3] + h * R @ zeta[:3]
    R_new = R @ Rotation.from_rotvec(h * zeta[3:6]).as_matrix()
    return np.concatenate([p, matrix_to_rpy(R_new)]), q + h * zeta[6:]


def reference_fk(eta, q, spec=SPEC) -> np.ndarray:
    """I_T_E from the numpy geometry, independent of MuJoCo."""
    T = transform(rpy_to_matrix(eta[3:6]), eta[:3]) @ mount_transform(spec)
    for i, (d, theta0, a, alpha) in enumerate(spec.arm.dh):
        T = T @ dh_transform(d, q[i] + theta0, a, alpha)
    return T @ ee_transform(spec)


def hydrostatic_potential(eta, q) -> float:
    """U = -sum m_k g_I . r_CGk + sum rho V_k g_I . r_CBk with g_I = [0, 0, g] (NED)."""
    g, rho = SPEC.fluid.g, SPEC.fluid.rho
    v, arm = SPEC.vehicle, SPEC.arm
    T = transform(rpy_to_matrix(eta[3:6]), eta[:3])
    U = -v.mass * g * (T[:3, :3] @ v.cg + T[:3, 3])[2] + rho * v.volume * g * (T[:3, :3] @ v.cb + T[:3, 3])[2]
    T = T @ mount_transform(SPEC)
    for i, (d, theta0, a, alpha) in enumerate(arm.dh):
        T_link = T @ transform(rot_z(q[i] + theta0), np.zeros(3))
        off = link_offset(SPEC, i)
        z_cg = (T_link[:3, :3] @ (arm.cg_fraction[i] * off) + T_link[:3, 3])[2]
        z_cb = (T_link[:3, :3] @ (arm.cb_fraction[i] * off) + T_link[:3, 3])[2]
        U += -arm.link_mass[i] * g * z_cg + rho * arm.link_volume[i] * g * z_cb
        T = T @ dh_transform(d, q[i] + theta0, a, alpha)
    return U


def hold_ctrl(model: MujocoModel, eta, q, ee_wrench=None) -> np.ndarray:
    """Thrusts and joint torques that balance g + J^T h_e; asserts the allocation is exact and feasible."""
    tau = model.restoring(eta, q)
    if ee_wrench is not None:
        tau = tau + model.jacobian(eta, q).T @ ee_wrench
    S = SPEC.thrusters.tcm
    u, *_ = np.linalg.lstsq(S, tau[:6], rcond=None)
    assert np.abs(S @ u - tau[:6]).max() < 1e-9, "thrusters cannot produce g_v (roll not balanced?)"
    assert np.all(u >= SPEC.thrusters.u_min) and np.all(u <= SPEC.thrusters.u_max)
    assert np.all(np.abs(tau[6:]) <= SPEC.arm.torque_limits)
    return np.concatenate([u, tau[6:]])


# --------------------------------------------------------------------------------- structure


def test_build_mjspec_names():
    m = build_mjspec(SPEC).compile()
    for kind, names in [
        ("body", ["vehicle", "valve", *[f"link{i + 1}" for i in range(N)]]),
        ("joint", ["valve", *[f"joint{i + 1}" for i in range(N)]]),
        ("site", ["ee", "cb0", *[f"cb{i + 1}" for i in range(N)]]),
        ("actuator", [*[f"thruster{k}" for k in range(5)], *[f"motor{i + 1}" for i in range(N)]]),
        ("camera", ["side", "overview", "wide"]),
    ]:
        for name in names:
            getattr(m, kind)(name)  # raises KeyError when missing
    assert np.allclose(m.opt.gravity, [0, 0, SPEC.fluid.g])
    assert build_mjspec(SPEC, scene=None).compile().nbody == 2 + N  # world, vehicle, links


def test_thruster_generalized_forces_equal_tcm(model):
    rng = np.random.default_rng(0)
    assert np.abs(model.tcm - SPEC.thrusters.tcm).max() < 1e-12
    for _ in range(5):
        model.set_state(*random_config(rng))
        assert np.abs(model.tcm - SPEC.thrusters.tcm).max() < 1e-12


def test_tcm_only_spec():
    """A spec giving only a TCM gets thrusters at the vehicle origin with gear = TCM column."""
    data = tomllib.loads((resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text())
    th = data["thrusters"]
    th["tcm"] = SPEC.thrusters.tcm.tolist()
    del th["positions"], th["directions"]
    spec = spec_from_dict(data)
    mm = MujocoModel(spec, scene=None)
    rng = np.random.default_rng(1)
    for _ in range(3):
        mm.set_state(*random_config(rng))
        assert np.abs(mm.tcm - SPEC.thrusters.tcm).max() < 1e-12


def test_mass_buoyancy_and_added_mass(model):
    m, v, arm, g, rho = model.model, SPEC.vehicle, SPEC.arm, SPEC.fluid.g, SPEC.fluid.rho
    vehicle = m.body("vehicle").id
    assert m.body_subtreemass[vehicle] == pytest.approx(v.mass + arm.link_mass.sum(), abs=1e-12)
    assert m.body_mass[vehicle] == pytest.approx(v.mass, abs=1e-12)
    assert np.allclose(m.body_mass[[m.body(f"link{i + 1}").id for i in range(N)]], arm.link_mass, atol=1e-12)
    weight = (v.mass + arm.link_mass.sum()) * g
    buoyancy = rho * (v.volume + arm.link_volume.sum()) * g
    rng = np.random.default_rng(2)
    for _ in range(3):
        eta, q = random_config(rng)
        eta[3:5] = 0.0
        g_vec = model.restoring(eta, q)
        # Level vehicle: the heave row of g (left-hand side) is B - W, with no surge or sway.
        assert g_vec[2] == pytest.approx(buoyancy - weight, abs=1e-9)
        assert np.abs(g_vec[:2]).max() < 1e-9
    assert np.allclose(m.dof_armature[:6], [*v.added_mass[:3], 0, 0, 0])


# -------------------------------------------------------------------------------- kinematics


def test_fk_nominal(model):
    p, R = model.fk(np.zeros(6), np.zeros(N))
    assert np.allclose(p, [1.2, 0.0, 0.74], atol=1e-12)
    assert np.allclose(R, reference_fk(np.zeros(6), np.zeros(N))[:3, :3], atol=1e-12)


def test_fk_random_against_geometry(model):
    assert np.all(SPEC.arm.ee_translation == 0)
    rng = np.random.default_rng(3)
    for _ in range(20):
        eta, q = random_config(rng)
        p, R = model.fk(eta, q)
        T = reference_fk(eta, q)
        assert np.allclose(p, T[:3, 3], atol=1e-12)
        assert np.allclose(R, T[:3, :3], atol=1e-12)
        # ee_translation is zero in the default spec: the EE is the last DH frame origin.
        assert np.allclose(p, link_points(SPEC, eta, q)[-1], atol=1e-12)


def test_fk_general_frames():
    """Nonzero DH theta offsets, a rotated mount and an EE offset (all zero in the default spec)."""
    data = tomllib.loads((resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text())
    arm = data["arm"]
    arm["dh"] = [
        [d, theta0 + off, a, alpha] for (d, theta0, a, alpha), off in zip(arm["dh"], [0.3, -0.2, 0.5, 0.1], strict=True)
    ]
    arm["mount_rpy"], arm["ee_translation"], arm["ee_rpy"] = [0.1, -0.2, 0.3], [0.01, 0.02, 0.05], [0.2, -1.0, 0.4]
    spec = spec_from_dict(data)
    mm = MujocoModel(spec, scene=None)
    rng = np.random.default_rng(11)
    for _ in range(5):
        eta, q = random_config(rng)
        p, R = mm.fk(eta, q)
        T = reference_fk(eta, q, spec)
        assert np.allclose(p, T[:3, 3], atol=1e-12) and np.allclose(R, T[:3, :3], atol=1e-12)


def test_state_roundtrip(model):
    rng = np.random.default_rng(4)
    eta, q = random_config(rng)
    zeta = rng.normal(size=6 + N)
    model.set_state(eta, q, zeta)
    eta2, q2, zeta2 = model.state()
    assert np.allclose(eta2, eta, atol=1e-12)
    assert np.allclose(q2, q, atol=1e-12)
    assert np.allclose(zeta2, zeta, atol=1e-12)


def test_jacobian_against_finite_differences(model):
    rng = np.random.default_rng(5)
    h = 1e-6
    for _ in range(10):
        eta, q = random_config(rng)
        J = model.jacobian(eta, q)
        assert J.shape == (6, 6 + N)
        for _ in range(3):
            zeta = rng.normal(size=6 + N)
            p_plus, R_plus = model.fk(*integrate(eta, q, zeta, h))
            p_minus, R_minus = model.fk(*integrate(eta, q, zeta, -h))
            v_fd = (p_plus - p_minus) / (2 * h)
            w_fd = Rotation.from_matrix(R_plus @ R_minus.T).as_rotvec() / (2 * h)
            assert np.allclose(J @ zeta, np.concatenate([v_fd, w_fd]), atol=1e-7)


# ---------------------------------------------------------------------------------- statics


def test_restoring_is_gradient_of_hydrostatic_potential(model):
    rng = np.random.default_rng(6)
    h = 1e-6
    for _ in range(10):
        eta, q = random_config(rng)
        g_vec = model.restoring(eta, q)
        for _ in range(3):
            zeta = rng.normal(size=6 + N)
            dU = hydrostatic_potential(*integrate(eta, q, zeta, h)) - hydrostatic_potential(
                *integrate(eta, q, zeta, -h)
            )
            assert g_vec @ zeta == pytest.approx(dU / (2 * h), abs=1e-5)


def test_static_hold(model):
    rng = np.random.default_rng(7)
    for _ in range(20):
        eta, q = hover_config(rng)
        ctrl = hold_ctrl(model, eta, q)
        model.set_state(eta, q)
        assert np.abs(model.accelerations(ctrl)).max() < 1e-6
        assert np.abs(model.generalized_forces(ctrl)).max() < 1e-6
        model.step(ctrl, n_steps=200)
        eta2, q2, zeta2 = model.state()
        assert np.abs(eta2 - eta).max() < 1e-6
        assert np.abs(q2 - q).max() < 1e-6
        assert np.abs(zeta2).max() < 1e-6


def test_ee_wrench_sign(model):
    """tau = g + J^T h_e holds the UVMS still when h_e is the wrench the EE exerts on the environment."""
    rng = np.random.default_rng(8)
    for _ in range(5):
        eta, q = hover_config(rng)
        R = rpy_to_matrix(eta[3:6])
        # Force in the vehicle's x-z plane and moment about its y axis: no roll moment to balance.
        h_e = np.concatenate([R @ [8.0, 0.0, -3.0], R @ [0.0, 1.5, 0.0]])
        ctrl = hold_ctrl(model, eta, q, h_e)
        model.set_state(eta, q)
        assert np.abs(model.accelerations(ctrl, ee_wrench=h_e)).max() < 1e-6
        assert np.abs(model.accelerations(ctrl, ee_wrench=-h_e)).max() > 1e-2  # the opposite sign does not hold
        model.step(ctrl, ee_wrench=h_e, n_steps=50)
        eta2, q2, _ = model.state()
        assert np.abs(eta2 - eta).max() < 1e-6 and np.abs(q2 - q).max() < 1e-6


def test_contact_filtering(model):
    """No robot self-contacts; hulls and the gripper end collide with the panel and the seabed."""

    def contact_pairs(eta, q) -> set[tuple[str, str]]:
        model.set_state(eta, q)
        m, d = model.model, model.data
        return {tuple(sorted((m.geom(c.geom1).name, m.geom(c.geom2).name))) for c in d.contact[: d.ncon]}

    assert contact_pairs([-3.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 1.3, 0.7, 0.0]) == set()  # arm folded at the hull
    assert ("hull_lower", "panel") in contact_pairs([-0.55, 0.0, 0.0, 0.0, 0.0, 0.0], np.zeros(N))
    pairs = contact_pairs([-3.0, 0.0, 1.6, 0.0, 0.0, 0.0], np.zeros(N))
    assert ("hull_lower", "seabed") in pairs and ("gripper_palm", "seabed") in pairs
    assert not any(name.startswith(("link1", "link2", "link3")) for pair in pairs for name in pair)


# --------------------------------------------------------------------------------- dynamics


def test_current_damping(model):
    """At rest in a current c the vehicle feels -(D_lin + D_quad |nu_r|) nu_r with nu_r = [-R^T c, 0]."""
    eta, q = hover_config(np.random.default_rng(9))
    ctrl = hold_ctrl(model, eta, q)
    model.set_state(eta, q)
    c = np.array([0.3, -0.2, 0.1])
    try:
        model.current = c
        f = model.generalized_forces(ctrl)
    finally:
        model.current = np.zeros(3)
    nu_r = np.concatenate([-rpy_to_matrix(eta[3:6]).T @ c, np.zeros(3)])
    v = SPEC.vehicle
    expected = -(v.linear_damping + v.quadratic_damping * np.abs(nu_r)) * nu_r
    assert np.allclose(f[:6], expected, atol=1e-9)
    assert np.abs(f[6:]).max() < 1e-9


def test_accelerations_match_integration():
    """zeta-dot from accelerations() matches a tiny MuJoCo step (checks the body-frame conversion).

    The vehicle rows need the -v2 x v1 term (up to 0.2 m/s^2 here), far above the tolerance. The arm
    rows differ by O(dt D / I) because MuJoCo's Euler step treats joint damping implicitly.
    """
    dt = 1e-7
    mm = MujocoModel(SPEC, scene=None, timestep=dt)
    mm.current = [0.2, 0.1, 0.0]
    rng = np.random.default_rng(10)
    for _ in range(3):
        eta, q = random_config(rng)
        zeta = np.concatenate([rng.normal(0, 0.5, 6), rng.normal(0, 0.3, N)])
        ctrl = np.concatenate([rng.uniform(-50, 50, 5), rng.uniform(-5, 5, N)])
        mm.set_state(eta, q, zeta)
        zdot = mm.accelerations(ctrl)
        mm.step(ctrl)
        _, _, zeta1 = mm.state()
        zdot_fd = (zeta1 - zeta) / dt
        assert np.allclose(zdot_fd[:6], zdot[:6], atol=1e-4)
        assert np.allclose(zdot_fd[6:], zdot[6:], rtol=1e-3, atol=1e-3)


# ----------------------------------------------------------------------------- input checks


def test_bad_input(model):
    with pytest.raises(ValueError, match="eta"):
        model.fk(np.zeros(5), np.zeros(N))
    with pytest.raises(ValueError, match="q"):
        model.jacobian(np.zeros(6), [0.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="ctrl"):
        model.accelerations(np.zeros(model.nu - 1))
    with pytest.raises(ValueError, match="ctrl"):
        model.step(np.zeros(model.nu + 1))
    with pytest.raises(ValueError, match="ee_wrench"):
        model.accelerations(np.zeros(model.nu), ee_wrench=np.zeros(3))
    with pytest.raises(ValueError, match="eta"):
        model.set_state([0, 0, 0, 0, 0, np.inf], np.zeros(N))
    with pytest.raises(ValueError, match="current"):
        model.current = [0.0, 1.0]
    with pytest.raises(ValueError, match="camera"):
        model.render(camera="nope")


# --------------------------------------------------------------------------------- rendering


def test_render_smoke(model, gl):
    """The image shows the vehicle where the camera geometry puts it, and follows it when it moves."""
    width, height = 320, 240
    here, there = [-1.3, 0.0, -0.74, 0.0, 0.0, 0.0], [-2.3, -0.8, -0.5, 0.0, 0.0, 0.7]
    model.set_state(here, np.zeros(N))
    img = model.render(width, height, camera="overview")
    assert img.shape == (height, width, 3) and img.dtype == np.uint8
    assert img.reshape(-1, 3).std(axis=0).max() > 5.0  # not a single flat colour
    u, v = hull_pixel(model.model, "overview", here, width, height)
    assert is_orange(img[v - 2 : v + 3, u - 2 : u + 3])  # the lower hull is there ...
    model.set_state(there, np.zeros(N))
    moved = model.render(width, height, camera="overview")
    assert not is_orange(moved[v - 2 : v + 3, u - 2 : u + 3])  # ... and gone when the vehicle moved away,
    u2, v2 = hull_pixel(model.model, "overview", there, width, height)
    assert abs(u2 - u) + abs(v2 - v) > 20 and is_orange(moved[v2 - 2 : v2 + 3, u2 - 2 : u2 + 3])  # to here
