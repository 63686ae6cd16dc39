"""Grasp configurations to compare in the closed loop, and the moment each is predicted to hold.

* ``optimal``: the hovering NLP's configuration for the grasp pose (policy-seeded exact solve of
  :class:`~uvms_gym.optim.HoverProblem`, roll = pitch = 0, moment weight ``w``, 1 by default).
* ``nominal``: what one would do without the optimiser. The vehicle is level and faces the panel
  with its yaw equal to the EE yaw; the joints come from inverse kinematics for the same EE pose:
  the EE orientation is matched exactly and, of the joint angles that do it, those closest to the
  middle of the joint ranges are taken (the position then fixes the vehicle's position).

``predicted_margin`` is the largest moment about the moment axis (the valve axis at the grasp,
N m) that a configuration holds statically, from the fixed-configuration LP of
:func:`uvms_gym.statics.max_wrench` at w = 1 (any push lam_f >= 0 along the force axis may help
balance it). Two attitude assumptions are reported:

* ``level``: roll = pitch = 0, as in the NLP. The unactuated roll row must then balance exactly.
* ``free``: roll and pitch may settle anywhere within the spec's limits; at each attitude the
  joints and the vehicle position are re-solved (same IK rule, nearest to the level joints) so
  that the EE keeps its pose, and the best attitude is kept (grid search, then Nelder-Mead).

The Girona500's roll is passive (no thruster acts on it) while the controller holds pitch, so the
free prediction, not the level one, is what a vehicle hanging on its buoyancy restoring moment
can reach; the level prediction is what holds without any roll excursion.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from ..errors import UserInputError
from ..geometry import rpy_to_matrix, so3_log
from ..models.pinocchio_model import PinocchioModel
from ..optim.problem import HoverProblem
from ..spec import UVMSSpec
from ..statics import max_wrench

__all__ = [
    "CONFIGURATIONS",
    "GraspConfiguration",
    "GraspPoseError",
    "grasp_configuration",
    "ik_configuration",
    "predicted_margins",
]

CONFIGURATIONS = ("optimal", "nominal")


class GraspPoseError(UserInputError, RuntimeError):
    """No configuration of the asked kind exists for the spec at the grasp pose.

    A ValueError (the spec is what cannot do it: ``uvms-gym`` reports one line and exits 2), and a
    RuntimeError, which this failure raised before.
    """


def _pose_text(pose) -> str:
    return "[" + ", ".join(f"{float(v):g}" for v in pose) + "]"


@dataclass(frozen=True)
class GraspConfiguration:
    """A configuration for the grasp pose and its predicted holding moment."""

    name: str
    eta: np.ndarray
    q: np.ndarray
    lam: np.ndarray  # the LP's [lam_f, lam_mu] at the level attitude (the feed-forward of the plan)
    predicted_margin: float  # N m, level attitude (roll = pitch = 0)
    predicted_margin_free: float  # N m, roll and pitch free within limits
    free_attitude: np.ndarray  # (2,) [roll, pitch] of the free prediction's best attitude
    lam_free: np.ndarray  # the LP's [lam_f, lam_mu] at that attitude
    start: str = ""  # optimal: the NLP start used ("policy", or "cold" when the policy could not be loaded)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "eta": self.eta.tolist(),
            "q": self.q.tolist(),
            "lam": self.lam.tolist(),
            "predicted_margin": self.predicted_margin,
            "predicted_margin_free": self.predicted_margin_free,
            "free_attitude": self.free_attitude.tolist(),
            "lam_free": self.lam_free.tolist(),
            "start": self.start,
        }


def ik_configuration(
    model: PinocchioModel, pose, roll: float, pitch: float, yaw: float, q_ref: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """(eta, q) with the given vehicle attitude and the EE at ``pose``; q nearest ``q_ref`` (None if unreachable)."""
    spec = model.spec
    pose = np.asarray(pose, float)
    R_d = rpy_to_matrix(pose[3:6])
    att = np.array([0.0, 0.0, 0.0, roll, pitch, yaw])
    lo, hi = spec.arm.joint_lower, spec.arm.joint_upper

    def orient(q):
        return so3_log(R_d.T @ model.fk(att, q)[1])

    best = None
    for q0 in (q_ref, 0.5 * (lo + hi)):
        res = minimize(
            lambda q: float(np.sum((q - q_ref) ** 2)),
            np.clip(q0, lo, hi),
            method="SLSQP",
            bounds=list(zip(lo, hi, strict=True)),
            constraints=[{"type": "eq", "fun": orient}],
            options={"ftol": 1e-12, "maxiter": 200},
        )
        q = np.clip(res.x, lo, hi)
        if np.abs(orient(q)).max() < 1e-8 and (best is None or res.fun < best[1]):
            best = (q, res.fun)
    if best is None:
        return None
    q = best[0]
    p_E, _ = model.fk(att, q)
    eta = att.copy()
    eta[:3] = pose[:3] - p_E
    return eta, q


def _margin(model: PinocchioModel, eta, q, axes) -> tuple[float, np.ndarray]:
    """The LP's largest moment (w = 1) at a fixed configuration; -1 where it cannot even hold lam = 0."""
    fw = max_wrench(model, eta, q, w=1.0, force_axis=axes[0], moment_axis=axes[1])
    return (float(fw.lam[1]), fw.lam) if fw.feasible else (-1.0, np.zeros(2))


def predicted_margins(
    model: PinocchioModel, pose, eta, q, axes=((1.0, 0.0, 0.0), (1.0, 0.0, 0.0)), grid=(21, 3)
) -> tuple[float, np.ndarray, float, np.ndarray, np.ndarray]:
    """(level margin, its lam, free margin, its [roll, pitch], its lam) for the configuration (eta, q) at ``pose``.

    At a fixed attitude the unactuated roll row is an equality that pins the moment to the restoring
    roll moment, so the free margin lives on a ridge of the (roll, pitch) plane: a grid search finds
    it, a pattern search with shrinking steps sharpens it (infeasible attitudes count as -1).
    """
    spec = model.spec
    level = np.array(eta, float)
    level[3:5] = 0.0
    m_level, lam = _margin(model, level, q, axes)
    (r0, r1), (p0, p1) = spec.vehicle.roll_limits, spec.vehicle.pitch_limits
    lo, hi = np.array([r0, p0]), np.array([r1, p1])
    q_ref = np.asarray(q, float)

    def solve(att) -> tuple[float, np.ndarray]:
        r, p = np.clip(att, lo, hi)
        sol = ik_configuration(model, pose, float(r), float(p), float(eta[5]), q_ref)
        return (-1.0, np.zeros(2)) if sol is None else _margin(model, *sol, axes)

    def value(att) -> float:
        return solve(att)[0]

    best_v, best_a = max(m_level, -1.0), np.zeros(2)
    for r in np.linspace(r0, r1, grid[0]):
        for p in np.linspace(p0, p1, grid[1]):
            v = value([r, p])
            if v > best_v:
                best_v, best_a = v, np.array([r, p])
    step = (hi - lo) / (np.array(grid) - 1)
    moves = [np.array([a, b]) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b]
    while step.max() > 1e-4:
        cand = [(value(best_a + m * step), np.clip(best_a + m * step, lo, hi)) for m in moves]
        v, a = max(cand, key=lambda c: c[0])
        if v > best_v + 1e-9:
            best_v, best_a = v, a
        else:
            step = step / 2
    lam_free = lam if best_v <= m_level else solve(best_a)[1]
    return max(m_level, 0.0), lam, max(best_v, 0.0), best_a, lam_free


def _seeded_solve(problem: HoverProblem, pose, w: float):
    """The policy-seeded exact solve; a cold start only if no policy can be loaded (another platform, or retraining).

    The commands built on this (``intervene``, ``valve-sweep``, ``push-test``) take no ``--policy``:
    they use the spec's shipped policy, so the warning names what exists (a caller's own policy
    set on ``problem.policy`` and passed as ``problem``), not a flag.
    """
    if problem.policy is None:  # the shipped one is loaded on first use: is there one for this spec?
        from ..policies.card import PolicyLoadError
        from ..policies.warm_start import policy_for_spec

        try:
            policy_for_spec(problem.spec)
        except PolicyLoadError:
            warnings.warn(
                f"optimal configuration: no shipped warm-start policy was trained for spec '{problem.spec.name}'; "
                "solving the grasp pose from a cold start (from Python, set problem.policy and pass problem= "
                "to grasp_configuration to use your own)",
                stacklevel=3,
            )
            return problem.solve(pose, start="cold", w=w), "cold"
    try:
        return problem.solve(pose, start="policy", w=w), "policy"
    except Exception as exc:  # noqa: BLE001 - any load failure of the optional policy: say so, solve cold
        warnings.warn(
            f"optimal configuration: policy start unavailable ({exc}); solving from a cold start", stacklevel=3
        )
        return problem.solve(pose, start="cold", w=w), "cold"


def grasp_configuration(
    spec: UVMSSpec,
    name: str,
    pose=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    w: float = 1.0,
    problem: HoverProblem | None = None,
) -> GraspConfiguration:
    """The ``optimal`` or ``nominal`` configuration for the grasp ``pose`` (see the module docstring)."""
    if name not in CONFIGURATIONS:
        raise UserInputError(f"configuration: expected one of {CONFIGURATIONS}, got {name!r}")
    w = HoverProblem.check_w(w)
    pose = np.asarray(pose, float)
    model = PinocchioModel(spec)
    if name == "optimal":
        problem = problem if problem is not None else HoverProblem(spec, w=w)
        sol, start = _seeded_solve(problem, pose, w)
        if not sol.success:
            raise GraspPoseError(
                f"spec '{spec.name}': no optimal configuration at the grasp pose {_pose_text(pose)} "
                f"(the hovering NLP from a {start} start, w = {w:g}: {sol.status}); check that the vehicle can "
                "hover at the panel (thrust limits against its net buoyancy, the arm's reach past the hull), "
                "or try another w or the nominal configuration"
            )
        eta, q = sol.eta.copy(), sol.q.copy()
        axes = (problem.force_axis, problem.moment_axis)
    else:
        lo, hi = spec.arm.joint_lower, spec.arm.joint_upper
        sol = ik_configuration(model, pose, 0.0, 0.0, float(pose[5]), 0.5 * (lo + hi))
        if sol is None:
            raise GraspPoseError(
                f"spec '{spec.name}': no nominal configuration at the grasp pose {_pose_text(pose)} (no joint "
                "angles within the limits give the EE orientation with a level vehicle); try the optimal configuration"
            )
        eta, q = sol
        axes, start = ((1.0, 0.0, 0.0), (1.0, 0.0, 0.0)), ""
    m_level, lam, m_free, att, lam_free = predicted_margins(model, pose, eta, q, axes)
    return GraspConfiguration(name, eta, q, lam, float(m_level), float(m_free), att, lam_free, start)
