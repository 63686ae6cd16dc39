"""Vehicle matrices in the spec: a full inertia tensor and 6x6 added mass and damping, diagonals still accepted."""

import copy
import sys
from importlib import resources

import numpy as np
import pytest

from uvms_gym.spec import SpecError, spec_from_dict, spec_hash

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# A full 6x6 added mass with the couplings a slender hull has (sway-yaw, heave-pitch), and a full inertia.
ADDED = np.diag([49.0, 70.0, 90.0, 2.0, 8.0, 6.0])
ADDED[1, 5] = ADDED[5, 1] = 3.5
ADDED[2, 4] = ADDED[4, 2] = -4.0
INERTIA = np.array([[24.75, 0.4, -1.2], [0.4, 40.2188, 0.3], [-1.2, 0.3, 40.2188]])
D_LIN = np.diag([10.0, 20.0, 30.0, 130.0, 130.0, 130.0])
D_LIN[0, 4] = 5.0


@pytest.fixture()
def raw():
    return tomllib.loads((resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text())


def _with(raw, **vehicle):
    data = copy.deepcopy(raw)
    data["vehicle"].update({k: np.asarray(v).tolist() for k, v in vehicle.items()})
    return data


def test_diagonal_given_as_matrices_is_the_same_spec_and_hash(raw):
    base = spec_from_dict(raw)
    v = base.vehicle
    alt = spec_from_dict(
        _with(
            raw,
            inertia=np.diag(v.inertia),
            added_mass=np.diag(v.added_mass),
            linear_damping=np.diag(v.linear_damping),
            quadratic_damping=np.diag(v.quadratic_damping),
        )
    )
    six = spec_from_dict(_with(raw, inertia=[*v.inertia, 0.0, 0.0, 0.0]))
    for s in (alt, six):
        assert spec_hash(s) == spec_hash(base)
        np.testing.assert_array_equal(s.vehicle.inertia_tensor, np.diag(v.inertia))
        np.testing.assert_array_equal(s.vehicle.added_mass_matrix, np.diag(v.added_mass))
    assert base.vehicle.added_mass.shape == (6,) and base.vehicle.inertia.shape == (3,)


def test_full_matrices_are_kept_with_their_diagonals(raw):
    six = [INERTIA[0, 0], INERTIA[1, 1], INERTIA[2, 2], INERTIA[0, 1], INERTIA[0, 2], INERTIA[1, 2]]
    a = spec_from_dict(_with(raw, inertia=INERTIA, added_mass=ADDED, linear_damping=D_LIN))
    b = spec_from_dict(_with(raw, inertia=six, added_mass=ADDED, linear_damping=D_LIN))
    for s in (a, b):
        v = s.vehicle
        np.testing.assert_array_equal(v.inertia_tensor, INERTIA)
        np.testing.assert_array_equal(v.inertia, np.diagonal(INERTIA))
        np.testing.assert_array_equal(v.added_mass_matrix, ADDED)
        np.testing.assert_array_equal(v.added_mass, np.diagonal(ADDED))
        np.testing.assert_array_equal(v.linear_damping_matrix, D_LIN)
        assert not v.is_diagonal("added_mass_matrix") and v.is_diagonal("quadratic_damping_matrix")
    assert spec_hash(a) == spec_hash(b)
    # the off-diagonal terms are content: they change the hash
    assert spec_hash(a) != spec_hash(spec_from_dict(raw))
    only_diag = spec_from_dict(_with(raw, inertia=np.diagonal(INERTIA), added_mass=ADDED, linear_damping=D_LIN))
    assert spec_hash(a) != spec_hash(only_diag)


@pytest.mark.parametrize(
    "key, value, match",
    [
        (
            "inertia",
            [1.0, 2.0],
            r"^vehicle.inertia: expected 3 numbers, 6 numbers \[ixx iyy izz ixy ixz iyz\] or a 3x3",
        ),
        ("inertia", [[1.0, 0.2, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], r"^vehicle.inertia: not symmetric"),
        ("inertia", [1.0, 1.0, 1.0, 2.0, 0.0, 0.0], r"^vehicle.inertia: not positive semi-definite"),
        ("inertia", [1e-5, 2e-5, 2e-5, 0.0, 0.0, 1e-5], r"^vehicle.inertia: .* triangle inequality"),
        ("added_mass", np.ones((3, 3)), r"^vehicle.added_mass: expected 6 numbers or a 6x6 matrix, got shape \(3, 3\)"),
        ("added_mass", np.eye(6) + np.triu(np.ones((6, 6)), 1), r"^vehicle.added_mass: not symmetric"),
        ("added_mass", np.eye(6) + 3.0 * (np.eye(6, k=1) + np.eye(6, k=-1)), r"^vehicle.added_mass: not positive semi"),
        ("added_mass", np.diag([49.0, -1.0, 49.0, 0.0, 0.0, 0.0]), r"^vehicle.added_mass: must be non-negative"),
        ("quadratic_damping", -np.eye(6), r"^vehicle.quadratic_damping: must be non-negative"),
        ("linear_damping", [[1.0] * 6] * 5, r"^vehicle.linear_damping: expected 6 numbers or a 6x6 matrix"),
        ("linear_damping", [[True] * 6] * 6, r"^vehicle.linear_damping: expected numbers"),
    ],
)
def test_bad_vehicle_matrices_name_the_key(raw, key, value, match):
    data = copy.deepcopy(raw)
    data["vehicle"][key] = value.tolist() if isinstance(value, np.ndarray) else value
    with pytest.raises(SpecError, match=match) as info:
        spec_from_dict(data)
    assert "\n" not in str(info.value)


def test_a_non_symmetric_damping_matrix_is_accepted(raw):
    # damping need not be symmetric (lift-like couplings); added mass and inertia must be
    d = np.diag([10.0] * 6)
    d[1, 5] = 4.0
    assert spec_from_dict(_with(raw, linear_damping=d)).vehicle.linear_damping_matrix[1, 5] == 4.0
