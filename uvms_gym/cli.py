"""The ``uvms-gym`` command line: one entry point, subcommands, ``--json`` for scripts."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .spec import SpecError, UVMSSpec, load_spec

__all__ = ["main"]


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


def _spec_dict(spec: UVMSSpec) -> dict:
    v, a, t = spec.vehicle, spec.arm, spec.thrusters
    return {
        "name": spec.name,
        "source": spec.source,
        "n_joints": spec.n_joints,
        "n_thrusters": spec.n_thrusters,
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


def _reach_configuration(spec: UVMSSpec) -> tuple[np.ndarray, np.ndarray]:
    """A showcase configuration: arm in the vehicle's x-z plane, EE x-axis forward, EE at the valve.

    Not an optimum (that is the NLP's job): it only places the UVMS next to the panel.
    """
    from .models.pinocchio_model import numeric_model

    lo, hi = spec.arm.joint_lower, spec.arm.joint_upper
    q = np.clip(np.zeros(spec.n_joints), lo, hi)
    if spec.n_joints >= 3:
        q[1] = np.clip(1.2854, lo[1], hi[1])
        q[2] = np.clip(np.pi / 2 - q[1], lo[2], hi[2])
    p_V, _ = numeric_model(spec).fk(np.zeros(6), q)
    return np.concatenate([-p_V, np.zeros(3)]), q


def _cmd_spec(args) -> int:
    spec = load_spec(args.spec)
    if args.json:
        print(json.dumps(_spec_dict(spec)))
    else:
        print(spec.summary())
    return 0


def _cmd_demo(args) -> int:
    spec = load_spec(args.spec)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(spec.summary())
    eta, q = _reach_configuration(spec)
    png = out / "uvms_valve_panel.png"
    _render_png(spec, eta, q, png)
    print(
        f"\nsnapshot of the UVMS at the valve panel (eta = {np.round(eta, 3).tolist()}, q = {np.round(q, 3).tolist()})"
    )
    print(f"  written to {png}")
    return 0


def _render_png(spec: UVMSSpec, eta, q, path: Path, camera: str = "overview") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .models.mujoco_model import MujocoModel

    sim = MujocoModel(spec, scene="valve_panel")
    sim.set_state(eta, q)
    try:
        image = sim.render(width=960, height=720, camera=camera)
    except Exception as exc:  # OpenGL/OSMesa missing: say so instead of a C traceback
        raise CLIError(f"offscreen rendering failed ({exc}); install libosmesa6 and set MUJOCO_GL=osmesa") from None
    plt.imsave(path, image)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="uvms-gym", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("spec", help="print the UVMS spec summary")
    p.add_argument("--spec", default="girona500_arm5e", help="shipped spec name or TOML path")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_spec)

    p = sub.add_parser("demo", help="the main job: spec summary and a rendered snapshot")
    p.add_argument("--spec", default="girona500_arm5e", help="shipped spec name or TOML path")
    p.add_argument("--out", default="out/demo", help="output directory")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (CLIError, SpecError, ValueError) as exc:
        print(f"uvms-gym: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
