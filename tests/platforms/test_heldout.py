"""The held-out work-class ROV (tests only) and the shipped rexrov2_oberon7: they load whole, and the
CasADi, Pinocchio and MuJoCo models agree on them, tool offset included."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

import uvms_gym
from tests.models.test_agreement import _three_models_agree as three_models_agree
from tests.platforms import held_out_distribution, held_out_scene, held_out_spec
from uvms_gym.models.casadi_model import CasadiModel
from uvms_gym.models.mujoco_model import MujocoModel
from uvms_gym.models.pinocchio_model import numeric_model
from uvms_gym.scene import get_scene
from uvms_gym.tasks import get_distribution


@pytest.fixture(scope="module")
def held_out():
    return uvms_gym.load_spec(held_out_spec())


def _urdf_masses(path) -> dict[str, float]:
    root = ET.parse(path).getroot()
    return {link.get("name"): float(link.find("inertial/mass").get("value")) for link in root.iter("link")}


def test_held_out_platform_loads_whole(held_out):
    spec = held_out
    assert spec.n_joints == 6 and spec.n_thrusters == 7
    assert np.linalg.matrix_rank(spec.thrusters.tcm) == 6
    assert np.linalg.norm(spec.arm.ee_translation) > 0
    assert not spec.vehicle.is_diagonal("added_mass_matrix") and not spec.vehicle.is_diagonal("inertia_tensor")
    # no arm mass vanishes: the gripper's jaws, pad and camera (off the base-to-tip path) are in the
    # tip body, so the bodies carry every kilogram of the URDF
    masses = _urdf_masses(held_out_spec().parent / "heldout_wcrov_arm.urdf")
    assert spec.arm.link_mass.sum() + spec.arm.chain.base_mass == pytest.approx(sum(masses.values()), abs=1e-9)
    side = ("jaw_upper", "jaw_upper_pad", "jaw_lower", "wrist_camera")
    assert spec.arm.link_mass[-1] == pytest.approx(masses["gripper_base"] + sum(masses[k] for k in side), abs=1e-9)
    assert get_scene(held_out_scene()).name == "heldout_wcrov"
    assert get_distribution(held_out_distribution()).bounds.shape == (6, 2)


@pytest.mark.parametrize("which", ["held_out", "rexrov2_oberon7"])
def test_three_models_agree_with_a_tool_offset(which, held_out):
    spec = held_out if which == "held_out" else uvms_gym.load_spec("rexrov2_oberon7")
    assert np.linalg.norm(spec.arm.ee_translation) > 0  # what the agreement's EE check must handle
    three_models_agree(spec, (CasadiModel(spec), numeric_model(spec), MujocoModel(spec, scene=None)))


def test_rexrov2_thrusters_are_the_published_allocation():
    # rexrov2_control/config/TAM.yaml of github.com/uuvsimulator/rexrov2 (commit 1546681), in base_link
    # (x forward, y left, z up): the spec's flu thruster poses, turned into {V}, give it back
    tam_flu = np.array(
        [
            [0.0, 0.2588192276583895, 0.0, 0.0, 0.9063078136609996, 0.9063078136609996],
            [0.9999999999999744, 0.0, 0.3826835895134471, 0.3826835895134471, 0.4226182046445928, -0.4226182046445928],
            [0.0, 0.9659257773733522, 0.9238794674182862, -0.9238794674182862, 0.0, 0.0],
            [-0.2373, 0.0, -0.6957355424885819, -0.6957355424885819, -0.10159741639656011, 0.10159741639656011],
            [0.0, 0.946145736358475, -0.7995252448269914, 0.7995253373805782, 0.2178763984041043, 0.2178763984041043],
            [0.4878, 0.0, 0.3311744245549398, 0.33117433217493447, -0.7638899192332406, 0.7638899192332406],
        ]
    )
    spec = uvms_gym.load_spec("rexrov2_oberon7")
    T6 = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])
    np.testing.assert_allclose(spec.thrusters.tcm, T6 @ tam_flu, atol=1e-6)  # TAM.yaml's own rounding: 2e-7
