"""Independent verification of a hovering configuration with the Pinocchio model.

Nothing here uses the CasADi expressions the solver saw: pose error, attitude, limits,
clearances and actuator use are recomputed from Pinocchio, so a reported ``success`` means the
configuration really holds the wrench (violation <= 1e-6, absolute SI units).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..geometry import so3_log
from ..models._checks import check_vector
from ..models.pinocchio_model import PinocchioModel
from ..scene import Scene, get_scene
from ..spec import UVMSSpec
from ..statics import box_limits, wrench_map

__all__ = ["VerificationReport", "verify", "verify_configuration", "hull_reach_bound", "TOLERANCE"]

TOLERANCE = 1e-6


def hull_reach_bound(spec: UVMSSpec, fix_roll_pitch: bool) -> float:
    """Upper bound of a hull point's depth below the vehicle origin (for the linear seabed row).

    Upright, it is the hull's lowest face; with free roll/pitch, the farthest corner.
    """
    if fix_roll_pitch:
        return float(spec.vehicle.hull_max[2])
    return float(np.max(np.linalg.norm(spec.vehicle.hull_corners, axis=1)))


@dataclass
class VerificationReport:
    """What an independent recomputation found. ``violations`` are >= 0, in SI units."""

    position_error: float
    orientation_error: float  # rad, angle of R_d^T R_E
    violations: dict[str, float]
    tau: np.ndarray = field(repr=False)  # g + J^T h_e, (6+n,)
    joint_torque: np.ndarray = field(repr=False)
    tolerance: float = TOLERANCE

    @property
    def max_violation(self) -> float:
        return max(self.violations.values())

    @property
    def worst(self) -> str:
        name = max(self.violations, key=self.violations.get)
        return f"{name} = {self.violations[name]:.3g}"

    @property
    def ok(self) -> bool:
        return bool(np.isfinite(self.max_violation) and self.max_violation <= self.tolerance)


def _excess(value, lo, hi) -> float:
    value = np.atleast_1d(value)
    return float(np.max(np.maximum(0.0, np.maximum(lo - value, value - hi)), initial=0.0))


def _box_distance(p, lo, hi) -> float:
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(lo - p, p - hi))))


def verify_configuration(
    model: PinocchioModel,
    eta,
    q,
    lam,
    pose,
    thrust=None,
    actuators: str = "allocation",
    scene: str | Scene | None = "valve_panel",
    force_axis=(1.0, 0.0, 0.0),
    moment_axis=(1.0, 0.0, 0.0),
    fix_roll_pitch: bool = True,
    tolerance: float = TOLERANCE,
) -> VerificationReport:
    """Recompute every constraint of the hovering NLP at (eta, q, lam[, thrust])."""
    spec = model.spec
    n = spec.n_joints
    eta, q = check_vector(eta, 6, "eta"), check_vector(q, n, "q")
    lam, pose = check_vector(lam, 2, "lam"), check_vector(pose, 6, "pose")
    scene = get_scene(scene)
    frames = tuple(f"frame{i}" for i in range(n + 1)) if scene is not None else ()
    st = model.statics(eta, q, frames)
    p_E, R_E = st["p"], st["R"]
    R_d = pin.rpy.rpyToMatrix(pose[3:6])
    v: dict[str, float] = {}
    v["position"] = float(np.max(np.abs(p_E - pose[:3])))
    v["orientation"] = float(np.linalg.norm(so3_log(R_d.T @ R_E)))
    veh = spec.vehicle
    if fix_roll_pitch:
        v["attitude"] = float(np.max(np.abs(eta[3:5])))
    else:
        v["attitude"] = max(_excess(eta[3], *veh.roll_limits), _excess(eta[4], *veh.pitch_limits))
    v["joint_limits"] = _excess(q, spec.arm.joint_lower, spec.arm.joint_upper)
    v["lam_sign"] = float(np.max(np.maximum(0.0, -lam)))

    if scene is not None:
        R_V = pin.rpy.rpyToMatrix(eta[3:6])
        corners = eta[:3] + veh.hull_corners @ R_V.T
        v["panel"] = float(np.max(np.maximum(0.0, corners[:, 0] - (scene.panel_x - scene.panel_clearance))))
        v["seabed"] = float(np.max(np.maximum(0.0, corners[:, 2] - (scene.seabed_z - scene.seabed_clearance))))
        origins = st["frames"]
        pts = list(origins[2:]) + [0.5 * (origins[i] + origins[i + 1]) for i in range(1, n)]
        dists = [_box_distance(R_V.T @ (pt - eta[:3]), veh.hull_min, veh.hull_max) for pt in pts]
        v["arm_hull"] = float(max(0.0, scene.arm_hull_clearance - min(dists)))

    g = st["g"]
    E = wrench_map(st["J"], R_E, _unit(force_axis), _unit(moment_axis))
    tau = g + E @ lam  # thesis eq. 3.2 with h_e = [lam_f e_f; lam_mu e_mu]
    t = spec.arm.torque_limits
    v["joint_torque"] = _excess(tau[6:], -t, t)
    if actuators == "allocation":
        if thrust is None:
            raise ValueError("thrust: the allocation model needs the thrusts to verify")
        u = check_vector(thrust, spec.n_thrusters, "thrust")
        v["allocation"] = float(np.max(np.abs(spec.thrusters.tcm @ u - tau[:6])))
        v["thrust_limits"] = _excess(u, spec.thrusters.u_min, spec.thrusters.u_max)
    else:
        lo, hi = box_limits(spec)
        v["wrench_box"] = _excess(tau[:6], lo[:6], hi[:6])
    return VerificationReport(
        position_error=float(np.linalg.norm(p_E - pose[:3])),
        orientation_error=v["orientation"],
        violations=v,
        tau=tau,
        joint_torque=tau[6:].copy(),
        tolerance=tolerance,
    )


def _unit(axis) -> np.ndarray:
    a = check_vector(axis, 3, "axis")
    return a / np.linalg.norm(a)


def verify(
    spec: UVMSSpec,
    solution,
    pose,
    actuators: str = "allocation",
    scene: str | Scene | None = "valve_panel",
    force_axis=(1.0, 0.0, 0.0),
    moment_axis=(1.0, 0.0, 0.0),
    fix_roll_pitch: bool = True,
) -> VerificationReport:
    """Verify a :class:`~uvms_gym.optim.Solution` (or anything with eta, q, lam, thrust) at ``pose``."""
    return verify_configuration(
        PinocchioModel(spec),
        solution.eta,
        solution.q,
        solution.lam,
        pose,
        thrust=getattr(solution, "thrust", None),
        actuators=actuators,
        scene=scene,
        force_axis=force_axis,
        moment_axis=moment_axis,
        fix_roll_pitch=fix_roll_pitch,
    )
