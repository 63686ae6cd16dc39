"""Spec loading and validation: every kind of bad input names the offending key."""

import copy
import math
import sys

import numpy as np
import pytest

import uvms_gym
from uvms_gym.spec import SpecError, spec_from_dict

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from importlib import resources


@pytest.fixture()
def raw():
    text = (resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text()
    return tomllib.loads(text)


def test_default_spec_values(spec):
    assert spec.n_joints == 4 and spec.n_thrusters == 5
    # thesis eq. 4.5, dv = 0.559, dh = 0.259
    dv, dh = 0.559, 0.259
    S = np.array(
        [
            [-1, -1, 0, 0, 0],
            [0, 0, 0, 0, 1],
            [0, 0, -1, -1, 0],
            [0, 0, 0, 0, 0],
            [0, 0, dv, -dv, 0],
            [-dh, dh, 0, 0, 0],
        ]
    )
    np.testing.assert_allclose(spec.thrusters.tcm, S, atol=1e-15)
    # arm weighs 2.75 kg in water; vehicle is 26.8 N positively buoyant
    arm = spec.arm
    assert math.isclose(arm.link_mass.sum() - spec.fluid.rho * arm.link_volume.sum(), 2.75, abs_tol=2e-3)
    net = (spec.fluid.rho * spec.vehicle.volume - spec.vehicle.mass) * spec.fluid.g
    assert math.isclose(net, 26.8, abs_tol=0.01)
    assert "girona500_arm5e" in spec.summary()


def test_tcm_form_equals_geometry_form(raw):
    data = copy.deepcopy(raw)
    base = spec_from_dict(raw)
    th = data["thrusters"]
    del th["positions"], th["directions"]
    th["tcm"] = base.thrusters.tcm.tolist()
    alt = spec_from_dict(data)
    np.testing.assert_array_equal(alt.thrusters.tcm, base.thrusters.tcm)
    assert alt.thrusters.positions is None


def _mutate(raw, path, value):
    data = copy.deepcopy(raw)
    table = data
    for key in path[:-1]:
        table = table[key]
    if value is KeyError:
        del table[path[-1]]
    else:
        table[path[-1]] = value
    return data


@pytest.mark.parametrize(
    "path, value, match",
    [
        (("vehicle", "masss"), 1.0, "unknown key 'vehicle.masss'"),
        (("extra",), 1.0, "unknown key 'extra'"),
        (("vehicle", "mass"), KeyError, "missing required key 'vehicle.mass'"),
        (("fluid",), KeyError, "missing required section"),
        (("name",), KeyError, "missing required key 'name'"),
        (("vehicle", "cb"), [0.0, 0.0], r"vehicle.cb: expected length 3"),
        (("arm", "joint_lower"), [0.0, 0.0, 0.0], r"arm.joint_lower: expected length 4"),
        (("arm", "dh"), [[0.0, 0.0, 0.1]] * 4, r"arm.dh: expected length 4 along axis 1"),
        (("vehicle", "mass"), float("nan"), "vehicle.mass: non-finite"),
        (("arm", "link_mass"), [1.0, float("inf"), 1.0, 1.0], "arm.link_mass: non-finite"),
        (("vehicle", "mass"), "heavy", "vehicle.mass: expected numbers"),
        (("vehicle", "mass"), -1.0, "vehicle.mass: must be positive"),
        (("thrusters", "u_min"), [200.0] * 5, "thrusters.u_min: must be below"),
        (("thrusters", "u_max"), [1.0] * 4, "thrusters.u_max: expected length 5"),
        (("thrusters", "directions"), KeyError, "thrusters.directions"),
        (("arm", "joint_upper"), [-1.0, 2.0, 2.0, 2.0], "arm.joint_lower: must be below"),
        (("vehicle", "added_mass"), [49.0, -10.0, 49.0, 0.0, 0.0, 0.0], "vehicle.added_mass: must be non-negative"),
        (("arm", "cg_fraction"), [0.5, 0.5, 1.5, 0.5], "arm.cg_fraction"),
    ],
)
def test_bad_spec_names_the_key(raw, path, value, match):
    with pytest.raises(SpecError, match=match):
        spec_from_dict(_mutate(raw, path, value))


def test_bad_files(tmp_path):
    with pytest.raises(SpecError, match="no shipped spec named"):
        uvms_gym.load_spec("no_such_vehicle")
    with pytest.raises(SpecError, match="cannot read spec file"):
        uvms_gym.load_spec(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(SpecError, match="not valid TOML"):
        uvms_gym.load_spec(bad)


def test_user_file_roundtrip(tmp_path):
    text = (resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text()
    path = tmp_path / "my_uvms.toml"
    path.write_text(text.replace("torque_limits = [30.0, 70.0, 40.0, 10.0]", "torque_limits = [1.0, 2.0, 3.0, 4.0]"))
    spec = uvms_gym.load_spec(path)
    np.testing.assert_array_equal(spec.arm.torque_limits, [1, 2, 3, 4])
    assert spec.source == str(path)
