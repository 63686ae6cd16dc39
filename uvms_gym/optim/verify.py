"""Independent verification of a hovering configuration with the Pinocchio model.

Nothing here uses the CasADi expressions the solver saw: pose error, attitude, limits,
clearances and actuator use are recomputed from Pinocchio, so a reported ``success`` means the
configuration really holds the wrench (violation <= 1e-6, absolute, in SI whatever the platform's
size). The tolerance per check and unit (:data:`UNITS`):

- 1e-6 m: the EE position (per axis), the panel, seabed, arm-hull and arm-panel clearances;
- 1e-6 rad: the EE orientation (the angle of R_d^T R_E), the vehicle's attitude, the joint limits;
- 1e-6 N: the thrust limits and the force rows of the allocation (wrench box), lam_f >= 0;
- 1e-6 N m: the joint torques and the moment rows of the allocation (wrench box), lam_mu >= 0.

The solvers work on a scaled NLP (:mod:`uvms_gym.optim.scaling`); this check does not: it is the
same absolute test on a 20 kg and a 2 t vehicle.

Once ``uvms-gym build`` has compiled it, the same checks run faster on Pinocchio's C++ library
(:mod:`uvms_gym.optim.fastverify`); the Python checks below are the reference the tests hold it
to, and what runs without it.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field
from operator import sub

import numpy as np
import pinocchio as pin

from ..errors import UserInputError
from ..geometry import rotation_angle
from ..models.pinocchio_model import PinocchioModel
from ..scene import Scene, get_scene
from ..spec import UVMSSpec
from ..statics import box_limits
from ..validation import TOLERANCE, check_vector
from .fastverify import N_OUT, fast_verifier

__all__ = [
    "VerificationReport",
    "VerificationLimits",
    "verify",
    "verify_configuration",
    "verification_limits",
    "has_fast_verifier",
    "TOLERANCE",
    "UNITS",
]

# The SI unit of each violation (the tolerance applies to it in that unit). "N, N m": a check over
# force rows (N) and moment rows (N m) alike, as the allocation and the wrench box.
UNITS: dict[str, str] = {
    "position": "m",
    "orientation": "rad",
    "attitude": "rad",
    "joint_limits": "rad",
    "lam_sign": "N, N m",
    "panel": "m",
    "seabed": "m",
    "arm_hull": "m",
    "arm_panel": "m",
    "joint_torque": "N m",
    "allocation": "N, N m",
    "thrust_limits": "N",
    "wrench_box": "N, N m",
}


@dataclass
class VerificationReport:
    """What an independent recomputation found. ``violations`` are >= 0, each in its SI unit
    (:attr:`units`); :attr:`ok` holds when every one is <= ``tolerance`` in that unit."""

    position_error: float
    orientation_error: float  # rad, angle of R_d^T R_E
    violations: dict[str, float]
    tau: np.ndarray = field(repr=False)  # g + J^T h_e, (6+n,)
    joint_torque: np.ndarray = field(repr=False)
    tolerance: float = TOLERANCE

    @property
    def max_violation(self) -> float:
        return _nanmax(list(self.violations.values()))  # NaN if any check is (max() may skip one)

    @property
    def units(self) -> dict[str, str]:
        """The SI unit of each violation (m, rad, N, N m): the tolerance is per check in that unit."""
        return {name: UNITS.get(name, "SI") for name in self.violations}

    @property
    def tolerance_text(self) -> str:
        """The tolerance stated per unit, e.g. "1e-06 m (position, ...); 1e-06 rad (...)"."""
        by_unit: dict[str, list[str]] = {}
        for name, unit in self.units.items():
            by_unit.setdefault(unit, []).append(name)
        return "; ".join(f"{self.tolerance:g} {unit} ({', '.join(names)})" for unit, names in by_unit.items())

    @property
    def worst(self) -> str:
        name = max(self.violations, key=self.violations.__getitem__)
        return f"{name} = {self.violations[name]:.3g} {UNITS.get(name, 'SI')}"

    @property
    def ok(self) -> bool:
        worst = self.max_violation
        return math.isfinite(worst) and worst <= self.tolerance


@dataclass(frozen=True)
class VerificationLimits:
    """The spec's numbers the checks use, built once per model (bounds as float lists: see :func:`_excess`)."""

    spec: UVMSSpec
    frames: tuple[str, ...]  # DH frames {1}..{n}
    arm_points: np.ndarray  # (2n - 1, n): frame origins -> the points kept off the hull (see of())
    hull_min: np.ndarray  # hull box in {V}
    hull_max: np.ndarray
    hull_min_l: list[float]
    hull_max_l: list[float]
    attitude_lo: list[float]  # [roll, pitch] limits
    attitude_hi: list[float]
    q_lo: list[float]
    q_hi: list[float]
    torque_lo: list[float]
    torque_hi: list[float]
    tcm: np.ndarray
    u_lo: list[float]
    u_hi: list[float]
    wrench_lo: list[float]  # vehicle rows of box_limits
    wrench_hi: list[float]

    @classmethod
    def of(cls, spec: UVMSSpec) -> VerificationLimits:
        veh, arm, thr = spec.vehicle, spec.arm, spec.thrusters
        lo, hi = box_limits(spec)
        # Origins of frames {2}..{n} and midpoints of the links between frames {1}..{n}, as one
        # matrix product (0.5 is a power of two: 0.5 a + 0.5 b rounds exactly as 0.5 (a + b)).
        n = spec.n_joints
        eye = np.eye(n)
        arm_points = np.vstack([eye[1:], 0.5 * (eye[:-1] + eye[1:])])
        return cls(
            spec=spec,
            frames=tuple(f"frame{i}" for i in range(1, n + 1)),
            arm_points=arm_points,
            hull_min=np.array(veh.hull_min, dtype=float),
            hull_max=np.array(veh.hull_max, dtype=float),
            hull_min_l=np.asarray(veh.hull_min, float).tolist(),
            hull_max_l=np.asarray(veh.hull_max, float).tolist(),
            attitude_lo=[float(veh.roll_limits[0]), float(veh.pitch_limits[0])],
            attitude_hi=[float(veh.roll_limits[1]), float(veh.pitch_limits[1])],
            q_lo=np.asarray(arm.joint_lower, float).tolist(),
            q_hi=np.asarray(arm.joint_upper, float).tolist(),
            torque_lo=(-np.asarray(arm.torque_limits, float)).tolist(),
            torque_hi=np.asarray(arm.torque_limits, float).tolist(),
            tcm=np.array(thr.tcm, dtype=float),
            u_lo=np.asarray(thr.u_min, float).tolist(),
            u_hi=np.asarray(thr.u_max, float).tolist(),
            wrench_lo=lo[:6].tolist(),
            wrench_hi=hi[:6].tolist(),
        )


_LIMITS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # this module's cache, per model


def verification_limits(model: PinocchioModel) -> VerificationLimits:
    """The model's :class:`VerificationLimits`, computed once per model (a dict lookup per call)."""
    lim = _LIMITS.get(model)
    if lim is None or lim.spec is not model.spec:
        lim = _LIMITS[model] = VerificationLimits.of(model.spec)
    return lim


def has_fast_verifier(model: PinocchioModel) -> bool:
    """Whether :func:`verify_configuration` runs the C++ kernel for ``model`` (else the Python checks)."""
    return fast_verifier(model, verification_limits(model)) is not None


def _nanmax(values: list[float]) -> float:
    """max() that is NaN when any value is, like np.max (Python's max may skip a NaN)."""
    return math.nan if any(map(math.isnan, values)) else max(values)


def _excess(values: list[float], lo: list[float], hi: list[float]) -> float:
    """Worst bound violation max(0, lo - v, v - hi) over the entries, NaN if an entry is NaN (as np.max).

    Plain float math on lists: numpy's per-call overhead dominates on these few-element vectors.
    """
    worst = max(0.0, *map(sub, lo, values), *map(sub, values, hi))
    if math.isnan(sum(values)) and any(map(math.isnan, values)):  # max() may have skipped it
        return math.nan
    return worst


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
    lim = verification_limits(model)
    eta, q = check_vector(eta, 6, "eta"), check_vector(q, spec.n_joints, "q")
    lam, pose = check_vector(lam, 2, "lam"), check_vector(pose, 6, "pose")
    scene = get_scene(scene)
    if actuators == "allocation":
        if thrust is None:
            raise UserInputError("thrust: the allocation model needs the thrusts to verify")
        thrust = check_vector(thrust, spec.n_thrusters, "thrust")
    fast = fast_verifier(model, lim)
    if fast is not None:  # the same checks on Pinocchio's C++ library (optim/_verify_ext.cpp)
        a_f, a_mu = check_vector(force_axis, 3, "force_axis"), check_vector(moment_axis, 3, "moment_axis")
        limits = None
        if scene is not None:
            limits = (
                scene.panel_x - scene.panel_clearance,
                scene.seabed_z - scene.seabed_clearance,
                scene.arm_hull_clearance,
                scene.panel_x,
            )
        out = fast.run(eta, q, lam, pose, thrust, a_f, a_mu, limits, actuators == "allocation", fix_roll_pitch)
        r = out[:N_OUT].tolist()
        v: dict[str, float] = {
            "position": r[0],
            "orientation": r[1],
            "attitude": r[2],
            "joint_limits": r[3],
            "lam_sign": r[4],
        }
        if scene is not None:
            v |= {"panel": r[5], "seabed": r[6], "arm_hull": r[7], "arm_panel": r[13]}
        v["joint_torque"] = r[8]
        if actuators == "allocation":
            v |= {"allocation": r[9], "thrust_limits": r[10]}
        else:
            v["wrench_box"] = r[11]
        tau = out[N_OUT:].copy()
        return VerificationReport(r[12], r[1], v, tau=tau, joint_torque=tau[6:].copy(), tolerance=tolerance)
    st = model.statics(eta, q, lim.frames if scene is not None else ())
    R_E = st["R"]
    eta_l, lam_l, pose_l = eta.tolist(), lam.tolist(), pose.tolist()
    # Small vectors as Python floats: numpy's per-call overhead dominates at this size.
    dx, dy, dz = map(sub, st["p"].tolist(), pose_l[:3])
    v = {}
    v["position"] = _nanmax([abs(dx), abs(dy), abs(dz)])
    v["orientation"] = rotation_angle(pin.rpy.rpyToMatrix(pose[3:6]).T @ R_E)
    if fix_roll_pitch:
        v["attitude"] = max(abs(eta_l[3]), abs(eta_l[4]))
    else:
        v["attitude"] = _excess(eta_l[3:5], lim.attitude_lo, lim.attitude_hi)
    v["joint_limits"] = _excess(q.tolist(), lim.q_lo, lim.q_hi)
    v["lam_sign"] = max(0.0, -lam_l[0], -lam_l[1])

    if scene is not None:
        R_V = pin.rpy.rpyToMatrix(eta[3:6])
        # Highest hull corner along the panel normal x and the depth z: a linear function peaks
        # over a box at the corner taking, axis by axis, the end with the larger term.
        (a0, a1, a2), _, (c0, c1, c2) = R_V.tolist()
        (l0, l1, l2), (h0, h1, h2) = lim.hull_min_l, lim.hull_max_l
        top_x = max(a0 * l0, a0 * h0) + max(a1 * l1, a1 * h1) + max(a2 * l2, a2 * h2)
        top_z = max(c0 * l0, c0 * h0) + max(c1 * l1, c1 * h1) + max(c2 * l2, c2 * h2)
        v["panel"] = max(0.0, eta_l[0] + top_x - (scene.panel_x - scene.panel_clearance))
        v["seabed"] = max(0.0, eta_l[2] + top_z - (scene.seabed_z - scene.seabed_clearance))
        # Arm points (joint origins, link midpoints) in {I}, then in {V}: rows R_V^T (p - eta_1).
        points = lim.arm_points @ st["frames"]
        local = (points - eta[:3]) @ R_V
        # Offset from the nearest box point: local - hi above, local - lo = -(lo - local) below, 0 inside.
        gap = local - np.minimum(np.maximum(local, lim.hull_min), lim.hull_max)
        # sqrt is monotone; an arm with no points beyond its mount (one joint) has no arm-hull term, as in the NLP
        closest = math.sqrt(min((x * x + y * y + z * z for x, y, z in gap.tolist()), default=math.inf))
        v["arm_hull"] = max(0.0, scene.arm_hull_clearance - closest)
        # The arm and the EE stay on the UVMS side of the panel plane (the EE may touch the handle).
        front = [*points[:, 0].tolist(), float(st["p"][0])]
        v["arm_panel"] = _nanmax([0.0, *(x - scene.panel_x for x in front)])

    # tau = g + J^T h_e with h_e = [lam_f e_f; lam_mu e_mu], e = R_E a (thesis eqs. 3.2, 3.22).
    h_e = (np.array([_unit(force_axis, lam_l[0]), _unit(moment_axis, lam_l[1])]) @ R_E.T).ravel()
    tau = st["g"] + st["J"].T @ h_e
    tau_l = tau.tolist()
    v["joint_torque"] = _excess(tau_l[6:], lim.torque_lo, lim.torque_hi)
    if actuators == "allocation":
        u = thrust
        v["allocation"] = _nanmax(list(map(abs, map(sub, (lim.tcm @ u).tolist(), tau_l[:6]))))
        v["thrust_limits"] = _excess(u.tolist(), lim.u_lo, lim.u_hi)
    else:
        v["wrench_box"] = _excess(tau_l[:6], lim.wrench_lo, lim.wrench_hi)
    return VerificationReport(
        position_error=math.sqrt(dx * dx + dy * dy + dz * dz),
        orientation_error=v["orientation"],
        violations=v,
        tau=tau,
        joint_torque=tau[6:].copy(),
        tolerance=tolerance,
    )


def _unit(axis, scale: float) -> list[float]:
    """``scale`` times the unit vector along ``axis``."""
    a = check_vector(axis, 3, "axis")
    x, y, z = a.tolist()
    norm = math.sqrt(x * x + y * y + z * z)
    if norm == 0.0:  # NaNs, as numpy's 0 / 0 (with its warning)
        return (a / norm * scale).tolist()
    s = scale / norm
    return [x * s, y * s, z * s]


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
