"""NLP starts (optim layer): the start-vector layout, the cold and random starts, the decoding of a
configuration into a start, and the registry of named start providers.

A start is a decision vector x0 = [eta (6), q (n), lam (2), u (p)] (thesis eq. 3.32 plus the
thrusts). :class:`ConfigurationDecoder` is the map of the configuration env (HoverConfig) from a
normalised action [relative yaw, joint angles] to a full start: a level vehicle whose position
closes the EE pose, and lam and the thrusts from the fixed-configuration LP. The warm-start
policies predict such actions; they decode through this class, so nothing here builds an env or
a second NLP. Named starts ("policy", "nearest") resolve through :func:`register_start`, which
:mod:`uvms_gym.policies` fills when it is imported; the registry imports that package (by name,
on the first lookup of one of its names) so that they work whatever was imported before.

The cold start (:func:`cold_start`) is task-independent without a pose (:func:`nominal_start`:
the vehicle at the origin, the joints mid-range), and geometric with one
(:func:`geometric_start`): derived from the spec's hull and arm and the problem's scene only, so
that a 2.6 m hull is not started through the panel; :class:`Clearance` is the scene's geometric
rows of the NLP in numpy, which the geometric start and ``random_start(clear=True)`` satisfy.
"""

from __future__ import annotations

import importlib
import itertools
import math
import weakref
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from ..errors import UserInputError
from ..geometry import link_points, rot_z, rpy_to_matrix
from ..models.pinocchio_model import PinocchioModel
from ..spec import UVMSSpec
from ..statics import LevelState, LevelStatics, WrenchLP, WrenchResult, wrench_map
from ..tasks import DEFAULT_BOUNDS, Task
from ..validation import as_numbers, check_axis, check_scalar, check_vector, wrap_angle
from .reach import hull_reach_bound

__all__ = [
    "START_SLACK",
    "OBS_LOW",
    "OBS_HIGH",
    "ConfigurationDecoder",
    "StartProvider",
    "pack",
    "Clearance",
    "cold_start",
    "geometric_start",
    "nominal_start",
    "orientation_yaw",
    "postures",
    "random_start",
    "register_start",
    "start_names",
    "start_provider",
]

# N m: how far a decoded start may leave the unactuated (roll) allocation row. A predicted
# configuration is near an optimum, not at it: its leftover roll lever would cap lam_f far
# below what the optimum reaches; with the band the start carries about the optimum's wrench.
START_SLACK = 2.0

# The configuration env's observation: EE position normalised to the distribution's box, the first two
# columns of R_d, w, the force and moment axes (16 numbers).
OBS_LOW = np.full(16, -1.0, dtype=np.float32)
OBS_LOW[9] = 0.0
OBS_HIGH = np.ones(16, dtype=np.float32)


# ------------------------------------------------------------------------------- the layout
def pack(problem, eta, q, lam=None, thrust=None) -> np.ndarray:
    """A full start vector of ``problem`` (its ``idx`` layout) from its parts (missing lam/thrust: zeros)."""
    x = np.zeros(problem.nx)
    x[problem.idx["eta"]] = check_vector(eta, 6, "eta")
    x[problem.idx["q"]] = check_vector(q, problem.spec.n_joints, "q")
    if lam is not None:
        x[problem.idx["lam"]] = check_vector(lam, 2, "lam")
    if thrust is not None and problem.actuators == "allocation":
        x[problem.idx["u"]] = check_vector(thrust, problem.spec.n_thrusters, "thrust")
    return x


def random_start(problem, pose, rng: np.random.Generator, *, clear: bool = False) -> np.ndarray:
    """A random start: q uniform in its limits, vehicle yaw within 90 deg of the EE's, the level
    vehicle placed so that the EE is at the pose (the multistart reference's sampler).

    ``clear``: a hull through the panel or the seabed is moved back and up until it clears
    (:meth:`Clearance.repair`; the same draws, so the same starts on a given seed otherwise).
    """
    pose = check_vector(pose, 6, "pose")
    q = rng.uniform(problem.spec.arm.joint_lower, problem.spec.arm.joint_upper)
    yaw = pose[5] + rng.uniform(-np.pi / 2, np.pi / 2)
    eta = np.array([0.0, 0.0, 0.0, 0.0, 0.0, yaw])
    p_E, _ = problem.numeric.fk(eta, q)  # EE position relative to the vehicle origin, in {I}
    eta[:3] = pose[:3] - p_E
    if clear:
        eta = _clearance(problem).repair(eta)
    return pack(problem, eta, q)


# ------------------------------------------------------------------------------- the geometric start
def nominal_start(problem) -> np.ndarray:
    """The documented fixed nominal guess: eta = 0, q at mid-range, lam = 0, u = 0 (task-independent)."""
    arm = problem.spec.arm
    return pack(problem, np.zeros(6), 0.5 * (arm.joint_lower + arm.joint_upper))


def cold_start(problem, pose=None, *, w=None, force_axis=None, moment_axis=None) -> np.ndarray:
    """The cold start: :func:`nominal_start` without a pose; with one, :func:`geometric_start`.

    ``w``, ``force_axis``, ``moment_axis``: the task's (default: the problem's), for lam and the thrusts.
    """
    if pose is None:
        return nominal_start(problem)
    return geometric_start(problem, pose, w=w, force_axis=force_axis, moment_axis=moment_axis)


def postures(spec: UVMSSpec, max_moved: int = 2):
    """The deterministic arm postures the geometric start tries, in order: mid-range first, then each
    joint (then each pair of joints) moved to a quarter of its range from either limit.

    Ordered by their nearness to the joint limits (every moved joint keeps a quarter of its range),
    then by how many joints moved: the first posture that clears the scene is the one nearest mid-range.
    """
    lo, hi = spec.arm.joint_lower, spec.arm.joint_upper
    mid, quarter = 0.5 * (lo + hi), 0.25 * (hi - lo)  # (mid: the nominal guess's joints, bit for bit)
    for k in range(min(max_moved, lo.size) + 1):
        for joints in itertools.combinations(range(lo.size), k):
            for signs in itertools.product((-1.0, 1.0), repeat=k):
                q = mid.copy()
                q[list(joints)] += np.array(signs) * quarter[list(joints)]
                yield q


def orientation_yaw(R_V: np.ndarray, R_d: np.ndarray, fallback: float) -> float:
    """The vehicle yaw psi that brings the EE orientation R_V (in a level {V}) closest to R_d:
    argmax trace(R_d^T Rz(psi) R_V) = atan2(M01 - M10, M00 + M11) with M = R_V R_d^T (``fallback``
    where every yaw is as close, i.e. the EE's heading is undefined)."""
    M = R_V @ R_d.T
    s, c = M[0, 1] - M[1, 0], M[0, 0] + M[1, 1]
    return float(math.atan2(s, c)) if math.hypot(s, c) > 1e-9 else float(fallback)


class Clearance:
    """The scene's geometric rows of the NLP at a level vehicle, evaluated in numpy: the hull behind
    the panel plane by its clearance, above the seabed by its clearance (the NLP's bound, valid for
    the attitude freedom of the problem), the arm's points outside the hull box and on the UVMS side
    of the panel. Amounts are metres by which a row is violated (0: clear)."""

    def __init__(self, problem):
        spec, sc = problem.spec, problem.scene
        self.spec, self.scene = spec, sc
        self.corners = spec.vehicle.hull_corners
        self.depth = hull_reach_bound(spec, problem.fix_roll_pitch)  # (the NLP's seabed row)
        self.hull_hi = spec.vehicle.hull_max

    def hull(self, eta) -> tuple[float, float]:
        """(panel, seabed) violations of the hull of a level vehicle at ``eta``."""
        if self.scene is None:
            return 0.0, 0.0
        sc = self.scene
        x = float(np.max(eta[0] + self.corners[:, :2] @ rot_z(eta[5])[0, :2]))
        panel = max(0.0, x - (sc.panel_x - sc.panel_clearance))
        seabed = max(0.0, float(eta[2]) + self.depth - (sc.seabed_z - sc.seabed_clearance))
        return panel, seabed

    def arm(self, eta, q) -> float:
        """The worst violation of the arm's rows (outside the hull box, behind the panel) at ``eta``, ``q``."""
        if self.scene is None:
            return 0.0
        links = link_points(self.spec, np.zeros(6), q)  # in {V}
        pts = np.vstack([links[2:], 0.5 * (links[1:-1] + links[2:])])  # (the NLP's arm points)
        outside = np.maximum(pts[:, 0] - self.hull_hi[0], pts[:, 2] - self.hull_hi[2])
        hull = float(np.max(self.scene.arm_hull_clearance - outside, initial=0.0))
        x = eta[0] + pts[:, :2] @ rot_z(eta[5])[0, :2]
        return max(hull, float(np.max(x - self.scene.panel_x, initial=0.0)))

    def repair(self, eta) -> np.ndarray:
        """``eta`` with the level vehicle moved back from the panel and up from the seabed until its hull clears."""
        panel, seabed = self.hull(eta)
        out = np.array(eta, dtype=float)
        out[0] -= panel
        out[2] -= seabed
        return out


def geometric_start(problem, pose, *, w=None, force_axis=None, moment_axis=None) -> np.ndarray:
    """A start from the spec's hull and arm and the problem's scene: a level vehicle whose EE is at
    the goal position, its hull clear of the panel and the seabed.

    Of :func:`postures` (mid-range first) the first whose hull and arm clear the scene with the EE at
    the goal is taken, else the one that violates the scene's rows least, its vehicle then moved back
    and up until the hull clears (the EE then short of the goal). The yaw is
    :func:`orientation_yaw`: the EE's own heading, which the pose equality needs, with the arm's
    posture taken into account; a panel-normal yaw would ignore the goal's orientation, which the
    tasks vary by a quarter turn. lam and the thrusts are the fixed-configuration LP's at the start
    (:class:`ConfigurationDecoder`), as a decoded policy start has them.
    """
    pose = check_vector(pose, 6, "pose")
    R_d = rpy_to_matrix(pose[3:6])
    dec = _decoder(problem)
    clear = _clearance(problem)
    best = None
    for q in postures(problem.spec):
        p_E, R_E, J, g = dec.statics.statics(q)
        yaw = orientation_yaw(R_E, R_d, float(pose[5]))
        eta = np.zeros(6)
        eta[:3], eta[5] = pose[:3] - rot_z(yaw) @ p_E, yaw
        bad = sum(clear.hull(eta)) + clear.arm(eta, q)
        if best is None or bad < best[0]:
            best = (bad, eta, q, J, R_E, g)
        if bad == 0.0:
            break
    assert best is not None  # postures() yields at least the mid-range posture
    _, eta, q, J, R_E, g = best
    eta = clear.repair(eta)
    task = Task(
        pose=pose,
        w=problem.w if w is None else problem.check_w(w),
        force_axis=problem.force_axis if force_axis is None else check_axis(force_axis, "force_axis"),
        moment_axis=problem.moment_axis if moment_axis is None else check_axis(moment_axis, "moment_axis"),
    )
    E = wrench_map(J, R_E, task.force_axis, task.moment_axis)  # thesis eq. 3.22
    lam, thrust = dec.lp.lam_thrust(
        g, E, task.w, model=dec.numeric, eta=eta, q=q, axes=(task.force_axis, task.moment_axis), slack=START_SLACK
    )
    return pack(problem, eta, q, lam.copy(), np.clip(thrust, dec.u_lo, dec.u_hi))


_DECODERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # per problem (they go with it)
_CLEARANCES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _decoder(problem) -> ConfigurationDecoder:
    if problem not in _DECODERS:
        _DECODERS[problem] = ConfigurationDecoder(problem.spec, problem.norm, numeric=problem.numeric)
    return _DECODERS[problem]


def _clearance(problem) -> Clearance:
    if problem not in _CLEARANCES:
        _CLEARANCES[problem] = Clearance(problem)
    return _CLEARANCES[problem]


# ------------------------------------------------------------------------------- decoding
class ConfigurationDecoder:
    """The configuration env's action <-> configuration map, and the NLP start it decodes to.

    An action a in [-1, 1]^(1+n) is a vehicle yaw relative to the EE's, ``yaw_range * a[0]``, and
    joint angles scaled to their limits; the level vehicle's position then closes the EE
    position of the task. Statics are evaluated once per q at eta = 0 (:class:`LevelStatics`:
    level statics are invariant under position and yaw).
    """

    def __init__(
        self,
        spec: UVMSSpec,
        norm: str = "l1",
        yaw_range: float = math.pi,
        numeric: PinocchioModel | None = None,
        bounds=None,
    ):
        self.spec = spec
        self.norm = norm
        self.yaw_range = check_scalar(yaw_range, "yaw_range", 1e-9, math.pi)
        self.numeric = numeric if numeric is not None else PinocchioModel(spec)
        self.statics = LevelStatics(self.numeric)
        self.lp = WrenchLP(spec, norm)
        self.n = spec.n_joints
        self.q_lo, self.q_hi = spec.arm.joint_lower.copy(), spec.arm.joint_upper.copy()
        self.u_lo, self.u_hi = spec.thrusters.u_min, spec.thrusters.u_max
        # The observed EE position is normalised to the task distribution's box (``bounds``: 6 x 2,
        # default DEFAULT_BOUNDS): a box sized for one platform would squash another's tasks.
        box = DEFAULT_BOUNDS if bounds is None else as_numbers(bounds, "bounds", "a 6 x 2 box")
        if box.shape != (6, 2) or not np.all(np.isfinite(box)):
            raise UserInputError(f"bounds: expected 6 finite [low, high] rows, got shape {box.shape}")
        self.bounds = box.copy()
        self.pos_mid = box[:3].mean(axis=1)
        # a degenerate (fixed) coordinate maps to 0 instead of dividing by zero
        self.pos_half = np.maximum(0.5 * (box[:3, 1] - box[:3, 0]), 1e-9)

    def observation(self, task: Task) -> tuple[np.ndarray, bool]:
        """The task's observation (float32, clipped to [OBS_LOW, OBS_HIGH]) and whether its
        position lay outside the task box (and was clipped)."""
        pos = (task.pose[:3] - self.pos_mid) / self.pos_half
        return self.observe(task, pos), bool(
            np.any(np.abs(pos) > 1.0 + 1e-9)
        )  # (rounding at the box faces is not outside)

    def observe(self, task: Task, pos=None) -> np.ndarray:
        """The observation alone (``observation(task)[0]``); ``pos``: its normalised position, if known."""
        buf = np.empty(16)
        if pos is None:
            np.divide(np.subtract(task.pose[:3], self.pos_mid, out=buf[:3]), self.pos_half, out=buf[:3])
        else:
            buf[:3] = pos
        R_d = rpy_to_matrix(task.pose[3:6])
        buf[3:6], buf[6:9], buf[9] = R_d[:, 0], R_d[:, 1], task.w
        buf[10:13], buf[13:16] = task.force_axis, task.moment_axis
        return np.clip(buf.astype(np.float32), OBS_LOW, OBS_HIGH)

    def _joints(self, task: Task, a: np.ndarray) -> tuple[float, np.ndarray]:
        """(vehicle yaw, joint angles) of a validated action ``a`` for ``task``."""
        yaw = wrap_angle(float(task.pose[5]) + self.yaw_range * float(a[0]))
        return yaw, self.q_lo + 0.5 * (a[1:] + 1.0) * (self.q_hi - self.q_lo)

    @staticmethod
    def _vehicle(task: Task, yaw: float, p_E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(eta, Rz(yaw)): the level vehicle at ``yaw`` whose EE (at ``p_E`` in {V}) is at the task's position."""
        Rz = rot_z(yaw)
        eta = np.zeros(6)
        eta[:3] = task.pose[:3] - Rz @ p_E
        eta[5] = yaw
        return eta, Rz

    def configuration(self, task: Task, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, LevelState, np.ndarray]:
        """(eta, q, level statics at q, Rz(yaw)) of a validated action ``a`` for ``task``."""
        yaw, q = self._joints(task, a)
        st = self.statics.at(q)
        eta, Rz = self._vehicle(task, yaw, st.p_E)
        return eta, q, st, Rz

    def wrench(self, task: Task, eta, q, st: LevelState, slack: float = 0.0) -> WrenchResult:
        """The fixed-configuration LP at a configuration of ``task`` (``slack``: see WrenchLP.solve)."""
        E = wrench_map(st.J, st.R_E, task.force_axis, task.moment_axis)  # thesis eq. 3.22
        axes = (task.force_axis, task.moment_axis)
        return self.lp.solve(st.g, E, task.w, model=self.numeric, eta=eta, q=q, axes=axes, slack=slack)

    def decode(self, task: Task, a: np.ndarray, slack: float = 0.0) -> tuple[np.ndarray, ...]:
        """(eta, q, lam, thrust) of a validated action: the configuration, and the LP's wrench and thrusts.

        The same numbers as :meth:`configuration` and :meth:`wrench` give, through their lean forms
        (:meth:`LevelStatics.statics`, :meth:`WrenchLP.lam_thrust`: no frame origins or LP diagnostics).
        """
        yaw, q = self._joints(task, a)
        p_E, R_E, J, g = self.statics.statics(q)
        eta, _ = self._vehicle(task, yaw, p_E)
        E = wrench_map(J, R_E, task.force_axis, task.moment_axis)  # thesis eq. 3.22
        axes = (task.force_axis, task.moment_axis)
        lam, thrust = self.lp.lam_thrust(g, E, task.w, model=self.numeric, eta=eta, q=q, axes=axes, slack=slack)
        return eta, q, lam.copy(), np.clip(thrust, self.u_lo, self.u_hi)

    def action(self, task: Task, eta, q) -> np.ndarray:
        """The action whose configuration has the yaw of ``eta`` and the joint angles ``q`` (clipped)."""
        a0 = wrap_angle(float(eta[5]) - float(task.pose[5])) / self.yaw_range
        aq = 2.0 * (q - self.q_lo) / (self.q_hi - self.q_lo) - 1.0
        return np.clip(np.concatenate([[a0], aq]), -1.0, 1.0).astype(np.float32)

    def start(self, problem, task: Task, a, slack: float = START_SLACK) -> np.ndarray:
        """The full NLP start of ``problem`` that action ``a`` decodes to for ``task``."""
        a = np.clip(check_vector(a, 1 + self.n, "action"), -1.0, 1.0)
        eta, q, lam, thrust = self.decode(task, a, slack)
        return pack(problem, eta, q, lam, thrust)


# ------------------------------------------------------------------------------- named starts
class StartProvider(Protocol):
    """Anything with ``start(problem, task) -> x0`` can seed :meth:`HoverProblem.solve`."""

    def start(self, problem, task: Task) -> np.ndarray: ...


_PROVIDERS: dict[str, Callable[[Any], StartProvider]] = {}

# Named starts a higher layer registers when imported: the name and the module whose import
# registers it (imported on the name's first lookup, so this layer never imports it up front).
_PLUGINS: dict[str, str] = {"policy": "uvms_gym.policies", "nearest": "uvms_gym.policies"}


def register_start(name: str, factory: Callable[[Any], StartProvider]) -> None:
    """Make ``start=name`` mean the provider ``factory(problem)`` builds (once per problem)."""
    if name == "cold":
        raise UserInputError("start: 'cold' is built in")
    _PROVIDERS[name] = factory


def start_names() -> tuple[str, ...]:
    """The start names :meth:`HoverProblem.solve` accepts."""
    return ("cold", *_PROVIDERS, *(n for n in _PLUGINS if n not in _PROVIDERS))


def start_provider(name: str, problem) -> StartProvider:
    """The registered provider for ``name``, built for ``problem``."""
    if name not in _PROVIDERS and name in _PLUGINS:
        importlib.import_module(_PLUGINS[name])  # (registers it)
    if name not in _PROVIDERS:
        raise UserInputError(
            f"start: expected one of {list(start_names())}, a Solution, a start provider or an x0 array"
        )
    return _PROVIDERS[name](problem)
