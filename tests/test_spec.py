"""Spec loading and validation: every kind of bad input names the offending key."""

import copy
import math
import sys

import numpy as np
import pytest

import uvms_gym
from uvms_gym.spec import SpecError, load_spec, spec_from_dict, spec_hash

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


# --- inertias no rigid body has, and vanishing masses, refused at load (no MuJoCo) ---
# spec_hash of the shipped specs before the checks were added (commit 0407d3c): they must not move
GIRONA_HASH = "1713ab7760b3957d0a13bd84e80240c35aee3da0651c10648b566a4648936f5b"
BLUEROV_HASH = "fb197c6566a9c63402984f6040eeeb41b57265684ef5f9d7f0df120aaba8f654"


@pytest.fixture()
def bluerov_raw():
    return tomllib.loads((resources.files("uvms_gym") / "data" / "bluerov2_heavy_alpha5.toml").read_text())


def _set(section, key, value, index=None):
    def edit(data):
        if index is None:
            data[section][key] = value
        else:
            data[section][key][index] = value

    return edit


@pytest.mark.parametrize(
    "edit, match",
    [
        (_set("arm", "link_inertia", [0.0] * 6, 0), r"^arm.link_inertia\[0\]: singular"),
        (_set("arm", "link_inertia", [3e-5, 3e-5, 0.0, 0.0, 0.0, 0.0], 2), r"^arm.link_inertia\[2\]: singular"),
        (
            _set("arm", "link_inertia", [1e-30, 1e-30, 1e-30, 0.0, 0.0, 0.0], 3),
            r"^arm.link_inertia\[3\]: nearly singular",
        ),
        (
            _set("arm", "link_inertia", [1e-5, 1e-5, 5e-5, 0.0, 0.0, 0.0], 1),
            r"^arm.link_inertia\[1\]: principal moments \[1e-05, 1e-05, 5e-05\] break the triangle inequality",
        ),
        (  # diagonal 1, 2, 2 (e-5) looks fine, but the principal moments are 1, 1, 3: A + B < C
            _set("arm", "link_inertia", [1e-5, 2e-5, 2e-5, 0.0, 0.0, 1e-5], 1),
            r"^arm.link_inertia\[1\]: .* triangle inequality",
        ),
        (
            _set("arm", "link_inertia", [1e-4, 1e-4, 1e-4, 2e-4, 0.0, 0.0], 0),
            r"^arm.link_inertia\[0\]: not positive semi",
        ),
        (
            _set("arm", "link_mass", 1e-300, 0),
            r"^arm.link_mass\[0\]: mass 1e-300 kg is below 1.15e-08 kg \(1e-09 x vehicle.mass\)",
        ),
        (_set("arm", "base_mass", 1e-300), r"^arm.base_mass: mass 1e-300 kg is below"),
        (_set("arm", "base_inertia", [1e-5, 1e-5, 5e-5, 0.0, 0.0, 0.0]), r"^arm.base_inertia: .* triangle inequality"),
        (_set("vehicle", "inertia", [0.1, 0.1, 0.3]), r"^vehicle.inertia: principal moments \[0.1, 0.1, 0.3\] break"),
    ],
)
def test_an_inertia_no_body_has_or_a_vanishing_mass_is_refused_at_load(bluerov_raw, edit, match):
    edit(bluerov_raw)
    with pytest.raises(SpecError, match=match) as info:
        spec_from_dict(bluerov_raw)
    assert "\n" not in str(info.value)


def test_a_vanishing_link_radius_is_refused_when_it_sets_the_inertia(raw):
    # the Girona500's links have no link_inertia: they are solid cylinders of link_radius
    raw["arm"]["link_radius"][2] = 1e-300
    with pytest.raises(SpecError, match=r"^arm.link_radius\[2\]: .* solid-cylinder inertia nearly singular"):
        spec_from_dict(raw)


def test_the_floors_are_relative_to_the_vehicle_and_far_below_real_arms(raw, bluerov_raw):
    # 1 g links with 1e-9 kg m^2 on the 148.5 kg Girona500, and a 1 mm link radius, load
    data = copy.deepcopy(raw)
    data["arm"]["link_mass"] = [1e-3] * 4
    data["arm"]["link_radius"] = [1e-3] * 4
    spec_from_dict(data)
    data = copy.deepcopy(bluerov_raw)
    data["arm"]["link_mass"][3] = 1e-3
    data["arm"]["link_inertia"][3] = [1e-9, 1e-9, 1e-9, 0.0, 0.0, 0.0]
    data["arm"]["base_mass"] = 0.0  # no base body
    data["arm"]["base_inertia"] = [0.0] * 6  # a point mass fixed to the vehicle: MuJoCo pads it
    data["vehicle"]["inertia"] = [0.0, 0.0, 0.0]  # dynamics only; the arm gives the free body inertia
    spec_from_dict(data)
    # the same link mass is refused on a vehicle a million times heavier: the floor scales with it
    data = copy.deepcopy(raw)
    data["vehicle"]["mass"] = 9e5
    data["arm"]["link_mass"][0] = 1e-4
    with pytest.raises(SpecError, match=r"arm.link_mass\[0\]: .*vehicle.mass"):
        spec_from_dict(data)


def test_the_checks_are_fast_and_leave_the_shipped_specs_as_they_were(bluerov_raw):
    import time

    t0 = time.perf_counter()
    for _ in range(20):
        bad = copy.deepcopy(bluerov_raw)
        bad["arm"]["link_inertia"][0] = [0.0] * 6
        with pytest.raises(SpecError):
            spec_from_dict(bad)
    assert time.perf_counter() - t0 < 2.0  # ms each: refused before any model is built
    # the shipped specs' hashes (what policy cards and datasets record) are unchanged
    assert spec_hash(uvms_gym.load_spec("girona500_arm5e")) == GIRONA_HASH
    assert spec_hash(uvms_gym.load_spec("bluerov2_heavy_alpha5")) == BLUEROV_HASH


def test_spec_hash_is_of_the_content(tmp_path):
    text = (resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text(encoding="utf-8")
    copy = tmp_path / "copy.toml"
    copy.write_text("# a comment\n" + text, encoding="utf-8")
    heavier = tmp_path / "heavier.toml"  # one value changed: vehicle mass 148.5 -> 149.0 kg
    assert "mass = 148.5 " in text
    heavier.write_text(text.replace("mass = 148.5 ", "mass = 149.0 ", 1), encoding="utf-8")
    default = spec_hash(uvms_gym.load_spec())
    assert len(default) == 64 and default == spec_hash(uvms_gym.load_spec(copy))  # the source is not content
    assert spec_hash(uvms_gym.load_spec(heavier)) != default


def test_a_shipped_example_spec_finds_its_urdf_beside_it():
    """A spec shipped in a subfolder of data/ (data/examples/) resolves its URDF from that folder, by name as by path."""
    by_name = load_spec("examples/girona500_example_arm4")
    by_path = load_spec(resources.files("uvms_gym") / "data" / "examples" / "girona500_example_arm4.toml")
    assert by_name.n_joints == 4 and spec_hash(by_name) == spec_hash(by_path)
