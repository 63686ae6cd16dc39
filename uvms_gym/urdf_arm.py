"""The URDF arm of a spec: an ``[arm]`` table that names a URDF file, turned into the spec's arm keys.

A spec's arm is either DH rows with link tables, or a URDF file (``urdf``, ``base_link``,
``tip_link``) with the keys URDF has no word for (mount, end effector, damping, a ``link_volume``
table keyed by link name) and, optionally, joint limits, torque limits and link radii that
override the file's. :func:`urdf_arm` reads the file (:mod:`uvms_gym.fileio`: a regular file of at
most ``MAX_CONFIG_BYTES``), parses the chain (:func:`uvms_gym.urdf.parse_urdf`) and returns the
arm's spec keys, the fields of its :class:`uvms_gym.spec.Chain` and a label per moving body.

Links off the base-to-tip path (a gripper's fingers, sensors, links below the tip) are lumped into
the body they hang from (:func:`uvms_gym.urdf.parse_urdf`), and a link with mass that
``[arm.link_volume]`` leaves out displaces nothing; each is said in one line on stderr
(``uvms-gym: ...``, once per process and message), as the package's other notices are.

It sits below :mod:`uvms_gym.spec`, which passes it the spec's own entry check and error class, so
a URDF arm's entries are held to the same rules and messages as a DH arm's.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .fileio import MAX_CONFIG_BYTES, read_text
from .urdf import UrdfBody, UrdfChain, UrdfError, parse_urdf

__all__ = ["URDF_KEYS", "UrdfArm", "is_urdf_arm", "urdf_arm"]

# These keys make an [arm] table a URDF arm: they replace the DH rows and the link tables.
URDF_KEYS = frozenset({"urdf", "base_link", "tip_link"})
_URDF_ARM: dict[str, tuple] = {
    "mount_translation": (3,),
    "mount_rpy": (3,),
    "ee_translation": (3,),
    "ee_rpy": (3,),
    "joint_lower": ("n",),
    "joint_upper": ("n",),
    "torque_limits": ("n",),
    "link_radius": ("n",),
    "joint_damping": ("n",),
}
_URDF_OPTIONAL = {"joint_lower", "joint_upper", "torque_limits", "link_radius"}
_DEFAULT_LINK_RADIUS = 0.03  # m, visual capsules of a URDF arm without link_radius

_NOTICED: set[str] = set()  # the notices this process has printed (a spec loaded again says nothing new)

# The spec's check of one entry: (section, key, value, shape, dims) -> the checked array.
EntryCheck = Callable[[str, str, object, tuple, dict], np.ndarray]


class UrdfArm(NamedTuple):
    """A URDF arm: its spec keys (``values``), the keyword arguments of its chain (``chain``), and a
    label per moving body for the messages of the spec's body checks (``labels``)."""

    values: dict
    chain: dict
    labels: list[str]


def is_urdf_arm(table: dict) -> bool:
    """Whether the ``[arm]`` table ``table`` names a URDF file (else it is a DH arm)."""
    return bool(URDF_KEYS & set(table))


def _check_keys(table: dict, error: type[ValueError]) -> None:
    for key in table:
        if key not in _URDF_ARM and key not in URDF_KEYS and key != "link_volume":
            raise error(
                f"unknown key 'arm.{key}' for a URDF arm (expected one of {sorted([*_URDF_ARM, *URDF_KEYS, 'link_volume'])})"
            )
    for key in sorted(URDF_KEYS):
        if key not in table:
            raise error(f"missing required key 'arm.{key}' (a URDF arm needs urdf, base_link and tip_link)")
    for key in URDF_KEYS:
        if not isinstance(table[key], str) or not table[key]:
            raise error(f"arm.{key}: expected a non-empty string, got {table[key]!r}")


def _parse(table: dict, base_dir: Path | None, error: type[ValueError]) -> UrdfChain:
    """The chain of the URDF file ``arm.urdf`` names (relative to ``base_dir``, else the working directory)."""
    path = Path(table["urdf"])
    if not path.is_absolute():
        path = (base_dir if base_dir is not None else Path.cwd()) / path
    try:
        text = read_text(path, MAX_CONFIG_BYTES, "URDF file", error)
    except error as exc:
        raise error(f"arm.urdf: {exc}") from None
    try:
        return parse_urdf(text, table["base_link"], table["tip_link"], source=path.name)
    except UrdfError as exc:
        raise error(f"arm.urdf: {exc}") from None


def _arm_values(table: dict, parsed: UrdfChain, as_array: EntryCheck, error: type[ValueError]) -> dict:
    """The arm's spec keys from the table, the missing optional ones from the URDF."""
    n = len(parsed.joint_names)
    dims = {"n": n}
    ar: dict = {}
    for key, shape in _URDF_ARM.items():
        if key in table:
            arr = as_array("arm", key, table[key], shape, dims)
            ar[key] = arr
        elif key not in _URDF_OPTIONAL:
            raise error(f"missing required key 'arm.{key}'")
    ar.setdefault("joint_lower", parsed.lower.copy())
    ar.setdefault("joint_upper", parsed.upper.copy())
    ar.setdefault("link_radius", np.full(n, _DEFAULT_LINK_RADIUS))
    if "torque_limits" not in ar:
        missing = [parsed.joint_names[i] for i in range(n) if not parsed.effort[i] > 0]
        if missing:
            raise error(f"arm.torque_limits: missing, and the URDF gives no positive effort for joint '{missing[0]}'")
        ar["torque_limits"] = parsed.effort.copy()
    return ar


def _body_volume(
    body: UrdfBody, volumes: dict, as_array: EntryCheck, error: type[ValueError]
) -> tuple[float, np.ndarray]:
    """The volume a body displaces and its centre of buoyancy (each link's CB at its CoM: URDF has no buoyancy)."""
    total, moment = 0.0, np.zeros(3)
    for name, com in zip(body.links, body.coms, strict=True):
        if name not in volumes:  # no volume: 0 (_notices said so for the links with mass)
            continue
        vol = float(as_array("arm", f"link_volume.{name}", volumes[name], (), {}))
        if vol < 0:
            raise error(f"arm.link_volume.{name}: must be non-negative, got {vol}")
        total += vol
        moment += vol * com
    return total, (moment / total if total > 0 else body.com.copy())


def _notice(message: str) -> None:
    """``uvms-gym: message`` on stderr, once per process (the package's notice convention)."""
    if message not in _NOTICED:
        _NOTICED.add(message)
        print(f"uvms-gym: {message}", file=sys.stderr, flush=True)


def _check_volume_table(volumes, parsed: UrdfChain, error: type[ValueError]) -> list[tuple[str, float]]:
    """The (link, mass) of the links with mass the table leaves out (unknown links refused)."""
    if not isinstance(volumes, dict):
        raise error("arm.link_volume: a URDF arm takes a table keyed by link name ([arm.link_volume])")
    bodies = (parsed.base, *parsed.bodies)
    known = {name for body in bodies for name in body.links}
    for name in volumes:
        if name not in known:
            raise error(
                f"arm.link_volume.{name}: no such link in the arm (the links from base_link to tip_link"
                " and those hanging below them)"
            )
    return [
        (name, mass)
        for body in bodies
        for name, mass in zip(body.links, body.masses, strict=True)
        if mass > 0 and name not in volumes
    ]


def _notices(parsed: UrdfChain, missing: list[tuple[str, float]], source: str) -> None:
    """One line for what was lumped into what, one for the links that displace nothing."""
    if parsed.lumped:
        into: dict[str, list[str]] = {}
        for link, path_link in parsed.lumped:
            into.setdefault(path_link, []).append(f"'{link}'")
        listed = "; ".join(f"{', '.join(links)} into '{path_link}'" for path_link, links in into.items())
        _notice(f"arm.urdf ({source}): lumped the links off the base-to-tip path, joints at zero: {listed}")
    if missing:
        listed = ", ".join(f"'{name}' ({mass:g} kg)" for name, mass in missing)
        _notice(f"arm.link_volume ({source}): no volume for {listed}: taken as 0 m^3 (no buoyancy)")


def urdf_arm(table: dict, base_dir: Path | None, as_array: EntryCheck, error: type[ValueError]) -> UrdfArm:
    """The ``[arm]`` table of a URDF arm: its spec keys, its chain's fields and a label per moving body.

    ``as_array``: the spec's check of one entry (its messages name the key); ``error``: the spec's
    error class, raised naming the key for everything else.
    """
    _check_keys(table, error)
    parsed = _parse(table, base_dir, error)
    ar = _arm_values(table, parsed, as_array, error)
    volumes = table.get("link_volume", {})
    _notices(parsed, _check_volume_table(volumes, parsed, error), Path(table["urdf"]).name)
    masses, vols, cobs = [], [], []
    for i, body in enumerate(parsed.bodies):
        if body.mass <= 0:
            raise error(f"arm.urdf: link '{body.links[0]}' (moved by joint '{parsed.joint_names[i]}') has no mass")
        v, c = _body_volume(body, volumes, as_array, error)
        masses.append(body.mass)
        vols.append(v)
        cobs.append(c)
    base_v, base_c = _body_volume(parsed.base, volumes, as_array, error)
    ar["link_mass"], ar["link_volume"] = np.array(masses), np.array(vols)
    chain = {
        "origin0": parsed.origin[0].copy(),
        "axis": parsed.axis.copy(),
        "offset": np.zeros(len(parsed.joint_names)),
        "after": np.array([*parsed.origin[1:], parsed.tip]),
        "com": np.array([b.com for b in parsed.bodies]),
        "cob": np.array(cobs),
        "inertia": np.array([b.inertia for b in parsed.bodies]),
        "base_mass": parsed.base.mass,
        "base_com": parsed.base.com.copy(),
        "base_inertia": parsed.base.inertia.copy(),
        "base_volume": base_v,
        "base_cob": base_c,
        "joint_names": parsed.joint_names,
    }
    labels = [
        f"link '{b.links[0]}' (moved by joint '{j}')" for b, j in zip(parsed.bodies, parsed.joint_names, strict=True)
    ]
    return UrdfArm(ar, chain, labels)
