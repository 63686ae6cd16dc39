"""URDF arms: the serial chain between two links of a URDF file, parsed with the standard library.

One subsystem: turning a URDF (``xml.etree``; no meshes are loaded, no ROS needed) into the
numbers of a general revolute chain, which :mod:`uvms_gym.spec` wraps in its arm representation.
The chain runs from ``base_link`` to ``tip_link``:

* revolute and continuous joints on the path become the arm's joints (origin xyz/rpy, axis,
  limits, effort); fixed joints on the path are folded into the transforms;
* every link on the path keeps its inertial (mass, centre of mass, full inertia); a link fixed to
  a moving link is lumped into it (parallel-axis theorem), links fixed to ``base_link`` form the
  base body (fixed to the vehicle);
* every link off the path that hangs below a path link (a gripper's fingers on revolute or
  prismatic joints, a sensor, links below ``tip_link``) is lumped, exactly (mass, centre of mass,
  parallel-axis inertia), into the body of the path link it hangs from, its joints at position
  zero (mimic relations are not followed); :attr:`UrdfChain.lumped` lists them;
* every ``visual`` / ``collision`` / mesh path is ignored.

Errors are :class:`UrdfError` with a one-line message naming the element. The parser is no laxer
than urdfdom's: duplicate link or joint names are refused (the last would silently win), and a
number is a plain decimal (``1_2``, ``nan``, ``inf`` or ``0x1p3``, which Python's ``float`` takes,
are refused). Every number is held to the spec's magnitude bound
(:data:`uvms_gym.validation.MAX_MAGNITUDE`) and every inertia to the triangle inequality.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from .errors import UserInputError
from .validation import MAX_MAGNITUDE, check_inertia

__all__ = ["UrdfError", "UrdfBody", "UrdfChain", "parse_urdf", "origin_transform"]

_MOVING = ("revolute", "continuous")
_KNOWN = ("revolute", "continuous", "fixed", "prismatic", "floating", "planar")
# A decimal number as urdfdom reads one (istream >> double): no digit separators, nan, inf or hex.
_DECIMAL = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


class UrdfError(UserInputError):
    """A URDF is malformed or has no usable chain; the message names the element."""


@dataclass(frozen=True)
class UrdfBody:
    """One rigid body of the chain (a moving link with the links fixed to it, or the base).

    Everything is in the body's frame (the URDF frame of its first link): ``com`` (3,), ``inertia``
    (3, 3) about the CoM; ``links`` names the URDF links it lumps (for the volume table).
    """

    links: tuple[str, ...]
    masses: tuple[float, ...]  # per lumped link, in ``links`` order
    coms: tuple[np.ndarray, ...]  # per lumped link, in the body frame
    mass: float
    com: np.ndarray
    inertia: np.ndarray


@dataclass(frozen=True)
class UrdfChain:
    """The chain base_link -> tip_link: ``origin[i]`` places joint i's frame in the previous body's
    frame (the base's for i = 0), ``tip`` places tip_link's frame in the last moving body's frame."""

    joint_names: tuple[str, ...]
    origin: np.ndarray  # (n, 4, 4)
    axis: np.ndarray  # (n, 3) unit, in the joint frame
    lower: np.ndarray  # (n,)
    upper: np.ndarray  # (n,)
    effort: np.ndarray  # (n,), nan where the URDF gives none
    tip: np.ndarray  # (4, 4)
    base: UrdfBody
    bodies: tuple[UrdfBody, ...]
    lumped: tuple[tuple[str, str], ...] = ()  # (link off the path, the path link it hangs from)


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


def _count(count: int, kind: str = "") -> str:
    return f"a {kind}number" if count == 1 else f"{count} {kind}numbers"


def _numbers(text: str | None, count: int, where: str, default: list[float] | None = None) -> list[float]:
    if text is None:
        if default is None:
            raise UrdfError(f"{where}: missing")
        return list(default)
    parts = text.split()
    bad = next((v for v in parts if not _DECIMAL.fullmatch(v)), None)
    if bad is not None:
        raise UrdfError(f"{where}: expected {_count(count)}, got {text!r} ({bad!r} is not a decimal number)")
    values = [float(v) for v in parts]
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise UrdfError(f"{where}: expected {_count(count, 'finite ')}, got {text!r}")
    if any(abs(v) > MAX_MAGNITUDE for v in values):
        # the spec's own bound: a URDF length or mass of 1e8 overflows the models just as a TOML one does
        raise UrdfError(f"{where}: magnitude above {MAX_MAGNITUDE:g} (SI units) in {text!r}")
    return values


def origin_transform(element: ET.Element | None, where: str) -> np.ndarray:
    """The 4x4 transform of an ``<origin xyz rpy>`` element (identity when absent); R = Rz Ry Rx."""
    T = np.eye(4)
    if element is None:
        return T
    xyz = _numbers(element.get("xyz"), 3, f"{where}.origin.xyz", [0.0, 0.0, 0.0])
    rpy = _numbers(element.get("rpy"), 3, f"{where}.origin.rpy", [0.0, 0.0, 0.0])
    T[:3, :3] = _rpy(*rpy)
    T[:3, 3] = xyz
    return T


def _inertial(link: ET.Element, name: str) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, CoM, inertia about the CoM) of a link in its own frame; zeros without ``<inertial>``."""
    inertial = link.find("inertial")
    if inertial is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    where = f"link '{name}'.inertial"
    mass_el = inertial.find("mass")
    if mass_el is None:
        raise UrdfError(f"{where}: missing <mass>")
    (mass,) = _numbers(mass_el.get("value"), 1, f"{where}.mass.value")
    if mass < 0:
        raise UrdfError(f"{where}.mass: must be non-negative, got {mass}")
    T = origin_transform(inertial.find("origin"), where)
    I_el = inertial.find("inertia")
    if I_el is None:
        raise UrdfError(f"{where}: missing <inertia>")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    v = {k: _numbers(I_el.get(k), 1, f"{where}.inertia.{k}", [0.0])[0] for k in keys}
    local = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]])
    check_inertia(local, f"{where}.inertia", error=UrdfError)  # PSD and A + B >= C; zero is a point mass
    R = T[:3, :3]
    return mass, T[:3, 3].copy(), R @ local @ R.T


def _lump(parts: list[tuple[str, float, np.ndarray, np.ndarray]]) -> UrdfBody:
    """One body from (link, mass, CoM, inertia about its CoM), all in the body frame."""
    masses = [m for _, m, _, _ in parts]
    total = float(sum(masses))
    if total > 0:
        com = sum(m * c for _, m, c, _ in parts) / total
    else:
        com = np.zeros(3)
    inertia = np.zeros((3, 3))
    for _, m, c, inert in parts:
        d = c - com
        inertia += inert + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return UrdfBody(
        links=tuple(n for n, _, _, _ in parts),
        masses=tuple(float(m) for m in masses),
        coms=tuple(np.asarray(c, float) for _, _, c, _ in parts),
        mass=total,
        com=np.asarray(com, float),
        inertia=inertia,
    )


def _index(root: ET.Element, source: str) -> tuple[dict[str, ET.Element], dict[str, ET.Element]]:
    """The links by name, and each child link's parent joint (duplicate names refused)."""
    links = {}
    for link in root.findall("link"):
        name = link.get("name")
        if not name:
            raise UrdfError(f"{source}: a <link> without a name")
        if name in links:
            raise UrdfError(f"link '{name}': two <link>s named '{name}' in {source} (a link name must be unique)")
        links[name] = link
    parent_joint: dict[str, ET.Element] = {}
    joint_names: set[str] = set()
    for joint in root.findall("joint"):
        name = joint.get("name") or "?"
        if joint.get("name"):
            if name in joint_names:
                raise UrdfError(
                    f"joint '{name}': two <joint>s named '{name}' in {source} (a joint name must be unique)"
                )
            joint_names.add(name)
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise UrdfError(f"joint '{name}': needs <parent link=...> and <child link=...>")
        parent_joint[child.get("link")] = joint
    return links, parent_joint


def _path(
    links: dict[str, ET.Element], parent_joint: dict[str, ET.Element], base_link: str, tip_link: str, source: str
) -> list[ET.Element]:
    """The joints from base_link to tip_link."""
    for key, link_name in (("base_link", base_link), ("tip_link", tip_link)):
        if link_name not in links:
            raise UrdfError(f"{key}: no link named '{link_name}' in {source}")
    path: list[ET.Element] = []
    current = tip_link
    while current != base_link:
        joint = parent_joint.get(current)
        if joint is None:
            raise UrdfError(f"tip_link: link '{tip_link}' is not below base_link '{base_link}' in {source}")
        path.append(joint)
        current = joint.find("parent").get("link")
        if len(path) > len(links):
            raise UrdfError(f"{source}: the joints form a loop")
    path.reverse()
    return path


def _check_joint_type(joint: ET.Element, jname: str, jtype: str | None) -> None:
    if jtype not in _KNOWN:
        raise UrdfError(f"joint '{jname}': unknown type {jtype!r}")
    if jtype not in _MOVING and jtype != "fixed":
        raise UrdfError(f"joint '{jname}': a {jtype} joint between base_link and tip_link is not supported")
    if jtype in _MOVING and joint.find("mimic") is not None:
        raise UrdfError(f"joint '{jname}': a mimic joint between base_link and tip_link is not supported")


def _joint_axis(joint: ET.Element, jname: str) -> np.ndarray:
    """The unit axis of a moving joint (x when the URDF gives none)."""
    axis_el = joint.find("axis")
    axis = np.array(
        _numbers(None if axis_el is None else axis_el.get("xyz"), 3, f"joint '{jname}'.axis.xyz", [1.0, 0.0, 0.0])
    )
    norm = float(np.linalg.norm(axis))
    if norm < 1e-12:
        raise UrdfError(f"joint '{jname}'.axis.xyz: zero-length axis")
    return axis / norm


def _joint_limits(joint: ET.Element, jname: str, jtype: str) -> tuple[float, float, float]:
    """(lower, upper, effort) of a moving joint: +-pi for a continuous one, effort nan when not given."""
    limit = joint.find("limit")
    if jtype == "revolute" and limit is None:
        raise UrdfError(f"joint '{jname}': a revolute joint needs <limit>")
    lo, hi = -math.pi, math.pi
    eff = math.nan
    if limit is not None:
        if jtype == "revolute":
            lo = _numbers(limit.get("lower"), 1, f"joint '{jname}'.limit.lower", [0.0])[0]
            hi = _numbers(limit.get("upper"), 1, f"joint '{jname}'.limit.upper", [0.0])[0]
        if limit.get("effort") is not None:
            eff = _numbers(limit.get("effort"), 1, f"joint '{jname}'.limit.effort")[0]
    return lo, hi, eff


def parse_urdf(text: str, base_link: str, tip_link: str, source: str = "urdf") -> UrdfChain:
    """Parse the chain base_link -> tip_link of a URDF document (see the module docstring).

    Raises:
        UrdfError: not XML / not a ``<robot>``, an unknown link, no path between the links, a
            prismatic or floating joint on the path, a malformed number, or no revolute joint.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise UrdfError(f"{source}: not valid XML: {exc}") from None
    if root.tag != "robot":
        raise UrdfError(f"{source}: root element is <{root.tag}>, expected <robot>")
    links, parent_joint = _index(root, source)
    path = _path(links, parent_joint, base_link, tip_link, source)

    names, origins, axes, lower, upper, effort = [], [], [], [], [], []
    acc = np.eye(4)  # the current body's frame -> the frame being walked
    base_parts: list = []
    body_parts: list[list] = []
    parts = base_parts
    placed: dict[str, tuple[list, np.ndarray]] = {}  # path link -> (its body's parts, its frame in the body)

    def add_link(name: str, T: np.ndarray, into: list | None = None) -> None:
        m, c, inert = _inertial(links[name], name)
        R = T[:3, :3]
        (parts if into is None else into).append((name, m, R @ c + T[:3, 3], R @ inert @ R.T))
        if into is None:
            placed[name] = (parts, T)

    add_link(base_link, acc)
    for joint in path:
        jname, jtype = joint.get("name") or "?", joint.get("type")
        _check_joint_type(joint, jname, jtype)
        T = acc @ origin_transform(joint.find("origin"), f"joint '{jname}'")
        child = joint.find("child").get("link")
        if jtype == "fixed":
            acc = T
            add_link(child, acc)
            continue
        axis = _joint_axis(joint, jname)
        lo, hi, eff = _joint_limits(joint, jname, jtype)
        names.append(jname)
        origins.append(T)
        axes.append(axis)
        lower.append(lo)
        upper.append(hi)
        effort.append(eff)
        parts = []
        body_parts.append(parts)
        acc = np.eye(4)
        add_link(child, acc)
    if not names:
        raise UrdfError(f"{source}: no revolute joint between base_link '{base_link}' and tip_link '{tip_link}'")
    lumped = _lump_branches(placed, links, parent_joint, add_link)
    return UrdfChain(
        joint_names=tuple(names),
        origin=np.array(origins),
        axis=np.array(axes),
        lower=np.array(lower),
        upper=np.array(upper),
        effort=np.array(effort),
        tip=acc,
        base=_lump(base_parts),
        bodies=tuple(_lump(p) for p in body_parts),
        lumped=tuple(lumped),
    )


def _lump_branches(
    placed: dict[str, tuple[list, np.ndarray]],
    links: dict[str, ET.Element],
    parent_joint: dict[str, ET.Element],
    add_link,
) -> list:
    """Add every link hanging below a path link but off the path to that path link's body parts.

    ``placed``: each path link's (body parts, frame in the body frame); ``add_link(name, T, into)``
    appends a link at T (body frame) to the parts ``into``. Joints are taken at position zero: the
    child frame is the joint's origin. Returns (lumped link, path link it hangs from), depth first.
    """
    children: dict[str, list[ET.Element]] = {}
    for joint in parent_joint.values():
        children.setdefault(joint.find("parent").get("link"), []).append(joint)
    lumped: list[tuple[str, str]] = []
    seen = set(placed)
    for path_link, (into, T_link) in list(placed.items()):
        stack = [(joint, T_link) for joint in reversed(children.get(path_link, []))]
        while stack:
            joint, T_parent = stack.pop()
            child = joint.find("child").get("link")
            if child in seen:  # the path's own next link (or a link already lumped)
                continue
            seen.add(child)
            jname, jtype = joint.get("name") or "?", joint.get("type")
            if jtype not in _KNOWN:
                raise UrdfError(f"joint '{jname}': unknown type {jtype!r}")
            T = T_parent @ origin_transform(joint.find("origin"), f"joint '{jname}'")
            if child not in links:
                raise UrdfError(f"joint '{jname}': its child '{child}' is not a <link> of the file")
            add_link(child, T, into)
            lumped.append((child, path_link))
            stack.extend((j, T) for j in reversed(children.get(child, [])))
    return lumped
