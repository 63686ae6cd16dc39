"""``frame = "flu"``: a spec written in ROS base_link's axes (x forward, y left, z up) loads as the
hand-converted frd spec, to the bit and to the hash."""

import copy
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from uvms_gym.geometry import mount_transform, rpy_to_matrix
from uvms_gym.spec import SpecError, load_spec, spec_from_dict, spec_hash
from uvms_gym.validation import parse_toml

DATA = Path(__file__).parent / "models" / "data"
T = np.diag([1.0, -1.0, -1.0])


def _arrays(value, prefix=""):
    """Every array of a spec (nested dataclasses), by dotted name."""
    out = {}
    for f in dataclasses.fields(value):
        x = getattr(value, f.name)
        if dataclasses.is_dataclass(x):
            out |= _arrays(x, f"{prefix}{f.name}.")
        elif isinstance(x, np.ndarray | float | int):
            out[prefix + f.name] = np.asarray(x)
    return out


def test_a_flu_spec_loads_as_its_hand_converted_frd_twin():
    flu, frd = load_spec(DATA / "flu_vehicle.toml"), load_spec(DATA / "flu_vehicle_frd.toml")
    a, b = _arrays(flu), _arrays(frd)
    assert a.keys() == b.keys() and "vehicle.added_mass_matrix" in a and "thrusters.tcm" in a
    for key in a:
        np.testing.assert_array_equal(a[key] + 0.0, b[key] + 0.0, err_msg=key)  # (+ 0.0: -0.0 is 0.0)
    assert spec_hash(flu) == spec_hash(frd)
    assert flu.to_dict() | {"source": ""} == frd.to_dict() | {"source": ""}
    # and not by accident: the flu file read as frd is another spec
    raw = parse_toml((DATA / "flu_vehicle.toml").read_text(), "flu")
    del raw["frame"]
    assert spec_hash(spec_from_dict(raw)) != spec_hash(frd)


def test_the_conversion_is_the_turn_by_pi_about_x():
    raw = parse_toml((DATA / "flu_vehicle.toml").read_text(), "flu")
    flu = spec_from_dict(raw)
    del raw["frame"]
    as_is = spec_from_dict(raw)  # the same numbers, not converted
    np.testing.assert_allclose(mount_transform(flu)[:3, :3], T @ mount_transform(as_is)[:3, :3], atol=1e-15)
    np.testing.assert_array_equal(mount_transform(flu)[:3, 3], T @ as_is.arm.mount_translation)
    v, w = flu.vehicle, as_is.vehicle
    np.testing.assert_array_equal(v.inertia_tensor, T @ w.inertia_tensor @ T)
    T6 = np.kron(np.eye(2), T)
    for name in ("added_mass_matrix", "linear_damping_matrix", "quadratic_damping_matrix"):
        np.testing.assert_array_equal(getattr(v, name), T6 @ getattr(w, name) @ T6)
    np.testing.assert_array_equal(flu.thrusters.tcm, T6 @ as_is.thrusters.tcm)
    # the hull is the same box: its corners, turned, are the flu corners
    turned = {tuple(c) for c in (as_is.vehicle.hull_corners @ T).tolist()}
    assert turned == {tuple(c) for c in v.hull_corners.tolist()}
    np.testing.assert_array_equal(v.pitch_limits, [-0.5, 0.3])
    np.testing.assert_array_equal(v.roll_limits, w.roll_limits)
    # the arm's own frames are not the vehicle's: untouched
    for key in ("dh", "ee_translation", "ee_rpy", "joint_lower", "link_mass"):
        np.testing.assert_array_equal(getattr(flu.arm, key), getattr(as_is.arm, key))


def test_a_flu_tcm_has_its_force_and_moment_rows_converted():
    frd = load_spec(DATA / "flu_vehicle_frd.toml")
    raw = parse_toml((DATA / "flu_vehicle.toml").read_text(), "flu")
    geometric = spec_from_dict(copy.deepcopy(raw))
    T6 = np.kron(np.eye(2), T)
    th = raw["thrusters"]
    del th["positions"], th["directions"]
    th["tcm"] = (T6 @ frd.thrusters.tcm).tolist()  # the TCM as written in flu
    np.testing.assert_array_equal(spec_from_dict(raw).thrusters.tcm + 0.0, geometric.thrusters.tcm + 0.0)


@pytest.mark.parametrize("roll", [-3.0, -1.0, 0.0, 0.5, math.pi])
def test_the_mount_rotation_is_exact_for_any_roll(roll):
    raw = parse_toml((DATA / "flu_vehicle.toml").read_text(), "flu")
    raw["arm"]["mount_rpy"] = [roll, -0.7, 2.5]
    spec = spec_from_dict(raw)
    assert -math.pi < spec.arm.mount_rpy[0] <= math.pi
    np.testing.assert_allclose(rpy_to_matrix(spec.arm.mount_rpy), T @ rpy_to_matrix([roll, -0.7, 2.5]), atol=1e-15)


def test_a_frd_spec_may_say_so_and_an_unknown_frame_is_refused():
    raw = parse_toml((DATA / "flu_vehicle_frd.toml").read_text(), "frd")
    base = spec_hash(spec_from_dict(raw))
    assert spec_hash(spec_from_dict(raw | {"frame": "frd"})) == base
    for bad in ("ned", "FLU", 1):
        with pytest.raises(SpecError, match=r"^frame: expected") as info:
            spec_from_dict(raw | {"frame": bad})
        assert "\n" not in str(info.value)
