"""The UVMS specification: one validated description from which every model is built.

A spec is a TOML file (see ``uvms_gym/data/girona500_arm5e.toml``). ``load_spec`` checks
every key and shape and raises :class:`SpecError` naming the offending key, so that a typo
in a user's file never reaches CasADi, Pinocchio or MuJoCo.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from .validation import as_numbers

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["DEFAULT_SPEC", "SpecError", "UVMSSpec", "spec_hash", "Fluid", "Vehicle", "Thrusters", "Arm", "load_spec"]


DEFAULT_SPEC = "girona500_arm5e"  # the shipped default: Girona500 AUV + ECA ARM 5E Micro


class SpecError(ValueError):
    """A UVMS spec is malformed; the message names the key."""


# Schema: section -> key -> shape. A shape is () for a scalar, (k,) for a vector, ("n",)
# for a vector whose length is the number of joints (or "p" thrusters), (("p", 3)) etc.
_SCHEMA: dict[str, dict[str, tuple]] = {
    "fluid": {"rho": (), "g": ()},
    "vehicle": {
        "mass": (),
        "volume": (),
        "cg": (3,),
        "cb": (3,),
        "inertia": (3,),
        "hull_min": (3,),
        "hull_max": (3,),
        "roll_limits": (2,),
        "pitch_limits": (2,),
        "added_mass": (6,),
        "linear_damping": (6,),
        "quadratic_damping": (6,),
    },
    "thrusters": {
        "positions": ("p", 3),
        "directions": ("p", 3),
        "tcm": (6, "p"),
        "u_min": ("p",),
        "u_max": ("p",),
    },
    "arm": {
        "mount_translation": (3,),
        "mount_rpy": (3,),
        "dh": ("n", 4),
        "ee_translation": (3,),
        "ee_rpy": (3,),
        "joint_lower": ("n",),
        "joint_upper": ("n",),
        "link_mass": ("n",),
        "link_volume": ("n",),
        "cg_fraction": ("n",),
        "cb_fraction": ("n",),
        "torque_limits": ("n",),
        "link_radius": ("n",),
        "joint_damping": ("n",),
    },
}
# No physical quantity of a UVMS (m, kg, N, N m, kg m^2, ...) comes near this; larger is a typo.
MAX_MAGNITUDE = 1e6
# Thrusters are given either as positions + directions or as a TCM.
_OPTIONAL = {("thrusters", "positions"), ("thrusters", "directions"), ("thrusters", "tcm")}
_TOP_LEVEL = {"name": str, "description": str}


@dataclass(frozen=True)
class Fluid:
    rho: float
    g: float


@dataclass(frozen=True)
class Vehicle:
    mass: float
    volume: float
    cg: np.ndarray
    cb: np.ndarray
    inertia: np.ndarray
    hull_min: np.ndarray
    hull_max: np.ndarray
    roll_limits: np.ndarray
    pitch_limits: np.ndarray
    added_mass: np.ndarray
    linear_damping: np.ndarray
    quadratic_damping: np.ndarray

    @property
    def hull_corners(self) -> np.ndarray:
        """The 8 corners of the hull box in {V}, shape (8, 3)."""
        lo, hi = self.hull_min, self.hull_max
        return np.array(
            [[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)]
        )


@dataclass(frozen=True)
class Thrusters:
    tcm: np.ndarray  # S_v, (6, p): tau_v = S_v u (thesis eq. 4.4)
    u_min: np.ndarray
    u_max: np.ndarray
    positions: np.ndarray | None = None  # (p, 3) in {V}, None when only a TCM is given
    directions: np.ndarray | None = None  # (p, 3) unit force directions in {V}

    @property
    def count(self) -> int:
        return self.tcm.shape[1]


@dataclass(frozen=True)
class Arm:
    mount_translation: np.ndarray
    mount_rpy: np.ndarray
    dh: np.ndarray  # (n, 4) rows [d, theta_offset, a, alpha]
    ee_translation: np.ndarray
    ee_rpy: np.ndarray
    joint_lower: np.ndarray
    joint_upper: np.ndarray
    link_mass: np.ndarray
    link_volume: np.ndarray
    cg_fraction: np.ndarray
    cb_fraction: np.ndarray
    torque_limits: np.ndarray
    link_radius: np.ndarray
    joint_damping: np.ndarray

    @property
    def n(self) -> int:
        return self.dh.shape[0]


@dataclass(frozen=True)
class UVMSSpec:
    """A validated UVMS description. Build it with :func:`load_spec`."""

    name: str
    description: str
    fluid: Fluid
    vehicle: Vehicle
    thrusters: Thrusters
    arm: Arm
    source: str = field(default="", compare=False)

    @property
    def n_joints(self) -> int:
        return self.arm.n

    @property
    def n_thrusters(self) -> int:
        return self.thrusters.count

    @property
    def nv(self) -> int:
        """Dimension of the body-fixed system velocity zeta = [v1, v2, qdot]."""
        return 6 + self.arm.n

    def to_dict(self) -> dict:
        """The spec's main numbers as JSON-ready Python types (what ``uvms-gym spec --json`` prints)."""
        v, a, t = self.vehicle, self.arm, self.thrusters
        return {
            "name": self.name,
            "source": self.source,
            "n_joints": self.n_joints,
            "n_thrusters": self.n_thrusters,
            "vehicle_mass": v.mass,
            "vehicle_volume": v.volume,
            "tcm": t.tcm.tolist(),
            "u_min": t.u_min.tolist(),
            "u_max": t.u_max.tolist(),
            "dh": a.dh.tolist(),
            "joint_lower": a.joint_lower.tolist(),
            "joint_upper": a.joint_upper.tolist(),
            "torque_limits": a.torque_limits.tolist(),
        }

    def summary(self) -> str:
        """A human-readable multi-line summary of the spec."""
        v, a, t, f = self.vehicle, self.arm, self.thrusters, self.fluid
        weight, buoy = v.mass * f.g, f.rho * v.volume * f.g
        arm_w = a.link_mass.sum() * f.g
        arm_b = f.rho * a.link_volume.sum() * f.g
        lines = [
            f"UVMS spec '{self.name}': {self.description}",
            f"  source: {self.source or '(in memory)'}",
            f"  fluid: rho = {f.rho:g} kg/m^3, g = {f.g:g} m/s^2",
            f"  vehicle: mass {v.mass:g} kg, volume {v.volume:g} m^3, net buoyancy {buoy - weight:+.2f} N,"
            f" CB {np.round(v.cb, 4).tolist()} m",
            f"  hull box: {v.hull_min.tolist()} .. {v.hull_max.tolist()} m",
            f"  thrusters: {t.count}, limits [{t.u_min.min():g}, {t.u_max.max():g}] N,"
            f" TCM rank {np.linalg.matrix_rank(t.tcm)} (actuated rows "
            f"{[i for i in range(6) if np.any(t.tcm[i] != 0)]})",
            f"  arm: {a.n} joints, mass {a.link_mass.sum():g} kg, in-water weight"
            f" {(arm_w - arm_b) / f.g:.3f} kg, torque limits {a.torque_limits.tolist()} N m",
            "  DH [d, theta0, a, alpha]:",
        ]
        for i, row in enumerate(a.dh, start=1):
            lines.append(
                f"    {i}: [{row[0]:g}, {row[1]:g}, {row[2]:g}, {row[3]:+.4f}]"
                f"  q in [{a.joint_lower[i - 1]:g}, {a.joint_upper[i - 1]:g}] rad"
            )
        return "\n".join(lines)


def _as_array(section: str, key: str, value, shape: tuple, dims: dict[str, int]) -> np.ndarray:
    where = f"{section}.{key}"
    try:
        arr = as_numbers(value, where)  # booleans and numeric strings are not numbers
    except ValueError as exc:
        raise SpecError(str(exc)) from None
    if len(shape) != arr.ndim:
        raise SpecError(f"{where}: expected {len(shape)}-D {'scalar' if not shape else 'array'}, got shape {arr.shape}")
    for axis, (want, got) in enumerate(zip(shape, arr.shape, strict=True)):
        if isinstance(want, str):
            if want not in dims:
                dims[want] = got
            want = dims[want]
        if got != want:
            raise SpecError(f"{where}: expected length {want} along axis {axis}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise SpecError(f"{where}: non-finite value in {arr.tolist()}")
    if np.any(np.abs(arr) > MAX_MAGNITUDE):
        # e.g. an arm length of 1e200: finite, but every model downstream overflows on it
        raise SpecError(f"{where}: magnitude above {MAX_MAGNITUDE:g} (SI units) in {arr.tolist()}")
    return arr


def spec_from_dict(data: dict, source: str = "") -> UVMSSpec:
    """Validate a parsed spec mapping and build a :class:`UVMSSpec`."""
    if not isinstance(data, dict):
        raise SpecError(f"spec must be a table, got {type(data).__name__}")
    for key in data:
        if key not in _SCHEMA and key not in _TOP_LEVEL:
            raise SpecError(f"unknown key '{key}' (expected one of {sorted([*_SCHEMA, *_TOP_LEVEL])})")
    for key, typ in _TOP_LEVEL.items():
        if key not in data:
            raise SpecError(f"missing required key '{key}'")
        if not isinstance(data[key], typ):
            raise SpecError(f"{key}: expected a string, got {data[key]!r}")

    values: dict[str, dict[str, np.ndarray]] = {}
    for section, keys in _SCHEMA.items():
        table = data.get(section)
        if table is None:
            raise SpecError(f"missing required section '[{section}]'")
        if not isinstance(table, dict):
            raise SpecError(f"'{section}' must be a table")
        for key in table:
            if key not in keys:
                raise SpecError(f"unknown key '{section}.{key}' (expected one of {sorted(keys)})")
        dims: dict[str, int] = {}
        values[section] = {}
        for key, shape in keys.items():
            if key not in table:
                if (section, key) in _OPTIONAL:
                    continue
                raise SpecError(f"missing required key '{section}.{key}'")
            arr = _as_array(section, key, table[key], shape, dims)
            values[section][key] = float(arr) if shape == () else arr

    fl, ve, th, ar = (values[s] for s in ("fluid", "vehicle", "thrusters", "arm"))
    for key in ("rho", "g"):
        if fl[key] <= 0:
            raise SpecError(f"fluid.{key}: must be positive, got {fl[key]}")
    for key in ("mass", "volume"):
        if ve[key] <= 0:
            raise SpecError(f"vehicle.{key}: must be positive, got {ve[key]}")
    for key in ("inertia", "added_mass", "linear_damping", "quadratic_damping"):
        if np.any(ve[key] < 0):
            raise SpecError(f"vehicle.{key}: must be non-negative, got {ve[key].tolist()}")
    if not np.allclose(ve["added_mass"][:3], ve["added_mass"][0]) or np.any(ve["added_mass"][3:] != 0):
        raise SpecError(
            "vehicle.added_mass: only isotropic translational added mass [a, a, a, 0, 0, 0] is supported, "
            f"got {ve['added_mass'].tolist()}"
        )
    if np.any(ve["hull_min"] >= ve["hull_max"]):
        raise SpecError("vehicle.hull_min: must be below vehicle.hull_max on every axis")
    for key in ("roll_limits", "pitch_limits"):
        lo, hi = ve[key]
        if not (-math.pi / 2 < lo <= hi < math.pi / 2):
            raise SpecError(f"vehicle.{key}: need -pi/2 < lower <= upper < pi/2, got {ve[key].tolist()}")

    has_geometry = "positions" in th or "directions" in th
    if has_geometry:
        for key in ("positions", "directions"):
            if key not in th:
                raise SpecError(f"missing required key 'thrusters.{key}' (positions and directions go together)")
        if "tcm" in th:
            raise SpecError("thrusters.tcm: give either positions + directions or a tcm, not both")
        norms = np.linalg.norm(th["directions"], axis=1)
        if np.any(norms < 1e-12):
            raise SpecError("thrusters.directions: zero-length direction")
        directions = th["directions"] / norms[:, None]
        tcm = np.vstack([directions.T, np.cross(th["positions"], directions).T])  # column [d; r x d]
        positions = th["positions"]
    elif "tcm" in th:
        tcm, positions, directions = th["tcm"], None, None
    else:
        raise SpecError("missing required key 'thrusters.positions' (or 'thrusters.tcm')")
    p = tcm.shape[1]
    for key in ("u_min", "u_max"):
        if th[key].shape != (p,):
            raise SpecError(f"thrusters.{key}: expected length {p}, got {th[key].shape}")
    if np.any(th["u_min"] >= th["u_max"]):
        raise SpecError("thrusters.u_min: must be below thrusters.u_max for every thruster")

    if np.any(ar["joint_lower"] >= ar["joint_upper"]):
        raise SpecError("arm.joint_lower: must be below arm.joint_upper for every joint")
    for key in ("link_mass", "link_volume", "torque_limits", "link_radius"):
        if np.any(ar[key] <= 0):
            raise SpecError(f"arm.{key}: must be positive, got {ar[key].tolist()}")
    if np.any(ar["joint_damping"] < 0):
        raise SpecError(f"arm.joint_damping: must be non-negative, got {ar['joint_damping'].tolist()}")
    for key in ("cg_fraction", "cb_fraction"):
        if np.any((ar[key] < 0) | (ar[key] > 1)):
            raise SpecError(f"arm.{key}: fractions must lie in [0, 1], got {ar[key].tolist()}")

    return UVMSSpec(
        name=data["name"],
        description=data["description"],
        fluid=Fluid(**fl),
        vehicle=Vehicle(**ve),
        thrusters=Thrusters(tcm=tcm, u_min=th["u_min"], u_max=th["u_max"], positions=positions, directions=directions),
        arm=Arm(**ar),
        source=source,
    )


def load_spec(name_or_path: str | Path = DEFAULT_SPEC) -> UVMSSpec:
    """Load and validate a UVMS spec.

    Args:
        name_or_path: the name of a spec shipped with the package (``"girona500_arm5e"``)
            or the path of a TOML file.

    Raises:
        SpecError: the file is missing, is not TOML, or has an unknown, missing,
            wrongly shaped or non-finite entry (the message names the key).
    """
    path = Path(name_or_path)
    if path.suffix != ".toml" and not path.exists():
        shipped = resources.files("uvms_gym") / "data" / f"{name_or_path}.toml"
        if not shipped.is_file():
            raise SpecError(f"no shipped spec named '{name_or_path}' and no such file")
        text, source = shipped.read_text(encoding="utf-8"), f"uvms_gym/data/{name_or_path}.toml"
    else:
        try:
            text, source = path.read_text(encoding="utf-8"), str(path)
        except OSError as exc:
            raise SpecError(f"cannot read spec file '{path}': {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: not valid TOML: {exc}") from None
    return spec_from_dict(data, source=source)


# ------------------------------------------------------------------------------ identity
def _canonical(value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _canonical(getattr(value, f.name)) for f in dataclasses.fields(value) if f.name != "source"}
    if isinstance(value, np.ndarray):
        return _canonical(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value) + 0.0  # one representation per value (-0.0 -> 0.0, 1 -> 1.0)
    raise TypeError(f"spec_hash: cannot canonicalise {type(value).__name__}")


def spec_hash(spec: UVMSSpec) -> str:
    """SHA-256 (hex) of a spec's canonical content: every field but ``source``, as sorted compact JSON.

    Two specs with equal values hash alike wherever they were loaded from (a copied TOML with a
    changed comment keeps its hash; any changed value, name or description changes it).
    """
    text = json.dumps(_canonical(spec), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()
