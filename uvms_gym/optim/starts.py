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
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from ..errors import UserInputError
from ..geometry import rot_z, rpy_to_matrix
from ..models.pinocchio_model import PinocchioModel
from ..spec import UVMSSpec
from ..statics import LevelState, LevelStatics, WrenchLP, WrenchResult, wrench_map
from ..tasks import DEFAULT_BOUNDS, Task
from ..validation import as_numbers, check_scalar, check_vector, wrap_angle

__all__ = [
    "START_SLACK",
    "OBS_LOW",
    "OBS_HIGH",
    "ConfigurationDecoder",
    "StartProvider",
    "pack",
    "cold_start",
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


def cold_start(problem) -> np.ndarray:
    """The documented fixed nominal guess: eta = 0, q at mid-range, lam = 0, u = 0.

    Deliberately task-independent: informed starts belong to the warm-start machinery.
    """
    arm = problem.spec.arm
    return pack(problem, np.zeros(6), 0.5 * (arm.joint_lower + arm.joint_upper))


def random_start(problem, pose, rng: np.random.Generator) -> np.ndarray:
    """A random start: q uniform in its limits, vehicle yaw within 90 deg of the EE's, the level
    vehicle placed so that the EE is at the pose (the multistart reference's sampler)."""
    pose = check_vector(pose, 6, "pose")
    q = rng.uniform(problem.spec.arm.joint_lower, problem.spec.arm.joint_upper)
    yaw = pose[5] + rng.uniform(-np.pi / 2, np.pi / 2)
    eta = np.array([0.0, 0.0, 0.0, 0.0, 0.0, yaw])
    p_E, _ = problem.numeric.fk(eta, q)  # EE position relative to the vehicle origin, in {I}
    eta[:3] = pose[:3] - p_E
    return pack(problem, eta, q)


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
