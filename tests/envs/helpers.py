"""Shared helpers of the env tests."""

from __future__ import annotations

import numpy as np


def assert_same(a, b, path: str = "") -> None:
    """Exact equality of nested dicts / arrays / scalars (seeded determinism means bit-identical)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), f"{path}: keys {set(a) ^ set(b)}"
        for k in a:
            assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, path
        assert np.array_equal(a, b), f"{path}: {a} != {b}"
    else:
        assert type(a) is type(b) and a == b, f"{path}: {a!r} != {b!r}"


def assert_finite_info(info: dict) -> None:
    for k, v in info.items():
        if isinstance(v, (float, np.ndarray)):
            assert np.all(np.isfinite(v)), f"info[{k!r}] not finite: {v}"


def scaled_spec(name: str = "girona500_scaled"):
    """The default spec scaled to a work-class size: masses and volumes x12.6, hull x1.7, arm lengths
    x2.5, thrust x15, joint torques x20 (inertias and damping scaled to match)."""
    from importlib import resources

    import tomllib

    from uvms_gym.spec import spec_from_dict

    d = tomllib.loads((resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text())
    m, h, arm, thrust, torque = 12.6, 1.7, 2.5, 15.0, 20.0
    v, th, ar = d["vehicle"], d["thrusters"], d["arm"]
    d["name"] = name
    v["mass"] *= m
    v["volume"] *= m
    v["inertia"] = [x * m * h * h for x in v["inertia"]]
    for key in ("cb", "hull_min", "hull_max"):
        v[key] = [x * h for x in v[key]]
    for key, rot in (("added_mass", m * h * h), ("linear_damping", m * h * h)):
        v[key] = [x * m for x in v[key][:3]] + [x * rot for x in v[key][3:]]
    v["quadratic_damping"] = [x * h * h for x in v["quadratic_damping"][:3]] + [
        x * h**5 for x in v["quadratic_damping"][3:]
    ]
    th["positions"] = [[x * h for x in p] for p in th["positions"]]
    th["u_min"], th["u_max"] = [x * thrust for x in th["u_min"]], [x * thrust for x in th["u_max"]]
    ar["mount_translation"] = [x * h for x in ar["mount_translation"]]
    ar["dh"] = [[r[0] * arm, r[1], r[2] * arm, r[3]] for r in ar["dh"]]
    for key, k in (("link_mass", m), ("link_volume", m), ("torque_limits", torque), ("joint_damping", torque)):
        ar[key] = [x * k for x in ar[key]]
    ar["link_radius"] = [x * arm for x in ar["link_radius"]]
    return spec_from_dict(d, name)
