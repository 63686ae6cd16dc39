"""A held-out work-class ROV used only by the tests (not shipped): spec, URDF arm, scene, distribution.

Its numbers are a plausible design unlike every shipped platform (2.45 t, 7 thrusters with asymmetric
limits, full inertia and coupled 6x6 matrices, a 6-joint arm with a continuous wrist roll, a gripper
and a camera as URDF side branches, a tool offset), so a test run on it checks that nothing is keyed
to a shipped spec. Nothing may be tuned to it.
"""

from pathlib import Path

__all__ = ["held_out_spec", "held_out_scene", "held_out_distribution"]

_HERE = Path(__file__).resolve().parent


def held_out_spec() -> Path:
    """The held-out spec's TOML path (its URDF lies beside it)."""
    return _HERE / "heldout_wcrov.toml"


def held_out_scene() -> Path:
    """The held-out platform's scene TOML path."""
    return _HERE / "heldout_wcrov_scene.toml"


def held_out_distribution() -> Path:
    """The held-out platform's task distribution TOML path."""
    return _HERE / "heldout_wcrov_distribution.toml"
