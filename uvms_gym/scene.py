"""The intervention scene: a vertical valve panel and the seabed, in {I} (NED).

The valve head is the origin of {I}. The panel is the plane x = ``panel_x`` facing -x (the
UVMS works on the x < panel_x side); the seabed is the plane z = ``seabed_z`` (z down).
Clearances are hull-to-plane distances the optimiser must keep.

A scene can also be a TOML file whose ``[scene]`` table holds :class:`Scene`'s fields (missing
ones keep their defaults): a platform of another size needs another panel and seabed, and that
is a file, not code (``--scene FILE``; :func:`load_scene`). Scenes shipped in
``uvms_gym/data/scenes/`` resolve by name (``--scene bluerov2_heavy_alpha5``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from .errors import UserInputError
from .validation import check_scalar, read_toml_table

__all__ = ["Scene", "SceneError", "VALVE_PANEL", "get_scene", "load_scene", "scene_from_dict", "scene_names"]


class SceneError(UserInputError):
    """A scene file or table is malformed; the message names the key."""


@dataclass(frozen=True)
class Scene:
    name: str = "valve_panel"
    panel_x: float = 0.15  # m, panel plane x = panel_x, facing -x
    panel_clearance: float = 0.10  # m, hull points must satisfy x <= panel_x - panel_clearance
    seabed_z: float = 2.0  # m, seabed plane z = seabed_z (below the valve)
    seabed_clearance: float = 0.30  # m, hull points must satisfy z <= seabed_z - seabed_clearance
    arm_hull_clearance: float = 0.05  # m, arm link points kept this far outside the hull box
    panel_half_size: float = 1.5  # m, visual half-width/height of the panel
    # T-bar valve: a stem along the panel normal from the panel to the handle at the origin,
    # a crossbar along y. The hinge axis is the stem (the {I} x axis).
    valve_stem_radius: float = 0.015  # m
    valve_bar_half_length: float = 0.10  # m
    valve_bar_radius: float = 0.012  # m
    valve_friction: float = 0.5  # N m, dry friction (MuJoCo frictionloss) of the hinge
    valve_damping: float = 0.2  # N m s/rad, viscous resistance of the hinge

    def to_dict(self) -> dict:
        """The fields as plain JSON values (what a policy card records)."""
        return asdict(self)


VALVE_PANEL = Scene()

_SCENES = {"valve_panel": VALVE_PANEL}
# Fields that may be any finite number (a plane position); all others are lengths or
# resistances and must be non-negative, the visual sizes positive.
_SIGNED = ("panel_x", "seabed_z")
_POSITIVE = ("panel_half_size", "valve_stem_radius", "valve_bar_half_length", "valve_bar_radius")


def scene_from_dict(data, source: str = "scene") -> Scene:
    """A validated :class:`Scene` from a ``[scene]`` table (missing fields keep their defaults).

    Raises:
        SceneError: an unknown key, a non-string name, a non-number, a non-finite or out-of-range
            value; the message names ``source`` and the key.
    """
    if not isinstance(data, dict):
        raise SceneError(f"{source}: [scene] must be a table, got {type(data).__name__}")
    known = {f.name for f in fields(Scene)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise SceneError(f"{source}: scene.{unknown[0]}: unknown key (expected some of {sorted(known)})")
    values: dict = {}
    for key, value in data.items():
        where = f"{source}: scene.{key}"
        if key == "name":
            if not isinstance(value, str) or not value.strip():
                raise SceneError(f"{where}: expected a non-empty string, got {value!r}")
            values[key] = value
            continue
        lo = -math.inf if key in _SIGNED else 0.0
        try:
            x = check_scalar(value, key, lo=lo)
        except ValueError as exc:
            raise SceneError(f"{source}: scene.{exc}") from None
        if key in _POSITIVE and x <= 0.0:
            raise SceneError(f"{where}: expected a positive number, got {x:g}")
        values[key] = x
    return Scene(**values)


def load_scene(path: str | Path) -> Scene:
    """Read a scene TOML file (a ``[scene]`` table of :class:`Scene`'s fields): a regular file of at
    most ``fileio.MAX_CONFIG_BYTES`` (a FIFO or ``/dev/zero`` is refused before anything is read).

    Raises:
        SceneError: unreadable file, invalid TOML, no ``[scene]`` table, other top-level tables, or
            a bad field (named).
    """
    return scene_from_dict(read_toml_table(path, "scene", "scene", SceneError), str(path))


def _shipped() -> dict[str, Path]:
    """The scene files shipped in ``uvms_gym/data/scenes/`` by stem (one per platform, e.g. the BlueROV2's)."""
    folder = Path(__file__).with_name("data") / "scenes"
    return {p.stem: p for p in sorted(folder.glob("*.toml"))}


def scene_names() -> list[str]:
    """Every scene name :func:`get_scene` resolves: the default and the shipped files."""
    return sorted({*_SCENES, *_shipped()})


def _on_disk(name: str, test) -> bool:
    """``test(Path(name))``, False for a name no path can have (too long, a NUL byte)."""
    try:
        return bool(test(Path(name)))
    except (OSError, ValueError):
        return False


def get_scene(scene: str | Path | Scene | None) -> Scene | None:
    """Resolve a scene name (``"valve_panel"`` or a shipped file's stem, see :func:`scene_names`),
    a TOML path, a :class:`Scene`, or ``None`` (open water)."""
    if scene is None or isinstance(scene, Scene):
        return scene
    if isinstance(scene, Path) or (
        isinstance(scene, str) and (scene.endswith(".toml") or _on_disk(scene, Path.is_file))
    ):
        return load_scene(scene)
    if not isinstance(scene, str):
        raise UserInputError(f"scene: expected a name, a TOML path, a Scene or None, got {type(scene).__name__}")
    if scene in _SCENES:
        return _SCENES[scene]
    shipped = _shipped()
    if scene in shipped:
        return load_scene(shipped[scene])
    if _on_disk(scene, Path.exists):  # a FIFO, a device, a directory: load_scene says it is not a regular file
        return load_scene(scene)
    shown = scene if len(scene) <= 80 else scene[:77] + "..."
    raise UserInputError(f"scene: unknown scene '{shown}' (expected one of {scene_names()}, a TOML file or None)")
