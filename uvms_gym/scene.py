"""The intervention scene: a vertical valve panel and the seabed, in {I} (NED).

The valve head is the origin of {I}. The panel is the plane x = ``panel_x`` facing -x (the
UVMS works on the x < panel_x side); the seabed is the plane z = ``seabed_z`` (z down).
Clearances are hull-to-plane distances the optimiser must keep.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Scene", "VALVE_PANEL", "get_scene"]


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


VALVE_PANEL = Scene()

_SCENES = {"valve_panel": VALVE_PANEL}


def get_scene(scene: str | Scene | None) -> Scene | None:
    """Resolve a scene name (``"valve_panel"``), a :class:`Scene`, or ``None`` (open water)."""
    if scene is None or isinstance(scene, Scene):
        return scene
    if scene not in _SCENES:
        raise ValueError(f"unknown scene '{scene}' (expected one of {sorted(_SCENES)} or None)")
    return _SCENES[scene]
