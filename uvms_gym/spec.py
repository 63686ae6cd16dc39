"""The UVMS specification: one validated description from which every model is built.

A spec is a TOML file (see ``uvms_gym/data/girona500_arm5e.toml``). ``load_spec`` checks
every key and shape and raises :class:`SpecError` naming the offending key, so that a typo
in a user's file never reaches CasADi, Pinocchio or MuJoCo. Files (the spec, an arm's URDF) are
read through :mod:`uvms_gym.fileio`: regular files of at most ``MAX_CONFIG_BYTES`` only.

Vehicle matrices: ``[vehicle] inertia`` (about the CG) is 3 principal moments, 6 numbers
``[ixx, iyy, izz, ixy, ixz, iyz]`` (the layout of ``arm.link_inertia``) or a 3x3 matrix;
``added_mass``, ``linear_damping`` and ``quadratic_damping`` are 6 numbers (a diagonal) or a 6x6
matrix, body frame, ``[surge, sway, heave, roll, pitch, yaw]``. The damping wrench on the body
velocity relative to the water is ``-(D_l nu_r + D_q (|nu_r| * nu_r))`` (Fossen's
``D_NL(nu_r) = D_q diag(|nu_r|)``). Added mass must be symmetric positive semi-definite.

Vehicle frame: the package's {V} is x fore, y starboard, z down (``frame = "frd"``, the default).
A spec written in ROS ``base_link``'s convention (x forward, y left, z up) says ``frame = "flu"``
at the top level; every vehicle-frame quantity is then converted once on load with
``T = diag(1, -1, -1)``: ``cg``, ``cb``, the hull box (corners converted, min/max re-sorted),
thruster positions and directions or the TCM's force and moment rows, the inertia ``T I T``, the
6x6 matrices ``T6 M T6`` (``T6 = blkdiag(T, T)``; diagonals unchanged), ``pitch_limits``
``[lo, hi] -> [-hi, -lo]`` (roll limits unchanged) and the arm mount (``mount_translation`` -> ``T t``,
the mount rotation ``R_V0 -> T R_V0``). The arm's own frames (DH rows, link data, a URDF's
internals, the EE offset in the tip frame) are unchanged. The loaded spec is in frd: it equals,
hash included, the same spec written in frd by hand.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import UserInputError
from .fileio import MAX_CONFIG_BYTES, read_text
from .urdf_arm import is_urdf_arm, urdf_arm
from .validation import MAX_MAGNITUDE, as_numbers, check_inertia, parse_toml

__all__ = [
    "DEFAULT_SPEC",
    "SpecError",
    "UVMSSpec",
    "spec_hash",
    "Fluid",
    "Vehicle",
    "Thrusters",
    "Arm",
    "Chain",
    "load_spec",
]


DEFAULT_SPEC = "girona500_arm5e"  # the shipped default: Girona500 AUV + ECA ARM 5E Micro


class SpecError(UserInputError):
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
        "inertia": (3,),  # or (6,) / (3, 3): _ALTERNATIVE_SHAPES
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
        "link_com": ("n", 3),
        "link_inertia": ("n", 6),
        "base_mass": (),
        "base_com": (3,),
        "base_inertia": (6,),
        "base_volume": (),
    },
}
# Entries that take one of several shapes (the first is the schema's); the text is for the message.
_ALTERNATIVE_SHAPES: dict[tuple[str, str], tuple[tuple[tuple, ...], str]] = {
    ("vehicle", "inertia"): (((3,), (6,), (3, 3)), "3 numbers, 6 numbers [ixx iyy izz ixy ixz iyz] or a 3x3 matrix"),
    **{
        ("vehicle", key): (((6,), (6, 6)), "6 numbers or a 6x6 matrix")
        for key in ("added_mass", "linear_damping", "quadratic_damping")
    },
}
# The vehicle-frame conventions a spec may be written in: frd is the package's {V}; flu (ROS
# base_link) maps to it by T = diag(1, -1, -1), a turn by pi about x.
FRAMES = ("frd", "flu")
_FLU_TO_FRD = np.array([1.0, -1.0, -1.0])
# MAX_MAGNITUDE (from .validation): no physical quantity of a UVMS comes near it; larger is a typo.
# The lightest arm body, as a fraction of the vehicle's mass, and the smallest principal moment of a
# moving arm body's inertia, as a fraction of the vehicle's inertia scale (vehicle.mass x the
# smallest hull extent squared): a body 1e-9 of the vehicle's mass and ~1/30 of its size. Real arm
# bodies sit 3-6 orders above both (ECA 5E links on the Girona500: 6e-3 and 1e-5; the Alpha 5's on
# the BlueROV2: 1e-2 and 3e-5). Below them a body adds nothing the statics can resolve, and a joint
# whose bodies have no inertia makes the dynamics' mass matrix singular (MuJoCo then refuses the
# model, seconds later and without naming the field).
MIN_MASS_RATIO = 1e-9
MIN_INERTIA_RATIO = 1e-12
# Thrusters are given either as positions + directions or as a TCM.
_OPTIONAL = (
    {("thrusters", "positions"), ("thrusters", "directions"), ("thrusters", "tcm")}
    | {("arm", k) for k in ("cg_fraction", "cb_fraction", "link_com", "link_inertia")}
    | {("arm", k) for k in ("base_mass", "base_com", "base_inertia", "base_volume")}
)
_TOP_LEVEL = {"name": str, "description": str}
_TOP_LEVEL_OPTIONAL = {"frame": str}


@dataclass(frozen=True)
class Fluid:
    rho: float
    g: float


# A matrix field of Vehicle whose diagonal is a vector field: the vector is what most readers use,
# the matrix what the dynamics use. spec_hash leaves a diagonal matrix out (the vector holds it).
def _diagonal_of(vector: str):
    return field(default=None, metadata={"diagonal_of": vector})


@dataclass(frozen=True)
class Vehicle:
    """The vehicle, in {V} (x fore, y starboard, z down). ``inertia``, ``added_mass``,
    ``linear_damping`` and ``quadratic_damping`` are the diagonals of ``inertia_tensor`` (3x3, about
    the CG), ``added_mass_matrix``, ``linear_damping_matrix`` and ``quadratic_damping_matrix`` (6x6,
    body frame [surge sway heave roll pitch yaw]); a matrix left ``None`` is the diagonal one."""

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
    inertia_tensor: np.ndarray = _diagonal_of("inertia")
    added_mass_matrix: np.ndarray = _diagonal_of("added_mass")
    linear_damping_matrix: np.ndarray = _diagonal_of("linear_damping")
    quadratic_damping_matrix: np.ndarray = _diagonal_of("quadratic_damping")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            vector = f.metadata.get("diagonal_of")
            if vector is None:
                continue
            diag = np.asarray(getattr(self, vector), dtype=float)
            matrix = getattr(self, f.name)
            if matrix is None:
                object.__setattr__(self, f.name, np.diag(diag))
            elif not np.array_equal(np.diagonal(matrix), diag):  # e.g. dataclasses.replace of the vector alone
                raise ValueError(f"Vehicle.{f.name}: its diagonal differs from Vehicle.{vector}")

    def is_diagonal(self, name: str) -> bool:
        """Whether the matrix field ``name`` (e.g. ``"inertia_tensor"``) has no off-diagonal term."""
        matrix = getattr(self, name)
        return not np.any(matrix - np.diag(np.diagonal(matrix)))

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


def _inertia6(v: np.ndarray) -> np.ndarray:
    """[ixx, iyy, izz, ixy, ixz, iyz] (MuJoCo's fullinertia order) -> the symmetric 3x3 matrix."""
    ixx, iyy, izz, ixy, ixz, iyz = (float(x) for x in v)
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _dh_after(d: float, a: float, alpha: float) -> np.ndarray:
    """Tz(d) Tx(a) Rx(alpha), the joint-independent part of a standard DH transform (4x4)."""
    c, s = np.cos(alpha), np.sin(alpha)
    T = np.eye(4)
    T[:3, :3] = [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
    T[:3, 3] = [a * 1.0, 0.0, d * 1.0]
    return T


@dataclass(frozen=True)
class Chain:
    """The general revolute chain every model is built from; a DH arm is a special case.

    Frames: {0} is the arm base (``mount_*`` places it in {V}); frame {i-1} (i = 1..n) is joint i's
    frame, link i's frame is {i-1} turned by ``q_i + offset_i`` about ``axis_i``, and
    {i} = link i's frame composed with ``after_i``; {n} is the tip (``ee_*`` places {E} in it).
    For DH rows [d, theta0, a, alpha]: ``origin0`` = I, axis z, offset theta0,
    ``after_i`` = Tz(d) Tx(a) Rx(alpha). For a URDF arm the link frames are the URDF links'.

    Attributes:
        origin0: (4, 4) {0} -> {0'} (joint 1's frame).
        axis: (n, 3) unit joint axes in the joint frames; offset: (n,) angle offsets, rad.
        after: (n, 4, 4) link i's frame -> frame {i}.
        com, cob: (n, 3) centre of gravity and of buoyancy of each link in its link frame.
        inertia: (n, 3, 3) about the CoM in link-frame axes, or ``None`` (each dynamics model then
            uses its solid cylinder of ``link_radius`` along the link).
        cg_fraction, cb_fraction: the DH form of com/cob (a fraction of the link's segment to the
            next frame, thesis eqs. 2.60-2.61), or ``None``; the CasADi model keeps that formula.
        base_mass, base_com, base_inertia, base_volume, base_cob: the body fixed to the arm base
            ({0} frame; mass 0 when there is none), e.g. a URDF's base link.
        dh: the DH rows when the chain is DH, else ``None``.
    """

    origin0: np.ndarray
    axis: np.ndarray
    offset: np.ndarray
    after: np.ndarray
    com: np.ndarray
    cob: np.ndarray
    inertia: np.ndarray | None = None
    cg_fraction: np.ndarray | None = None
    cb_fraction: np.ndarray | None = None
    base_mass: float = 0.0
    base_com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    base_inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    base_volume: float = 0.0
    base_cob: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dh: np.ndarray | None = None
    joint_names: tuple[str, ...] | None = None

    @property
    def n(self) -> int:
        return self.axis.shape[0]

    @property
    def has_base(self) -> bool:
        """Whether a body with mass or volume is fixed to the arm base."""
        return self.base_mass > 0 or self.base_volume > 0

    def principal_axis(self, i: int) -> tuple[int, float] | None:
        """(k, sign) when joint i's axis is exactly +-e_k, else ``None``."""
        a = self.axis[i]
        k = int(np.argmax(np.abs(a)))
        if abs(a[k]) == 1.0 and np.count_nonzero(a) == 1:
            return k, float(np.sign(a[k]))
        return None


@dataclass(frozen=True)
class Arm:
    """The manipulator: DH rows (``dh``) or a parsed URDF chain (``urdf_chain``); :attr:`chain` is the
    general representation of either. Fields that are ``None`` are absent from the spec."""

    mount_translation: np.ndarray
    mount_rpy: np.ndarray
    ee_translation: np.ndarray
    ee_rpy: np.ndarray
    joint_lower: np.ndarray
    joint_upper: np.ndarray
    link_mass: np.ndarray  # (n,) kg per moving body (a URDF body lumps the links fixed to it)
    link_volume: np.ndarray  # (n,) m^3 displaced per moving body
    torque_limits: np.ndarray
    link_radius: np.ndarray
    joint_damping: np.ndarray
    dh: np.ndarray | None = None  # (n, 4) rows [d, theta_offset, a, alpha]
    cg_fraction: np.ndarray | None = None
    cb_fraction: np.ndarray | None = None
    link_com: np.ndarray | None = None  # (n, 3) DH arms: CG in the link frame
    link_inertia: np.ndarray | None = None  # (n, 6) DH arms: [ixx iyy izz ixy ixz iyz] about the CG
    base_mass: float | None = None  # DH arms: a body fixed to the arm base ({0} frame)
    base_com: np.ndarray | None = None
    base_inertia: np.ndarray | None = None
    base_volume: float | None = None
    urdf_chain: Chain | None = None  # URDF arms: the chain parsed from the file

    @property
    def n(self) -> int:
        return self.joint_lower.shape[0]

    @cached_property
    def chain(self) -> Chain:
        """The general revolute chain of this arm (built once)."""
        if self.urdf_chain is not None:
            return self.urdf_chain
        dh, n = self.dh, self.n
        after = np.array([_dh_after(d, a, alpha) for d, _, a, alpha in dh])
        tips = np.array([[a, 0.0, d] for d, _, a, _ in dh])  # origin of {i} in link i's frame
        com = self.cg_fraction[:, None] * tips if self.link_com is None else self.link_com
        if self.cb_fraction is not None:
            cob = self.cb_fraction[:, None] * tips
        else:
            cob = com
        inertia = None if self.link_inertia is None else np.array([_inertia6(v) for v in self.link_inertia])
        base = {}
        if self.base_mass is not None:
            base = {
                "base_mass": self.base_mass,
                "base_com": self.base_com,
                "base_inertia": _inertia6(self.base_inertia),
                "base_volume": self.base_volume,
                "base_cob": self.base_com,
            }
        return Chain(
            origin0=np.eye(4),
            axis=np.tile([0.0, 0.0, 1.0], (n, 1)),
            offset=dh[:, 1].copy(),
            after=after,
            com=com,
            cob=cob,
            inertia=inertia,
            cg_fraction=None if self.link_com is not None else self.cg_fraction,
            cb_fraction=self.cb_fraction,
            dh=dh,
            **base,
        )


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
            "dh": None if a.dh is None else a.dh.tolist(),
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
        ]
        if a.dh is not None:
            lines.append("  DH [d, theta0, a, alpha]:")
            for i, row in enumerate(a.dh, start=1):
                lines.append(
                    f"    {i}: [{row[0]:g}, {row[1]:g}, {row[2]:g}, {row[3]:+.4f}]"
                    f"  q in [{a.joint_lower[i - 1]:g}, {a.joint_upper[i - 1]:g}] rad"
                )
        else:
            ch = a.chain
            lines.append(f"  URDF joints (axis in the joint frame), base body {ch.base_mass:g} kg:")
            for i, name in enumerate(ch.joint_names or (), start=1):
                lines.append(
                    f"    {i}: {name} axis {np.round(ch.axis[i - 1], 4).tolist()}"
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


def _check_top_level(data) -> None:
    """The spec is a table of known sections with a name and a description."""
    if not isinstance(data, dict):
        raise SpecError(f"spec must be a table, got {type(data).__name__}")
    known = [*_SCHEMA, *_TOP_LEVEL, *_TOP_LEVEL_OPTIONAL]
    for key in data:
        if key not in known:
            raise SpecError(f"unknown key '{key}' (expected one of {sorted(known)})")
    for key, typ in (_TOP_LEVEL | _TOP_LEVEL_OPTIONAL).items():
        if key not in data:
            if key in _TOP_LEVEL_OPTIONAL:
                continue
            raise SpecError(f"missing required key '{key}'")
        if not isinstance(data[key], typ):
            raise SpecError(f"{key}: expected a string, got {data[key]!r}")
    if data.get("frame", "frd") not in FRAMES:
        raise SpecError(f"frame: expected one of {list(FRAMES)} (the vehicle frame's axes), got {data['frame']!r}")


def _read_section(section: str, keys: dict[str, tuple], table: dict) -> dict:
    """The checked entries of one section's table (a DH arm's, for ``arm``)."""
    for key in table:
        if key not in keys:
            raise SpecError(f"unknown key '{section}.{key}' (expected one of {sorted(keys)})")
    dims: dict[str, int] = {}
    values: dict = {}
    for key, shape in keys.items():
        if key not in table:
            if (section, key) in _OPTIONAL:
                continue
            raise SpecError(f"missing required key '{section}.{key}'")
        if (section, key) in _ALTERNATIVE_SHAPES:
            shape = _alternative_shape(section, key, table[key])
        arr = _as_array(section, key, table[key], shape, dims)
        values[key] = float(arr) if shape == () else arr
    return values


def _alternative_shape(section: str, key: str, value) -> tuple:
    """The one of an entry's alternative shapes that ``value`` has (a one-line error otherwise)."""
    shapes, text = _ALTERNATIVE_SHAPES[(section, key)]
    try:
        got = as_numbers(value, f"{section}.{key}").shape
    except ValueError as exc:
        raise SpecError(str(exc)) from None
    if got not in shapes:
        raise SpecError(f"{section}.{key}: expected {text}, got shape {got}")
    return got


def _read_sections(data: dict, base_dir: str | Path | None) -> tuple[dict, Chain | None, list[str]]:
    """Every section's checked entries, and for a URDF arm its chain and body labels."""
    values: dict[str, dict[str, np.ndarray]] = {}
    urdf_chain: Chain | None = None
    urdf_labels: list[str] = []
    for section, keys in _SCHEMA.items():
        table = data.get(section)
        if table is None:
            raise SpecError(f"missing required section '[{section}]'")
        if not isinstance(table, dict):
            raise SpecError(f"'{section}' must be a table")
        if section == "arm" and is_urdf_arm(table):
            arm = urdf_arm(table, None if base_dir is None else Path(base_dir), _as_array, SpecError)
            values["arm"], urdf_chain, urdf_labels = arm.values, Chain(**arm.chain), arm.labels
            continue
        values[section] = _read_section(section, keys, table)
    return values, urdf_chain, urdf_labels


_VEHICLE_MATRICES = {
    "inertia": "inertia_tensor",
    "added_mass": "added_mass_matrix",
    "linear_damping": "linear_damping_matrix",
    "quadratic_damping": "quadratic_damping_matrix",
}


def _vehicle_matrices(ve: dict) -> None:
    """Each vehicle matrix entry (a diagonal, 6 inertia numbers or a full matrix) as its full matrix
    (``ve[<matrix name>]``) and its diagonal (``ve[key]``), symmetry checked where physics asks it."""
    for key, matrix_key in _VEHICLE_MATRICES.items():
        value = ve[key]
        if value.ndim == 1 and key == "inertia" and value.shape == (6,):
            matrix = _inertia6(value)
        elif value.ndim == 1:
            matrix = np.diag(value)
        else:
            matrix = value
            if key in ("inertia", "added_mass") and not np.allclose(matrix, matrix.T, rtol=1e-12, atol=0.0):
                asym = float(np.abs(matrix - matrix.T).max())
                raise SpecError(f"vehicle.{key}: not symmetric (largest |M - M^T| entry {asym:.3g})")
            matrix = 0.5 * (matrix + matrix.T) if key in ("inertia", "added_mass") else matrix
        ve[matrix_key], ve[key] = matrix, np.diagonal(matrix).copy()


def _check_fluid_and_vehicle(fl: dict, ve: dict) -> None:
    for key in ("rho", "g"):
        if fl[key] <= 0:
            raise SpecError(f"fluid.{key}: must be positive, got {fl[key]}")
    for key in ("mass", "volume"):
        if ve[key] <= 0:
            raise SpecError(f"vehicle.{key}: must be positive, got {ve[key]}")
    _vehicle_matrices(ve)
    for key in _VEHICLE_MATRICES:
        if np.any(ve[key] < 0):
            raise SpecError(f"vehicle.{key}: must be non-negative on the diagonal, got {ve[key].tolist()}")
    added = ve["added_mass_matrix"]
    smallest = float(np.linalg.eigvalsh(added)[0])
    if smallest < -1e-9 * max(float(np.abs(added).max()), 1.0):
        raise SpecError(f"vehicle.added_mass: not positive semi-definite (smallest eigenvalue {smallest:.4g})")
    if np.any(ve["hull_min"] >= ve["hull_max"]):
        raise SpecError("vehicle.hull_min: must be below vehicle.hull_max on every axis")
    for key in ("roll_limits", "pitch_limits"):
        lo, hi = ve[key]
        if not (-math.pi / 2 < lo <= hi < math.pi / 2):
            raise SpecError(f"vehicle.{key}: need -pi/2 < lower <= upper < pi/2, got {ve[key].tolist()}")


def _flu_to_frd(ve: dict, th: dict, ar: dict) -> None:
    """Every vehicle-frame entry of a spec written in x forward / y left / z up, in {V} (frd).

    ``T = diag(1, -1, -1)``: vectors ``T v``, the box re-sorted, matrices ``T M T`` (blockwise for
    6x6), pitch limits negated and swapped, the mount ``(T t, T R_V0)``. Flips of sign only, so a
    converted spec equals a hand-converted one to the bit. Called after the checks, which are all
    invariant under T (the messages then quote the user's own numbers).
    """
    t = _FLU_TO_FRD
    t6 = np.concatenate([t, t])
    for key in ("cg", "cb"):
        ve[key] = t * ve[key]
    lo, hi = t * ve["hull_min"], t * ve["hull_max"]
    ve["hull_min"], ve["hull_max"] = np.minimum(lo, hi), np.maximum(lo, hi)
    ve["inertia_tensor"] = t[:, None] * ve["inertia_tensor"] * t[None, :]
    for key in ("added_mass_matrix", "linear_damping_matrix", "quadratic_damping_matrix"):
        ve[key] = t6[:, None] * ve[key] * t6[None, :]
    lo, hi = ve["pitch_limits"]
    ve["pitch_limits"] = np.array([-hi, -lo])  # a turn about y_left is minus the turn about y_starboard
    for key in ("positions", "directions"):
        if key in th:
            th[key] = th[key] * t[None, :]
    if "tcm" in th:
        th["tcm"] = t6[:, None] * th["tcm"]  # [force; moment] rows: both are vehicle-frame vectors
    ar["mount_translation"] = t * ar["mount_translation"]
    # T Rz(y) Ry(p) Rx(r) = Rz(-y) Ry(-p) Rx(r + pi): T is the turn by pi about x (roll kept in (-pi, pi])
    r, p, y = (float(x) for x in ar["mount_rpy"])
    ar["mount_rpy"] = np.array([r + math.pi if r <= 0 else r - math.pi, -p, -y])


def _thrusters(th: dict) -> Thrusters:
    """The thrusters from positions + directions (their TCM computed) or from a TCM, limits checked."""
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
    return Thrusters(tcm=tcm, u_min=th["u_min"], u_max=th["u_max"], positions=positions, directions=directions)


def _check_arm(ar: dict, urdf_chain: Chain | None) -> None:
    if np.any(ar["joint_lower"] >= ar["joint_upper"]):
        raise SpecError("arm.joint_lower: must be below arm.joint_upper for every joint")
    positive = ("link_mass", "torque_limits", "link_radius") + (("link_volume",) if urdf_chain is None else ())
    for key in positive:
        if np.any(ar[key] <= 0):
            raise SpecError(f"arm.{key}: must be positive, got {ar[key].tolist()}")
    if np.any(ar["joint_damping"] < 0):
        raise SpecError(f"arm.joint_damping: must be non-negative, got {ar['joint_damping'].tolist()}")
    if urdf_chain is None:
        _check_dh_links(ar)


def spec_from_dict(data: dict, source: str = "", base_dir: str | Path | None = None) -> UVMSSpec:
    """Validate a parsed spec mapping and build a :class:`UVMSSpec`.

    ``base_dir``: where a relative ``arm.urdf`` path starts (the spec file's directory; default
    the working directory).
    """
    _check_top_level(data)
    values, urdf_chain, urdf_labels = _read_sections(data, base_dir)
    fl, ve, th, ar = (values[s] for s in ("fluid", "vehicle", "thrusters", "arm"))
    _check_fluid_and_vehicle(fl, ve)
    if data.get("frame", "frd") == "flu":
        _flu_to_frd(ve, th, ar)
    thrusters = _thrusters(th)
    _check_arm(ar, urdf_chain)
    _check_bodies(ve, ar, urdf_chain, urdf_labels)

    return UVMSSpec(
        name=data["name"],
        description=data["description"],
        fluid=Fluid(**fl),
        vehicle=Vehicle(**ve),
        thrusters=thrusters,
        arm=Arm(**ar, urdf_chain=urdf_chain),
        source=source,
    )


def _check_dh_links(ar: dict) -> None:
    """Where a DH arm's links have their CG, CB and inertia (fractions or points), and its base body."""
    if "link_com" in ar:
        if "cg_fraction" in ar:
            raise SpecError("arm.cg_fraction: give either cg_fraction or link_com, not both")
    elif "cg_fraction" not in ar:
        raise SpecError("missing required key 'arm.cg_fraction' (or 'arm.link_com')")
    elif "cb_fraction" not in ar:
        raise SpecError("missing required key 'arm.cb_fraction'")
    for key in ("cg_fraction", "cb_fraction"):
        if key in ar and np.any((ar[key] < 0) | (ar[key] > 1)):
            raise SpecError(f"arm.{key}: fractions must lie in [0, 1], got {ar[key].tolist()}")
    inertias = [(f"link_inertia[{i}]", v) for i, v in enumerate(ar.get("link_inertia", []))]
    base = [k for k in ("base_mass", "base_com", "base_inertia", "base_volume") if k in ar]
    if base and len(base) != 4:
        missing = sorted({"base_mass", "base_com", "base_inertia", "base_volume"} - set(base))[0]
        raise SpecError(f"missing required key 'arm.{missing}' (the base body's four keys go together)")
    if base:
        if ar["base_mass"] < 0 or ar["base_volume"] < 0:
            raise SpecError("arm.base_mass: base_mass and base_volume must be non-negative")
        inertias.append(("base_inertia", ar["base_inertia"]))
    for key, v in inertias:
        check_inertia(_inertia6(v), f"arm.{key}", error=SpecError)  # PSD, A + B >= C (floors: _check_bodies)


def _check_bodies(ve: dict, ar: dict, urdf_chain: Chain | None, urdf_labels: list[str]) -> None:
    """Every inertia a rigid body can have, and arm bodies not vanishingly light or thin against the
    vehicle (:data:`MIN_MASS_RATIO`, :data:`MIN_INERTIA_RATIO`): what MuJoCo would refuse only after
    the models are built, refused here naming the field."""
    check_inertia(ve["inertia_tensor"], "vehicle.inertia", error=SpecError)
    m_floor = MIN_MASS_RATIO * ve["mass"]
    i_floor = MIN_INERTIA_RATIO * ve["mass"] * float(np.min(ve["hull_max"] - ve["hull_min"])) ** 2
    m_note = f"{MIN_MASS_RATIO:g} x vehicle.mass"
    i_note = f"{MIN_INERTIA_RATIO:g} x vehicle.mass x the smallest vehicle.hull extent^2"
    if urdf_chain is None:
        names = [f"arm.link_mass[{i}]" for i in range(ar["link_mass"].shape[0])]
        inertias = None if "link_inertia" not in ar else [_inertia6(v) for v in ar["link_inertia"]]
        base_name, base_mass = "arm.base_mass", ar.get("base_mass", 0.0)
    else:
        names = [f"arm.urdf: {label}" for label in urdf_labels]
        inertias = list(urdf_chain.inertia)
        base_name, base_mass = "arm.urdf: the base body (links fixed to base_link)", urdf_chain.base_mass
    for i, m in enumerate(ar["link_mass"]):
        if m < m_floor:
            raise SpecError(f"{names[i]}: mass {m:.3g} kg is below {m_floor:.3g} kg ({m_note})")
    if 0 < base_mass < m_floor:
        raise SpecError(f"{base_name}: mass {base_mass:.3g} kg is below {m_floor:.3g} kg ({m_note}; 0 is no body)")
    if inertias is not None:
        for i, inertia in enumerate(inertias):
            name = f"arm.link_inertia[{i}]" if urdf_chain is None else f"{names[i]}: inertia"
            check_inertia(inertia, name, floor=i_floor, floor_note=i_note, error=SpecError)
        return
    # DH links without link_inertia are solid cylinders (spheres when short) of link_radius: every
    # principal moment is at least m r^2 / 4 (the cylinder's transverse m (3 r^2 + L^2) / 12).
    for i, (m, r) in enumerate(zip(ar["link_mass"], ar["link_radius"], strict=True)):
        if 0.25 * m * r**2 < i_floor:
            raise SpecError(
                f"arm.link_radius[{i}]: {r:.3g} m makes link {i + 1}'s solid-cylinder inertia nearly singular"
                f" (m r^2 / 4 = {0.25 * m * r**2:.3g} kg m^2 is below {i_floor:.3g}, {i_note})"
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
        base_dir = Path(str(shipped)).parent  # (a spec under data/examples/ finds its URDF beside it)
    else:
        # a regular file of at most MAX_CONFIG_BYTES: /dev/zero or a FIFO is refused at once
        text, source = read_text(path, MAX_CONFIG_BYTES, "spec file", SpecError), str(path)
        base_dir = path.resolve().parent
    return spec_from_dict(parse_toml(text, source, SpecError), source=source, base_dir=base_dir)


# ------------------------------------------------------------------------------ identity
def _canonical(value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        # Absent optional entries (None) are left out, so that a spec's hash does not change when the
        # format gains optional keys.
        # A matrix whose diagonal is a vector field is left out when it is diagonal, for the same reason.
        return {
            f.name: _canonical(getattr(value, f.name))
            for f in dataclasses.fields(value)
            if f.name != "source"
            and getattr(value, f.name) is not None
            and not ("diagonal_of" in f.metadata and value.is_diagonal(f.name))
        }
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
