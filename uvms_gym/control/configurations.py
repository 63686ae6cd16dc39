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

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from ..errors import UserInputError
from ..geometry import rpy_to_matrix, so3_log
from ..models.pinocchio_model import PinocchioModel
from ..optim.problem import HoverProblem
from ..scene import Scene, get_scene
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
    start: str = ""  # optimal: the route of the start that solved (``Solution.route``: policy, geometric, multistart)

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


IK_RESTARTS = 8  # seeded random joint starts tried when neither q_ref nor mid-range converges
IK_SEED = 0


def _orientation_ik(model: PinocchioModel, R_d: np.ndarray, att: np.ndarray, q_ref: np.ndarray, q0: np.ndarray):
    """(q, distance to q_ref) of one SLSQP solve from ``q0``, or None when the orientation is not met."""
    lo, hi = model.spec.arm.joint_lower, model.spec.arm.joint_upper

    def orient(q):
        return so3_log(R_d.T @ model.fk(att, q)[1])

    res = minimize(
        lambda q: float(np.sum((q - q_ref) ** 2)),
        np.clip(q0, lo, hi),
        method="SLSQP",
        bounds=list(zip(lo, hi, strict=True)),
        constraints=[{"type": "eq", "fun": orient}],
        options={"ftol": 1e-12, "maxiter": 200},
    )
    q = np.clip(res.x, lo, hi)
    return (q, float(np.sum((q - q_ref) ** 2))) if np.abs(orient(q)).max() < 1e-8 else None


def ik_configuration(
    model: PinocchioModel,
    pose,
    roll: float,
    pitch: float,
    yaw: float,
    q_ref: np.ndarray,
    restarts: int = IK_RESTARTS,
    seed: int = IK_SEED,
) -> tuple[np.ndarray, np.ndarray] | None:
    """(eta, q) with the given vehicle attitude and the EE at ``pose``; q nearest ``q_ref`` (None if unreachable).

    The joints are solved from ``q_ref`` and from mid-range; only when neither meets the EE
    orientation, from ``restarts`` joint vectors drawn uniformly within the limits with ``seed``
    (deterministic: one local solve can stall on a longer arm where another start converges).
    """
    spec = model.spec
    pose = np.asarray(pose, float)
    R_d = rpy_to_matrix(pose[3:6])
    att = np.array([0.0, 0.0, 0.0, roll, pitch, yaw])
    lo, hi = spec.arm.joint_lower, spec.arm.joint_upper
    q_ref = np.asarray(q_ref, float)
    found = [_orientation_ik(model, R_d, att, q_ref, q0) for q0 in (q_ref, 0.5 * (lo + hi))]
    found = [f for f in found if f is not None]
    if not found and restarts > 0:
        rng = np.random.default_rng(seed)
        seeded = (_orientation_ik(model, R_d, att, q_ref, rng.uniform(lo, hi)) for _ in range(int(restarts)))
        found = [f for f in seeded if f is not None]
    if not found:
        return None
    q = min(found, key=lambda f: f[1])[0]  # (min keeps the first of equals)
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
        sol = ik_configuration(model, pose, float(r), float(p), float(eta[5]), q_ref, restarts=0)  # near q_ref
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


MULTISTART_K = 8  # seeded random starts of the optimal configuration's fallback
MULTISTART_SEED = 0


def _policy_for(problem: HoverProblem):
    """The warm-start policy of ``problem``: the caller's (``problem.policy``), else the spec's shipped one,
    else None (a platform nothing was trained for: the geometric start and the multistart stand in)."""
    if problem.policy is not None:
        return problem.policy
    from ..policies.card import PolicyLoadError
    from ..policies.warm_start import WarmStart, policy_for_spec

    try:
        problem.policy = WarmStart.load(policy_for_spec(problem.spec), spec=problem.spec)
    except PolicyLoadError:
        return None
    return problem.policy


def _seeded_solve(problem: HoverProblem, pose, w: float):
    """(solution, route) at the grasp pose from the policy's start, else the geometric start, else a seeded
    multistart (:func:`uvms_gym.optim.multistart.find_configuration`; ``route`` names the one that solved)."""
    from ..optim.multistart import find_configuration

    policy = _policy_for(problem)
    sol = find_configuration(problem, pose, w=w, policy=policy, k=MULTISTART_K, seed=MULTISTART_SEED)
    return sol, sol.route


def _where(spec: UVMSSpec, scene: Scene | None) -> str:
    return f"spec '{spec.name}', scene '{scene.name if scene is not None else 'none'}'"


def grasp_configuration(
    spec: UVMSSpec,
    name: str,
    pose=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    w: float = 1.0,
    problem: HoverProblem | None = None,
    scene: str | Scene | None = "valve_panel",
) -> GraspConfiguration:
    """The ``optimal`` or ``nominal`` configuration for the grasp ``pose`` (see the module docstring).

    ``problem`` (optional) is the hovering NLP to solve, with its scene and policy; otherwise one is
    built for ``spec`` and ``scene``.

    Raises:
        GraspPoseError: no such configuration; the message names the spec and the scene.
    """
    if name not in CONFIGURATIONS:
        raise UserInputError(f"configuration: expected one of {CONFIGURATIONS}, got {name!r}")
    w = HoverProblem.check_w(w)
    pose = np.asarray(pose, float)
    model = PinocchioModel(spec)
    scene_obj = problem.scene if problem is not None else get_scene(scene)
    if name == "optimal":
        problem = problem if problem is not None else HoverProblem(spec, w=w, scene=scene_obj)
        sol, start = _seeded_solve(problem, pose, w)
        if not sol.success:
            raise GraspPoseError(
                f"{_where(spec, scene_obj)}: no optimal configuration at the grasp pose {_pose_text(pose)} "
                f"(the hovering NLP from the {start} start, w = {w:g}: {sol.status}); check that the vehicle can "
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
                f"{_where(spec, scene_obj)}: no nominal configuration at the grasp pose {_pose_text(pose)} (no "
                "joint angles within the limits give the EE orientation with a level vehicle); try the optimal "
                "configuration"
            )
        eta, q = sol
        axes, start = ((1.0, 0.0, 0.0), (1.0, 0.0, 0.0)), ""
    m_level, lam, m_free, att, lam_free = predicted_margins(model, pose, eta, q, axes)
    return GraspConfiguration(name, eta, q, lam, float(m_level), float(m_free), att, lam_free, start)
