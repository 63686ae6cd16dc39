"""URDF arms: parsing, the three models on a URDF arm, Pinocchio's own parse, and the shipped Alpha 5 DH vs its URDF."""

import copy
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import uvms_gym
from tests.conftest import random_configurations
from uvms_gym import urdf_arm
from uvms_gym.geometry import link_points
from uvms_gym.models.casadi_model import CasadiModel
from uvms_gym.models.mujoco_model import MujocoModel
from uvms_gym.models.pinocchio_model import PinocchioModel
from uvms_gym.spec import SpecError, spec_from_dict

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DATA = Path(__file__).parent / "data"
TOY_VOLUMES = {
    "base_link": 2e-4,
    "plate": 5e-5,
    "l1": 3e-4,
    "l2": 8e-4,
    "l3": 4e-4,
    "camera": 1e-4,
    "l4": 2e-4,
    "l5": 1e-4,
    "tool": 4e-5,
}


def _shipped(name: str) -> dict:
    return tomllib.loads((resources.files("uvms_gym") / "data" / f"{name}.toml").read_text())


def _urdf_arm(data: dict, urdf: str, base: str, tip: str, volumes: dict, **extra) -> dict:
    arm = data["arm"]
    data["arm"] = {
        "urdf": urdf,
        "base_link": base,
        "tip_link": tip,
        "mount_translation": arm["mount_translation"],
        "mount_rpy": arm["mount_rpy"],
        "ee_translation": [0.0, 0.0, 0.0],
        "ee_rpy": [0.0, -np.pi / 2, 0.0],
        "link_volume": dict(volumes),
        **extra,
    }
    return data


@pytest.fixture(scope="module")
def toy_raw() -> dict:
    return _urdf_arm(
        _shipped("girona500_arm5e"), "toy5_arm.urdf", "base_link", "tool", TOY_VOLUMES, joint_damping=[1.0] * 5
    )


@pytest.fixture(scope="module")
def toy(toy_raw):
    return spec_from_dict(toy_raw, source="toy", base_dir=DATA)


@pytest.fixture(scope="module")
def toy_models(toy):
    return CasadiModel(toy), PinocchioModel(toy), MujocoModel(toy, scene=None)


def test_toy_urdf_is_parsed_as_documented(toy):
    ch = toy.arm.chain
    assert toy.n_joints == 5 and ch.joint_names == ("j1", "j2", "j3", "j4", "j5")  # the jaws' joints are not the arm's
    np.testing.assert_allclose(ch.axis[2], [0.0, 0.6, 0.8])
    np.testing.assert_array_equal(toy.arm.torque_limits, [12, 20, 15, 6, 4])  # URDF efforts
    np.testing.assert_array_equal(toy.arm.joint_lower[4], -np.pi)  # continuous
    # fixed links lumped: base + plate -> base body, l3 + camera, l5 + tool + the two 20 g jaws below the tip
    assert ch.base_mass == pytest.approx(0.5) and ch.base_volume == pytest.approx(2.5e-4)
    np.testing.assert_allclose(toy.arm.link_mass, [0.5, 1.2, 0.75, 0.3, 0.32])
    np.testing.assert_allclose(toy.arm.link_volume, [3e-4, 8e-4, 5e-4, 2e-4, 1.4e-4])  # the jaws have none


def test_three_models_agree_on_a_urdf_arm(toy, toy_models):
    cm, pm, mm = toy_models
    for eta, q in random_configurations(toy, 50, seed=21):
        p_ref, R_ref = pm.fk(eta, q)
        J_ref, g_ref = pm.jacobian(eta, q), pm.restoring(eta, q)
        np.testing.assert_allclose(link_points(toy, eta, q)[-1], pm.frame_positions(eta, q, ["frame5"])[0], atol=1e-9)
        st = pm.statics(eta, q)
        np.testing.assert_allclose(st["g"], g_ref, atol=1e-9)
        for m in (cm, mm):
            p, R = m.fk(eta, q)
            np.testing.assert_allclose(p, p_ref, atol=1e-9)
            np.testing.assert_allclose(R, R_ref, atol=1e-9)
            np.testing.assert_allclose(m.jacobian(eta, q), J_ref, atol=1e-9)
            np.testing.assert_allclose(m.restoring(eta, q), g_ref, atol=1e-9)
        _, links = cm.points_fun(eta, q)
        np.testing.assert_allclose(np.asarray(links), link_points(toy, eta, q), atol=1e-9)


def test_restoring_carries_the_base_and_fixed_link_masses(toy, toy_models):
    # upright, heave row = -(net weight of everything), base body and lumped fixed links included
    ch, f = toy.arm.chain, toy.fluid
    mass = toy.vehicle.mass + toy.arm.link_mass.sum() + ch.base_mass
    volume = toy.vehicle.volume + toy.arm.link_volume.sum() + ch.base_volume
    assert toy.arm.link_mass.sum() + ch.base_mass == pytest.approx(
        0.4 + 0.1 + 0.5 + 1.2 + 0.6 + 0.15 + 0.3 + 0.2 + 0.08 + 0.02 + 0.02
    )
    for m in toy_models:
        g = m.restoring(np.zeros(6), np.array([0.3, -0.2, 0.5, 1.0, -0.7]))
        assert g[2] == pytest.approx(-(mass - f.rho * volume) * f.g, abs=1e-9)


def test_kinematics_match_pinocchios_own_urdf_parse(toy):
    text = (DATA / "toy5_arm.urdf").read_text()
    ref = pin.buildModelFromXML(text)  # fixed base at base_link; no meshes are loaded
    rdata = ref.createData()
    ours = PinocchioModel(toy)
    T_V0 = np.eye(4)
    T_V0[:3, :3] = pin.rpy.rpyToMatrix(toy.arm.mount_rpy)
    T_V0[:3, 3] = toy.arm.mount_translation
    rng = np.random.default_rng(5)
    for _ in range(30):
        q = rng.uniform(toy.arm.joint_lower, toy.arm.joint_upper)
        qref = pin.neutral(ref)
        for i, name in enumerate(toy.arm.chain.joint_names):
            jid = ref.getJointId(name)
            if ref.nqs[jid] == 2:  # a continuous joint: (cos q, sin q)
                qref[ref.idx_qs[jid] : ref.idx_qs[jid] + 2] = np.cos(q[i]), np.sin(q[i])
            else:
                qref[ref.idx_qs[jid]] = q[i]
        pin.framesForwardKinematics(ref, rdata, qref)
        ours._update(np.zeros(6), q)
        for k, link in enumerate(("l1", "l2", "l3", "l4", "l5")):
            T_ref = T_V0 @ rdata.oMf[ref.getFrameId(link)].homogeneous
            T_ours = ours.data.oMi[ours.model.getJointId(f"joint{k + 1}")].homogeneous
            np.testing.assert_allclose(T_ours, T_ref, atol=1e-12)
        T_tip = T_V0 @ rdata.oMf[ref.getFrameId("tool")].homogeneous
        np.testing.assert_allclose(ours.data.oMf[ours.model.getFrameId("frame5")].homogeneous, T_tip, atol=1e-12)
        # and the joint axes: Pinocchio's Jacobian of the tool origin (arm columns), both in {V} = {I}
        J_ref = pin.computeFrameJacobian(ref, rdata, qref, ref.getFrameId("tool"), pin.LOCAL_WORLD_ALIGNED)
        cols = [ref.idx_vs[ref.getJointId(n)] for n in toy.arm.chain.joint_names]
        J_ours = pin.computeFrameJacobian(
            ours.model,
            ours.data,
            ours.configuration(np.zeros(6), q),
            ours.model.getFrameId("frame5"),
            pin.LOCAL_WORLD_ALIGNED,
        )[:, 6:]
        R = T_V0[:3, :3]
        np.testing.assert_allclose(J_ours[:3], R @ J_ref[:3, cols], atol=1e-12)
        np.testing.assert_allclose(J_ours[3:], R @ J_ref[3:, cols], atol=1e-12)


def test_shipped_alpha5_dh_matches_its_urdf(tmp_path):
    # the shipped spec's DH arm (link_com, link_inertia, base body) is the Alpha 5 URDF, re-parametrised;
    # it leaves out the 0.1 g push rod below the tip (a prismatic jaw drive), so the check does too
    import uvms_gym

    text = (DATA / "alpha5_check.urdf").read_text()
    start, end = text.index('  <link name="push_rod">'), text.index('  <joint name="base_link_joint"')
    jaw = text.index('  <joint name="axis_a"')
    (tmp_path / "alpha5_check.urdf").write_text(text[:start] + text[end:jaw] + "</robot>\n")

    dh = uvms_gym.load_spec("bluerov2_heavy_alpha5")
    r2 = np.pi * 0.02**2
    vols = {
        "m3_inline_link": r2 * 0.150,
        "base_link": r2 * 0.150 * 0.0001 / 0.341,
        "m2_1_1_link": r2 * 0.033,
        "m2_joint_link": r2 * 0.225,
        "m2_1_2_link": r2 * 0.033,
        "m1_link": r2 * 0.1,
        "ee_base_link": r2 * 0.1 * 0.0001 / 0.2,
    }
    raw = _urdf_arm(
        _shipped("bluerov2_heavy_alpha5"),
        "alpha5_check.urdf",
        "base_link",
        "ee_base_link",
        vols,
        joint_damping=[0.5, 0.5, 0.5, 0.2],
    )
    urdf = spec_from_dict(raw, base_dir=tmp_path)
    np.testing.assert_allclose(urdf.arm.joint_lower, dh.arm.joint_lower)
    np.testing.assert_allclose(urdf.arm.joint_upper, dh.arm.joint_upper)
    np.testing.assert_allclose(urdf.arm.torque_limits, dh.arm.torque_limits)
    np.testing.assert_allclose(urdf.arm.link_volume, dh.arm.link_volume, rtol=1e-12)
    a, b = PinocchioModel(dh), PinocchioModel(urdf)
    for eta, q in random_configurations(dh, 40, seed=3):
        pa, Ra = a.fk(eta, q)
        pb, Rb = b.fk(eta, q)
        np.testing.assert_allclose(pa, pb, atol=1e-12)
        np.testing.assert_allclose(Ra, Rb, atol=1e-12)
        np.testing.assert_allclose(a.jacobian(eta, q), b.jacobian(eta, q), atol=1e-12)
        np.testing.assert_allclose(a.restoring(eta, q), b.restoring(eta, q), atol=1e-9)
        # the inertias too: the joint-space mass matrices agree
        Ma = pin.crba(a.model, a.data, a.configuration(eta, q))
        Mb = pin.crba(b.model, b.data, b.configuration(eta, q))
        np.testing.assert_allclose(np.triu(Ma), np.triu(Mb), atol=1e-12)


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda a: a["link_volume"].update(no_link=1e-6), "arm.link_volume.no_link: no such link in the arm"),
        (lambda a: a["link_volume"].update(jaw_left=-1e-6), "arm.link_volume.jaw_left: must be non-negative"),
        (lambda a: a.update(tip_link="nowhere"), "tip_link: no link named 'nowhere'"),
        (lambda a: a.update(tip_link="jaw_left"), "joint 'jaw_slide': a prismatic joint between"),
        (lambda a: a.update(base_link="l3", tip_link="l1"), "tip_link: link 'l1' is not below base_link 'l3'"),
        (lambda a: a.update(urdf="missing.urdf"), "arm.urdf: cannot read"),
        (lambda a: a.update(dh=[[0, 0, 0, 0]]), "unknown key 'arm.dh' for a URDF arm"),
        (lambda a: a.pop("joint_damping"), "missing required key 'arm.joint_damping'"),
        (lambda a: a.update(joint_damping=[1.0] * 4), "arm.joint_damping: expected length 5"),
        (lambda a: a.update(base_link=3), "arm.base_link: expected a non-empty string"),
    ],
)
def test_bad_urdf_arm_names_the_element(toy_raw, edit, match):
    raw = copy.deepcopy(toy_raw)
    edit(raw["arm"])
    with pytest.raises(SpecError, match=match):
        spec_from_dict(raw, base_dir=DATA)


def test_every_link_without_a_volume_displaces_nothing_and_is_named_in_one_notice(toy_raw, capsys, monkeypatch):
    monkeypatch.setattr(urdf_arm, "_NOTICED", set())
    raw = copy.deepcopy(toy_raw)
    raw["arm"]["link_volume"] = {"l2": 8e-4}  # 8 of the 9 links with mass (and the two jaws) left out
    spec = spec_from_dict(raw, base_dir=DATA)
    np.testing.assert_array_equal(spec.arm.link_volume, [0.0, 8e-4, 0.0, 0.0, 0.0])
    assert spec.arm.chain.base_volume == 0.0
    lines = [line for line in capsys.readouterr().err.splitlines() if "no volume" in line]
    assert len(lines) == 1 and lines[0].startswith("uvms-gym: arm.link_volume (toy5_arm.urdf): no volume for")
    for name in (TOY_VOLUMES.keys() - {"l2"}) | {"jaw_left", "jaw_right"}:
        assert f"'{name}' (" in lines[0], name
    assert "'l2'" not in lines[0]
    # the table may be left out: every link then displaces nothing
    del raw["arm"]["link_volume"]
    assert spec_from_dict(raw, base_dir=DATA).arm.link_volume.sum() == 0.0
    spec_from_dict(raw, base_dir=DATA)  # loaded again: nothing new to say
    assert capsys.readouterr().err.count("\n") == 1


def test_malformed_urdf_names_the_element(toy_raw, tmp_path):
    text = (DATA / "toy5_arm.urdf").read_text()
    for bad, match in (
        (text.replace('<axis xyz="0 0.6 0.8"/>', '<axis xyz="0 0 0"/>'), "joint 'j3'.axis.xyz: zero-length"),
        (text.replace('xyz="0.25 0 0"', 'xyz="0.25 zero 0"'), "joint 'j3'.origin.xyz: expected 3 numbers"),
        (text.replace('<mass value="1.2"/>', '<mass value="-1"/>'), "link 'l2'.inertial.mass: must be non-negative"),
        (text[:200], "not valid XML"),
    ):
        (tmp_path / "bad.urdf").write_text(bad)
        raw = copy.deepcopy(toy_raw)
        raw["arm"]["urdf"] = str(tmp_path / "bad.urdf")
        with pytest.raises(SpecError, match=match):
            spec_from_dict(raw)


# --- no laxer than urdfdom, and inertias a rigid body can have ---
L2_INERTIA = '<inertia ixx="2e-4" ixy="0" ixz="0" iyy="4e-3" iyz="0" izz="4e-3"/>'
DUPLICATE_L2 = (
    '<link name="l2"><inertial><mass value="99"/>'
    '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>\n  <link name="camera">'
)


def _with_urdf(toy_raw, tmp_path, text):
    (tmp_path / "edited.urdf").write_text(text)
    raw = copy.deepcopy(toy_raw)
    raw["arm"]["urdf"] = str(tmp_path / "edited.urdf")
    return raw


@pytest.mark.parametrize(
    "old, new, match",
    [
        # the last duplicate used to win (l2 read 99 kg), and 1_2 was read as 12
        ('<link name="camera">', DUPLICATE_L2, r"^arm.urdf: link 'l2': two <link>s named 'l2'"),
        ('<joint name="camera_joint"', '<joint name="j2"', r"^arm.urdf: joint 'j2': two <joint>s named 'j2'"),
        ('xyz="0.25 0 0"', 'xyz="0.25 1_2 0"', r"^arm.urdf: joint 'j3'.origin.xyz: .*'1_2' is not a decimal number"),
        ('<mass value="1.2"/>', '<mass value="1_2"/>', r"link 'l2'.inertial.mass.value: .*'1_2' is not a decimal"),
        ('effort="15"', 'effort="1_5"', r"joint 'j3'.limit.effort: .*'1_5' is not a decimal number"),
        ('xyz="0.25 0 0"', 'xyz="0.25 nan 0"', r"joint 'j3'.origin.xyz: .*'nan' is not a decimal number"),
        ('xyz="0.25 0 0"', 'xyz="0.25 infinity 0"', r"joint 'j3'.origin.xyz: .*'infinity' is not a decimal"),
        ('izz="4e-3"/>', 'izz="0x1p-8"/>', r"link 'l2'.inertial.inertia.izz: .*'0x1p-8' is not a decimal"),
        # the spec's magnitude bound (1e6) holds for URDF numbers too
        ('<mass value="1.2"/>', '<mass value="1e300"/>', r"link 'l2'.inertial.mass.value: magnitude above 1e\+06"),
        ('<mass value="1.2"/>', '<mass value="1e8"/>', r"link 'l2'.inertial.mass.value: magnitude above 1e\+06"),
        ('xyz="0.25 0 0"', 'xyz="1e300 0 0"', r"joint 'j3'.origin.xyz: magnitude above 1e\+06"),
        ('xyz="0.25 0 0"', 'xyz="0.25 1e8 0"', r"joint 'j3'.origin.xyz: magnitude above 1e\+06"),
        ('izz="4e-3"/>', 'izz="1e8"/>', r"link 'l2'.inertial.inertia.izz: magnitude above 1e\+06"),
        ('effort="15"', 'effort="1e8"', r"joint 'j3'.limit.effort: magnitude above 1e\+06"),
        # inertias no rigid body has, and a moving body too light or too thin to simulate
        (L2_INERTIA, L2_INERTIA.replace('ixx="2e-4"', 'ixx="2e-2"'), r"link 'l2'.inertial.inertia: .* triangle"),
        (
            L2_INERTIA,
            '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>',
            r"^arm.urdf: link 'l2' \(moved by joint 'j2'\): inertia: (nearly )?singular",
        ),
        (
            L2_INERTIA,
            '<inertia ixx="4e-3" ixy="0" ixz="0" iyy="4e-3" iyz="0" izz="0"/>',
            r"^arm.urdf: link 'l2' \(moved by joint 'j2'\): inertia: (nearly )?singular",
        ),
        (
            '<mass value="1.2"/>',
            '<mass value="1e-300"/>',
            r"^arm.urdf: link 'l2' \(moved by joint 'j2'\): mass 1e-300 kg is below .* vehicle.mass",
        ),
    ],
)
def test_a_urdf_urdfdom_or_physics_would_refuse_is_refused_at_load(toy_raw, tmp_path, old, new, match):
    text = (DATA / "toy5_arm.urdf").read_text()
    assert text.count(old) >= 1
    raw = _with_urdf(toy_raw, tmp_path, text.replace(old, new, 1))
    with pytest.raises(SpecError, match=match) as info:
        spec_from_dict(raw)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "old, new",
    [
        ('xyz="0.25 0 0"', 'xyz="+0.25 .0 0."'),  # what urdfdom's istream >> double reads
        ('xyz="0.25 0 0"', 'xyz="  2.5E-1   0   -0 "'),
        ('<mass value="1.2"/>', '<mass value="12e-1"/>'),
        ('xyz="0.25 0 0"', 'xyz="1e6 0 0"'),  # the bound itself
        # a point-mass link (zero inertia) fixed to a moving one: the lumped body still has inertia
        (
            '<inertia ixx="2e-5" ixy="0" ixz="0" iyy="2e-5" iyz="0" izz="2e-5"/>',
            '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>',
        ),
        # a thin rod: principal moments on the triangle inequality's boundary
        (L2_INERTIA, '<inertia ixx="2e-4" ixy="0" ixz="0" iyy="4e-3" iyz="0" izz="4.2e-3"/>'),
        # a 1 mg sensor link fixed to a moving link (dummy links with tiny masses are common)
        ('<mass value="0.15"/>', '<mass value="1e-6"/>'),
    ],
)
def test_numbers_urdfdom_reads_are_still_read(toy_raw, tmp_path, old, new):
    text = (DATA / "toy5_arm.urdf").read_text()
    assert text.count(old) == 1
    spec = spec_from_dict(_with_urdf(toy_raw, tmp_path, text.replace(old, new)))
    assert spec.n_joints == 5


def test_duplicate_names_beyond_the_chain_are_refused_too(toy_raw, tmp_path):
    # urdfdom refuses the file, not only the chain: the jaw link is off the chain base_link -> tool
    text = (DATA / "toy5_arm.urdf").read_text()
    dup = text.replace('<link name="jaw_right">', '<link name="jaw_left"/>\n  <link name="jaw_right">')
    with pytest.raises(SpecError, match="link 'jaw_left': two <link>s named 'jaw_left'"):
        spec_from_dict(_with_urdf(toy_raw, tmp_path, dup))


def test_the_example_urdf_arm_loads_and_has_the_arm5e_kinematics(girona):
    """The README's URDF example (uvms_gym/data/examples): its joint geometry is the ARM 5E's DH table."""
    example = resources.files("uvms_gym") / "data" / "examples" / "girona500_example_arm4.toml"
    spec = uvms_gym.load_spec(str(example))
    assert spec.arm.chain.joint_names == ("slew", "elevation", "elbow", "wrist_roll")
    assert spec.arm.chain.base_mass == 0.5  # base_link, welded to the vehicle
    np.testing.assert_allclose(spec.arm.link_mass, [1.0, 4.0, 1.5, 1.3])  # the fixed tool lumped into the wrist
    a, b = PinocchioModel(spec), PinocchioModel(girona)
    for eta, q in random_configurations(girona, 5, seed=3):
        for x, y in zip(a.fk(eta, q), b.fk(eta, q), strict=True):
            np.testing.assert_allclose(x, y, atol=1e-12)


# --- links off the base-to-tip path: a gripper's fingers, sensors, links below the tip ---
GRIP6_VOLUMES = {
    "base_link": 2.5e-4,
    "base_cover": 1e-4,
    "slew_link": 5e-4,
    "upper_arm": 2e-3,
    "forearm": 7.5e-4,
    "camera": 1.25e-4,
    "wrist": 3e-4,
    "wrist_pitch_link": 2e-4,
    "link6": 1.5e-4,
    "gripper_base": 2e-4,
    "finger_left": 1.5e-4,
    "finger_left_tip": 5e-5,
    "finger_right": 1.5e-4,
    "tcp_marker": 2.5e-5,
}
# grip6_arm_lumped.urdf merges by hand: base_cover -> base_link, camera -> forearm, the three finger
# links -> gripper_base, tcp_marker -> tcp (every link at 2000 kg/m^3, so the merged CB is the merged CoM)
GRIP6_LUMPED_VOLUMES = {
    "base_link": 2.5e-4 + 1e-4,
    "slew_link": 5e-4,
    "upper_arm": 2e-3,
    "forearm": 7.5e-4 + 1.25e-4,
    "wrist": 3e-4,
    "wrist_pitch_link": 2e-4,
    "link6": 1.5e-4,
    "gripper_base": 2e-4 + 1.5e-4 + 5e-5 + 1.5e-4,
    "tcp": 2.5e-5,
}


def _grip6(urdf: str, volumes: dict):
    raw = _urdf_arm(_shipped("girona500_arm5e"), urdf, "base_link", "tcp", volumes, joint_damping=[1.0] * 6)
    raw["arm"]["ee_translation"] = [0.02, 0.0, 0.12]
    return spec_from_dict(raw, base_dir=DATA)


def test_side_branches_are_lumped_as_by_hand(capsys, monkeypatch):
    monkeypatch.setattr(urdf_arm, "_NOTICED", set())
    ours, hand = _grip6("grip6_arm.urdf", GRIP6_VOLUMES), _grip6("grip6_arm_lumped.urdf", GRIP6_LUMPED_VOLUMES)
    err = capsys.readouterr().err.splitlines()
    assert err == [
        "uvms-gym: arm.urdf (grip6_arm.urdf): lumped the links off the base-to-tip path, joints at zero:"
        " 'base_cover' into 'base_link'; 'camera' into 'forearm'; 'finger_left', 'finger_left_tip', 'finger_right'"
        " into 'gripper_base'; 'tcp_marker' into 'tcp'"
    ]
    a, b = ours.arm.chain, hand.arm.chain
    assert a.joint_names == b.joint_names and ours.n_joints == 6
    np.testing.assert_allclose(ours.arm.link_mass, hand.arm.link_mass, rtol=0, atol=1e-12)
    assert ours.arm.link_mass[-1] == pytest.approx(0.3 + 0.4 + 0.3 + 0.1 + 0.3 + 0.05)  # the gripper is there
    np.testing.assert_allclose(a.com, b.com, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.inertia, b.inertia, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ours.arm.link_volume, hand.arm.link_volume, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.cob, b.cob, rtol=0, atol=1e-12)
    for key in ("base_mass", "base_com", "base_inertia", "base_volume", "base_cob"):
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), rtol=0, atol=1e-12, err_msg=key)
    # the frames are the path's alone: the tip and the EE do not move
    np.testing.assert_array_equal(a.after, b.after)
    np.testing.assert_array_equal(a.origin0, b.origin0)
    pa, pb = PinocchioModel(ours), PinocchioModel(hand)
    for eta, q in random_configurations(ours, 10, seed=4):
        for x, y in zip(pa.fk(eta, q), pb.fk(eta, q), strict=True):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_allclose(pa.restoring(eta, q), pb.restoring(eta, q), atol=1e-12)


def test_a_side_branch_joint_of_unknown_type_or_child_is_refused(tmp_path):
    text = (DATA / "grip6_arm.urdf").read_text()
    for old, new, match in (
        ('name="finger_left_tip_joint" type="revolute"', 'name="finger_left_tip_joint" type="ball"', "unknown type"),
        ('<child link="camera"/>', '<child link="no_camera"/>', "its child 'no_camera' is not a <link>"),
    ):
        (tmp_path / "grip6_arm.urdf").write_text(text.replace(old, new))
        raw = _urdf_arm(_shipped("girona500_arm5e"), "grip6_arm.urdf", "base_link", "tcp", GRIP6_VOLUMES)
        raw["arm"]["joint_damping"] = [1.0] * 6
        with pytest.raises(SpecError, match=match):
            spec_from_dict(raw, base_dir=tmp_path)
