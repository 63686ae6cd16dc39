"""A scaled copy of the default spec (about a work-class ROV's size and mass) and a scene sized for it,
for tests that must hold on any platform: hull x1.7, arm lengths x2.5, masses and volumes x12.6,
thrust x15, joint torques x20; the panel and seabed clearances larger."""

import dataclasses
from importlib import resources

import tomllib

from uvms_gym.scene import VALVE_PANEL
from uvms_gym.spec import spec_from_dict

HULL, ARM, MASS, THRUST, TORQUE = 1.7, 2.5, 12.6, 15.0, 20.0


def big_spec():
    """The scaled copy of girona500_arm5e (1.9 t, a 2.55 x 1.7 x 1.7 m hull)."""
    data = tomllib.loads((resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text())
    ve, th, ar = data["vehicle"], data["thrusters"], data["arm"]
    data["name"] = "scaled_work_class"
    for k in ("hull_min", "hull_max", "cb", "cg"):
        ve[k] = [HULL * v for v in ve[k]]
    for k in ("mass", "volume"):
        ve[k] *= MASS
    ve["inertia"] = [MASS * HULL**2 * v for v in ve["inertia"]]
    ve["added_mass"] = [MASS * v for v in ve["added_mass"]]
    th["positions"] = [[HULL * v for v in p] for p in th["positions"]]
    th["u_min"] = [THRUST * v for v in th["u_min"]]
    th["u_max"] = [THRUST * v for v in th["u_max"]]
    ar["mount_translation"] = [HULL * v for v in ar["mount_translation"]]
    ar["dh"] = [[ARM * d, t, ARM * a, al] for d, t, a, al in ar["dh"]]
    ar["ee_translation"] = [ARM * v for v in ar["ee_translation"]]
    for k in ("link_mass", "link_volume"):
        ar[k] = [MASS * v for v in ar[k]]
    ar["torque_limits"] = [TORQUE * v for v in ar["torque_limits"]]
    ar["link_radius"] = [ARM * v for v in ar["link_radius"]]
    return spec_from_dict(data, source="scaled copy of girona500_arm5e")


BIG_SCENE = dataclasses.replace(
    VALVE_PANEL,
    name="scaled_work_class",
    panel_clearance=0.25,
    seabed_z=3.5,
    seabed_clearance=0.6,
    arm_hull_clearance=0.1,
    panel_half_size=3.0,
)
