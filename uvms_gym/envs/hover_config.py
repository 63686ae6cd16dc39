"""HoverConfig-v1: the one-step warm-start learning problem (pick a hovering configuration for a task)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..errors import UserInputError
from ..geometry import rpy_to_matrix
from ..optim.problem import HoverProblem
from ..optim.starts import OBS_HIGH, OBS_LOW, ConfigurationDecoder
from ..scene import Scene, get_scene
from ..spec import DEFAULT_SPEC, UVMSSpec, load_spec
from ..tasks import Task, TaskDistribution, get_distribution
from ..validation import TOLERANCE, check_axis, check_vector, check_weight, wrap_angle
from .options import EnvOptions, option, signature, with_arguments

if TYPE_CHECKING:
    from ..models.mujoco_model import MujocoModel

__all__ = ["HoverConfigEnv", "HoverConfigOptions", "HOVER_DEFAULTS", "MAX_POSE_DISTANCE", "MAX_WEIGHT"]

_OPTION_KEYS = ("pose", "w", "force_axis", "moment_axis", "task")

MAX_POSE_DISTANCE = 1000.0  # m, |each coordinate of a task's EE position|: the scene is metres across
MAX_WEIGHT = 1e6  # per reward weight: every weighted term (and their sum) stays finite
WEIGHT_NAMES = ("margin_weight", "orientation_weight", "actuation_weight", "clearance_weight")


@dataclass(frozen=True)
class HoverConfigOptions(EnvOptions):
    """The arguments of HoverConfig (v0 registers ``arm_panel=False``)."""

    spec: str | UVMSSpec = option(DEFAULT_SPEC, "a shipped spec name, a TOML path or a :class:`UVMSSpec`")
    norm: str = option("l1", 'objective norm of the margin ("l1", "l2", "linf")')
    margin_weight: float = option(1.0, "weight of the wrench margin (each weight in [0, 1e6], ``MAX_WEIGHT``)")
    orientation_weight: float = option(100.0, "per rad of EE orientation error")
    actuation_weight: float = option(1.0, "per N (or N m) of actuation infeasibility")
    clearance_weight: float = option(100.0, "per m of clearance violation")
    yaw_range: float = option(math.pi, "rad, half-range of the relative vehicle yaw", shown="pi")
    render_mode: str | None = option(None, 'None or "rgb_array" (MuJoCo offscreen; MUJOCO_GL=osmesa/egl headless)')
    width: int = option(640, "image width, pixels")
    height: int = option(480, "image height, pixels")
    camera: str = option("overview", 'MuJoCo camera ("overview", "side", "wide")')
    dynamics_check: bool = option(
        False, "also hold the configuration in MuJoCo (open water, LP thrusts and joint torques, EE wrench applied)"
    )
    dynamics_steps: int = option(300, "physics steps (2 ms each) of that hold")
    arm_panel: bool = option(True, "penalise arm points and the EE beyond the panel plane (v0 registers False)")
    scene: str | Scene = option(
        "valve_panel", "a scene name, a TOML file (``[scene]`` table) or a :class:`~uvms_gym.scene.Scene`"
    )
    distribution: str | TaskDistribution = option(
        "default",
        'the task distribution: ``"default"``, a TOML file (``[tasks]`` table) or a '
        ":class:`~uvms_gym.tasks.TaskDistribution`; ``reset`` samples it and the observed position is "
        "normalised to its box",
    )

    @property
    def weights(self) -> dict[str, float]:
        """The reward weights by name."""
        return {name: getattr(self, name) for name in WEIGHT_NAMES}


HOVER_DEFAULTS = HoverConfigOptions()


class HoverConfigEnv(gym.Env):
    """One-step environment: choose the UVMS configuration that lets the end effector push hardest.

    ## Description

    A task is a desired end-effector (EE) pose in front of the valve panel, a weight ``w`` between
    force and moment and the wrench axes in the EE frame (the default task
    distribution of :mod:`uvms_gym.tasks`). The agent answers with one normalised configuration
    of the Girona500 + ARM 5E (or any spec): the vehicle's yaw relative to the EE yaw and the joint
    angles. The vehicle position is closed analytically so that the EE is exactly at the desired
    position with the vehicle level (roll = pitch = 0, as in the thesis's case studies)::

        eta_1 = p_d - R_z(psi_v) p_E^V(q)

    The reward is the wrench margin that configuration can hold (the exact fixed-configuration LP
    of :func:`uvms_gym.statics.max_wrench`) minus penalties for what the action cannot guarantee
    (EE orientation, actuation, clearances). The configuration, packed as a full start vector of
    :class:`uvms_gym.optim.HoverProblem`, is returned in ``info["x0"]``, so a policy trained here seeds
    the exact solver directly::

        obs, info = env.reset(seed=0)
        _, _, _, _, info = env.step(policy(obs))
        sol = env.unwrapped.problem.solve(info["task_pose"], start=info["x0"], w=info["task_w"])

    The physics uses all three models of the library: the reward comes from the Pinocchio
    statics (one kinematics pass and a closed-form two-variable LP, no model construction per
    step); the NLP start vector is laid out by the CasADi :class:`~uvms_gym.optim.HoverProblem`; MuJoCo
    draws the configuration (``render_mode="rgb_array"``) and, with ``dynamics_check=True``,
    holds it statically to report the drift.

    ## Action Space

    ``Box(-1, 1, (1 + n,), float32)``; n = 4 joints for the default spec.

    | index | meaning | mapping |
    |---|---|---|
    | 0 | vehicle yaw relative to the desired EE yaw | psi_v = wrap(psi_d + yaw_range * a_0), yaw_range = pi by default |
    | 1..n | joint angles | q_i = lower_i + (a_i + 1) / 2 (upper_i - lower_i) |

    Finite actions outside [-1, 1] are clipped; NaN/inf or a wrong shape raise ``ValueError``.
    :meth:`action_from_configuration` is the inverse map (e.g. to imitate solved configurations).

    ## Observation Space

    ``Box(low, high, (16,), float32)``: the task, free of angle wrap-around.

    | index | observation | range |
    |---|---|---|
    | 0-2 | desired EE position, normalised by the distribution's box (default ``DEFAULT_BOUNDS``: x in [-1, 0], y in [-1, 1], z in [-0.5, 0.5] m map to [-1, 1]) | [-1, 1] (clipped outside the box) |
    | 3-5 | first column of the desired EE rotation R_d = Rz Ry Rx (the EE x axis in {I}) | [-1, 1] |
    | 6-8 | second column of R_d (the EE y axis in {I}) | [-1, 1] |
    | 9 | objective weight w (force 1 - w, moment w) | [0, 1] |
    | 10-12 | force axis a_f in the EE frame (unit) | [-1, 1] |
    | 13-15 | moment axis a_mu in the EE frame (unit) | [-1, 1] |

    Poses outside the default position box are accepted through ``reset(options=...)``; their
    position observation is clipped to the box (``info["obs_clipped"]``), the reward uses the
    true pose.

    ## Rewards

    ``reward = margin_weight * margin - orientation_weight * orientation_error
    - actuation_weight * actuation_infeasibility - clearance_weight * clearance_violation``

    * ``margin``: the wrench norm (thesis eqs. 3.7-3.9, norm ``norm``, weight ``w``) of the
      largest wrench the fixed configuration can hold with the exact allocation model
      (S_v u = g_v + E_v lam, thrust and joint-torque limits, lam >= 0); 0 if the LP is
      infeasible. Units N (w = 0) to N m (w = 1).
    * ``orientation_error``: rad, the angle of R_d^T R_E (the position is matched exactly by
      construction, the orientation only if the action is right).
    * ``actuation_infeasibility``: 0 when the LP is feasible; otherwise how far the allocation
      is from holding the UVMS with no wrench (lam = 0): the least-squares residual of
      S_v u = g_v (the roll-moment imbalance, N m, since roll is unactuated) plus the sum of
      the thrust-limit excesses of u = S_v^+ g_v (N) and of the joint-torque-limit excesses of
      g_m (N m). ``info["roll_imbalance"]`` reports the first part always.
    * ``clearance_violation``: m, the sum of the three clearance violations of the NLP
      (:func:`uvms_gym.optim.verify.verify_configuration` formulas with the scene's numbers):
      hull corners behind the panel (``panel_violation``), above the seabed
      (``seabed_violation``), arm points outside the hull box (``arm_hull_violation``), arm
      points or the EE beyond the panel plane x = panel_x (``arm_panel_violation``; v1).
      Joint limits, attitude and EE position hold by construction.

    ``info`` carries every term (``margin``, ``orientation_error``, ``actuation_infeasibility``,
    ``roll_imbalance``, ``thrust_excess``, ``torque_excess``, the three violations and
    ``clearance_violation``), the weighted contributions ``reward_margin``,
    ``reward_orientation``, ``reward_actuation``, ``reward_clearance`` (they sum to the reward),
    the LP answer ``feasible``, ``lam`` (2), ``thrust`` (p; when infeasible the least-squares
    allocation S_v^+ g_v clipped to the limits), ``joint_torque`` (n), the
    configuration ``eta`` (6), ``q`` (n), ``x0`` (the HoverProblem start vector
    [eta, q, lam, thrust]) and the task ``task_pose``, ``task_w``, ``task_force_axis``,
    ``task_moment_axis``. With ``dynamics_check=True`` also ``drift`` (m, EE displacement after
    the MuJoCo hold), ``drift_eta`` (6) and ``drift_q`` (n).

    ## Starting State

    ``reset`` draws a task from ``distribution`` with ``self.np_random`` (seed it with
    ``reset(seed=...)``); the default one: EE position uniform in the default box, roll in [-pi/2, pi/2], pitch
    in [-pi/6, pi/6], yaw in [-pi/4, pi/4], w uniform in {0, 0.5, 0.9}, both axes the EE x axis.
    ``reset(options={...})`` sets the task instead; keys (all optional, missing ones are drawn
    or defaulted): ``"pose"`` (6 finite numbers, [x y z roll pitch yaw]), ``"w"`` (in [0, 1]),
    ``"force_axis"``, ``"moment_axis"`` (3 numbers, non-zero, normalised), or ``"task"`` (a
    :class:`uvms_gym.tasks.Task`). The EE position of a given pose must lie within +-1000 m
    (``MAX_POSE_DISTANCE``) per coordinate, so every penalty stays finite. A bad option raises
    ``ValueError`` naming the field.

    ## Episode End

    Every episode is one step: ``terminated=True`` after the first ``step``. Stepping again
    re-evaluates another action for the same task (no reset needed); :meth:`evaluate` does the
    same without the Gymnasium bookkeeping.

    ## Arguments

    ```python
    gymnasium.make("uvms_gym/HoverConfig-v1", norm="linf", orientation_weight=50.0, dynamics_check=True)
    ```

    {ARGUMENTS}

    The defaults are :data:`HOVER_DEFAULTS` (a :class:`HoverConfigOptions`; the env keeps its
    bound arguments in ``options``).

    ## Version History

    * v0, v1 (revision, same ids): ``info["is_success"]`` from ``reset()`` (False) and ``step()``:
      the configuration is itself a hovering configuration for the task, as a solver's success
      is: the LP is feasible and the clearance and EE orientation errors are at most
      ``TOLERANCE`` (1e-6, SI). A good warm start is usually not one; ``margin`` and the reward
      grade those. Rewards unchanged.
    * v0, v1 (revision, same ids): weights bounded to [0, 1e6] and a given EE position to +-1000 m
      (the reward stays finite); a 1-joint arm is accepted (no arm point beyond the mount: the
      arm-hull term is 0, as in the NLP). Rewards of every accepted input are unchanged.
    * v1: the arm and the EE must stay on the UVMS side of the panel plane (``arm_panel_violation``
      joins the clearance term), as in the NLP and its verification; v0 let the arm pass through the
      panel unpenalised. Observation and action spaces are unchanged.
    * v0: initial version (allocation actuator model, level vehicle, valve-panel scene).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    defaults: ClassVar[HoverConfigOptions] = HOVER_DEFAULTS
    __doc__ = with_arguments(__doc__, defaults)
    __signature__ = signature(defaults)

    def __init__(self, *args: Any, **kwargs: Any):
        # What a copy or an unpickled env is rebuilt from (the CasADi problem itself is not picklable).
        o = self.options = self.defaults.bind(type(self).__name__, args, kwargs)
        self._check_options(o)
        self.spec_uvms = o.spec if isinstance(o.spec, UVMSSpec) else load_spec(o.spec)
        self.weights = {k: float(v) for k, v in o.weights.items()}
        self.yaw_range = float(o.yaw_range)
        self.render_mode = o.render_mode
        self.width, self.height, self.camera = int(o.width), int(o.height), str(o.camera)
        self.dynamics_check = bool(o.dynamics_check)
        self.dynamics_steps = int(o.dynamics_steps)
        self.arm_panel = o.arm_panel
        norm, scene = o.norm, o.scene

        spec_u = self.spec_uvms
        scene_obj = get_scene(scene)
        if scene_obj is None:
            raise UserInputError(
                "scene: the configuration env needs a scene (a name, a TOML file or a Scene), got None"
            )
        self.distribution = get_distribution(o.distribution)
        self.problem = HoverProblem(spec_u, norm=norm, actuators="allocation", scene=scene_obj)
        self.scene: Scene = scene_obj  # the problem's scene (get_scene returns a Scene as is)
        # The action <-> configuration map and the LP, shared with the warm-start policies; the
        # observation is normalised to the task distribution's box.
        self.decoder = ConfigurationDecoder(
            spec_u, norm, self.yaw_range, numeric=self.problem.numeric, bounds=self.distribution.bounds
        )
        self.n = spec_u.n_joints
        self._corners = spec_u.vehicle.hull_corners
        self._hull_lo, self._hull_hi = spec_u.vehicle.hull_min, spec_u.vehicle.hull_max

        self.action_space = spaces.Box(-1.0, 1.0, shape=(1 + self.n,), dtype=np.float32)
        self.observation_space = spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float32)

        self._task: Task | None = None
        self._R_d = np.eye(3)
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        self._render_sim: MujocoModel | None = None
        self._hold_sim: MujocoModel | None = None

    def _check_options(self, o: HoverConfigOptions) -> None:
        """Refuse bad arguments (UserInputError naming the argument) before anything is built."""
        if o.render_mode is not None and o.render_mode not in self.metadata["render_modes"]:
            raise UserInputError(
                f"render_mode: expected None or one of {self.metadata['render_modes']}, got {o.render_mode!r}"
            )
        for name, value in o.weights.items():
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise UserInputError(f"{name}: expected a finite non-negative number, got {value!r}")
            if value > MAX_WEIGHT:
                raise UserInputError(f"{name}: expected a number in [0, {MAX_WEIGHT:g}], got {value!r}")
        if not (isinstance(o.yaw_range, (int, float)) and 0 < o.yaw_range <= math.pi):
            raise UserInputError(f"yaw_range: expected a number in (0, pi], got {o.yaw_range!r}")
        if int(o.dynamics_steps) != o.dynamics_steps or o.dynamics_steps < 1:
            raise UserInputError(f"dynamics_steps: expected a positive integer, got {o.dynamics_steps!r}")
        if not isinstance(o.arm_panel, bool):
            raise UserInputError(f"arm_panel: expected a bool, got {o.arm_panel!r}")

    # ------------------------------------------------------------------------------ tasks
    @property
    def task(self) -> Task | None:
        """The current task (None before the first reset)."""
        return self._task

    def _require_task(self, what: str) -> Task:
        if self._task is None:
            raise RuntimeError(f"call reset() before {what}")
        return self._task

    def _sample_task(self) -> Task:
        rng, dist = self.np_random, self.distribution
        pose = rng.uniform(dist.bounds[:, 0], dist.bounds[:, 1])
        w = float(dist.weights[int(rng.integers(len(dist.weights)))])
        return Task(pose=pose, w=w)

    def _task_from_options(self, options: dict) -> Task:
        if not isinstance(options, dict):
            raise UserInputError(f"options: expected a dict, got {type(options).__name__}")
        unknown = sorted(set(options) - set(_OPTION_KEYS))
        if unknown:
            raise UserInputError(f"options: unknown key(s) {unknown} (expected some of {list(_OPTION_KEYS)})")
        if "task" in options:
            task = options["task"]
            if not isinstance(task, Task):
                raise UserInputError(f"options['task']: expected a uvms_gym.tasks.Task, got {type(task).__name__}")
            if len(options) > 1:
                raise UserInputError("options['task']: give either a Task or the fields pose/w/force_axis/moment_axis")
            options = task.to_dict()
        sampled = self._sample_task()
        pose = check_vector(options["pose"], 6, "options['pose']") if "pose" in options else sampled.pose
        if "pose" in options and np.abs(pose[:3]).max() > MAX_POSE_DISTANCE:
            raise UserInputError(
                f"options['pose']: the EE position must lie within +-{MAX_POSE_DISTANCE:g} m of the origin, "
                f"got {pose[:3].tolist()}"
            )
        w = check_weight(options["w"], "options['w']") if "w" in options else sampled.w
        axes = [
            check_axis(options[k], f"options['{k}']") if k in options else np.array([1.0, 0.0, 0.0])
            for k in _OPTION_KEYS[2:4]
        ]
        return Task(pose=np.array(pose, dtype=float), w=w, force_axis=axes[0], moment_axis=axes[1])

    def _observation(self) -> tuple[np.ndarray, bool]:
        return self.decoder.observation(self._require_task("the observation"))

    def _task_info(self) -> dict[str, Any]:
        t = self._require_task("the task info")
        return {
            "task_pose": t.pose.copy(),
            "task_w": float(t.w),
            "task_force_axis": t.force_axis.copy(),
            "task_moment_axis": t.moment_axis.copy(),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        task = self._sample_task() if options is None else self._task_from_options(options)
        self._task = task
        self._R_d = rpy_to_matrix(task.pose[3:6])
        self._last = None
        obs, clipped = self._observation()
        info = self._task_info()
        info["obs_clipped"] = clipped
        info["is_success"] = False
        return obs, info

    # ----------------------------------------------------------------------------- actions
    def _check_action(self, action) -> np.ndarray:
        a = check_vector(action, 1 + self.n, "action")
        return np.clip(a, -1.0, 1.0)

    def configuration(self, action) -> tuple[np.ndarray, np.ndarray]:
        """The (eta, q) an action stands for, for the current task (position closed analytically)."""
        eta, q, _ = self._configuration(self._check_action(action))
        return eta, q

    def _configuration(self, a: np.ndarray):
        if self._task is None:
            raise RuntimeError("call reset() before step(), evaluate() or configuration()")
        eta, q, st, Rz = self.decoder.configuration(self._task, a)
        return eta, q, (st, Rz)

    def action_from_configuration(self, eta, q) -> np.ndarray:
        """The action whose configuration has the yaw of ``eta`` and the joint angles ``q`` (clipped to [-1, 1]).

        The vehicle position and roll/pitch of ``eta`` are not part of the action (the position
        follows from the task, roll = pitch = 0).
        """
        if self._task is None:
            raise RuntimeError("call reset() before action_from_configuration()")
        eta, q = check_vector(eta, 6, "eta"), check_vector(q, self.n, "q")
        return self.decoder.action(self._task, eta, q)

    # --------------------------------------------------------------------- warm-start helpers
    def observe(self, task: Task) -> np.ndarray:
        """Make ``task`` current (no episode bookkeeping) and return its observation.

        The lean path the warm-start policy and the nearest-neighbour memory use per solve.
        """
        self._task = task
        self._R_d = rpy_to_matrix(task.pose[3:6])
        self._last = None
        return self._observation()[0]

    def decode(self, action, slack: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(eta, q, lam, thrust) of an action for the current task: the configuration and the
        exact fixed-configuration LP's wrench and thrusts, without the reward terms.

        ``slack`` > 0 lets the unactuated allocation rows be off by up to ``slack`` (N or N m;
        :meth:`WrenchLP.solve <uvms_gym.statics.WrenchLP.solve>`): what NLP starts use.
        """
        if self._task is None:
            raise RuntimeError("call reset() before decode()")
        eta, q, lam, thrust = self.decoder.decode(self._task, self._check_action(action), slack)
        return eta, q, lam, thrust

    # ------------------------------------------------------------------------------ reward
    def evaluate(self, action) -> tuple[float, dict[str, Any]]:
        """Reward and info of an action for the current task, without ending the episode."""
        a = self._check_action(action)
        eta, q, (st, Rz) = self._configuration(a)
        sc, wts = self.scene, self.weights

        # Orientation error: the angle of R_d^T R_E, robust near 0 and pi.
        M = self._R_d.T @ (Rz @ st.R_E)
        vee = 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])
        orientation_error = math.atan2(math.sqrt(float(vee @ vee)), 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0))

        task = self._require_task("evaluate()")
        res = self.decoder.wrench(task, eta, q, st)
        margin = res.objective if res.feasible else 0.0
        infeasibility = 0.0 if res.feasible else res.roll_imbalance + res.thrust_excess + res.torque_excess

        # Clearances (as in verify_configuration), level vehicle.
        corners = eta[:3] + self._corners @ Rz.T
        panel = max(0.0, float(corners[:, 0].max()) - (sc.panel_x - sc.panel_clearance))
        seabed = max(0.0, float(corners[:, 2].max()) - (sc.seabed_z - sc.seabed_clearance))
        o = st.origins  # in {V}: the arm-hull distances need no transformation
        pts = np.vstack([o[2:], 0.5 * (o[1:-1] + o[2:])])
        if len(pts):
            gap = np.maximum(0.0, np.maximum(self._hull_lo - pts, pts - self._hull_hi))
            arm_hull = max(0.0, sc.arm_hull_clearance - float(np.sqrt((gap * gap).sum(axis=1)).min()))
            # Arm points and the EE (at the task position) on the UVMS side of the panel plane (v1).
            front = max(float((eta[0] + pts @ Rz[0, :]).max()), float(task.pose[0]))
        else:  # a 1-joint arm has only the mount frames {0}, {1}, which the NLP leaves out too: the EE alone
            arm_hull, front = 0.0, float(task.pose[0])
        arm_panel = max(0.0, front - sc.panel_x) if self.arm_panel else 0.0
        clearance = panel + seabed + arm_hull + arm_panel

        terms = {
            "reward_margin": wts["margin_weight"] * margin,
            "reward_orientation": -wts["orientation_weight"] * orientation_error,
            "reward_actuation": -wts["actuation_weight"] * infeasibility,
            "reward_clearance": -wts["clearance_weight"] * clearance,
        }
        reward = float(sum(terms.values()))
        thrust = np.clip(res.thrust, self.decoder.u_lo, self.decoder.u_hi)
        info: dict[str, Any] = {
            "margin": float(margin),
            "feasible": bool(res.feasible),
            "lam": res.lam.copy(),
            "thrust": thrust,
            "joint_torque": np.array(res.joint_torque, dtype=float),
            "orientation_error": float(orientation_error),
            "actuation_infeasibility": float(infeasibility),
            "roll_imbalance": res.roll_imbalance,
            "thrust_excess": res.thrust_excess,
            "torque_excess": res.torque_excess,
            "panel_violation": panel,
            "seabed_violation": seabed,
            "arm_hull_violation": arm_hull,
            "arm_panel_violation": arm_panel,
            "clearance_violation": clearance,
            "is_success": bool(res.feasible and clearance <= TOLERANCE and orientation_error <= TOLERANCE),
            **terms,
            "eta": eta,
            "q": q,
            "x0": self.problem.pack(eta, q, res.lam, thrust),
            **self._task_info(),
        }
        self._last = (eta.copy(), q.copy())
        if self.dynamics_check:
            info.update(self._hold(eta, q, res, st, Rz))
        return reward, info

    def step(self, action):
        reward, info = self.evaluate(action)
        obs, clipped = self._observation()
        info["obs_clipped"] = clipped
        return obs, reward, True, False, info

    # ---------------------------------------------------------------------------- MuJoCo
    def _hold(self, eta, q, res, st, Rz) -> dict[str, Any]:
        """Hold the configuration in MuJoCo (open water) with the LP's actuation and wrench; report the drift."""
        from ..models.mujoco_model import MujocoModel

        if self._hold_sim is None:
            self._hold_sim = MujocoModel(self.spec_uvms, scene=None)
        sim = self._hold_sim
        task = self._require_task("the dynamics check")
        if res.feasible:
            R_E = Rz @ st.R_E
            h_e = np.concatenate([res.lam[0] * (R_E @ task.force_axis), res.lam[1] * (R_E @ task.moment_axis)])
        else:
            h_e = np.zeros(6)
        ctrl = np.concatenate(
            [
                np.clip(res.thrust, self.decoder.u_lo, self.decoder.u_hi),
                np.clip(res.joint_torque, -self.spec_uvms.arm.torque_limits, self.spec_uvms.arm.torque_limits),
            ]
        )
        sim.set_state(eta, q)
        p0, _ = sim.fk(eta, q)
        sim.step(ctrl, ee_wrench=h_e, n_steps=self.dynamics_steps)
        eta1, q1, _ = sim.state()
        p1, _ = sim.fk(eta1, q1)
        d_eta = eta1 - eta
        d_eta[3:] = [wrap_angle(x) for x in d_eta[3:]]
        return {"drift": float(np.linalg.norm(p1 - p0)), "drift_eta": d_eta, "drift_q": q1 - q}

    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                "Set render_mode='rgb_array' when making the environment."
            )
            return None
        from ..models.mujoco_model import MujocoModel

        if self._render_sim is None:
            self._render_sim = MujocoModel(self.spec_uvms, scene=self.scene)
        render_sim = self._render_sim
        if self._last is not None:
            eta, q = self._last
        elif self._task is not None:
            eta, q, _ = self._configuration(np.zeros(1 + self.n))
        else:
            eta = np.array([-1.5, 0.0, 0.0, 0.0, 0.0, 0.0])
            q = 0.5 * (self.spec_uvms.arm.joint_lower + self.spec_uvms.arm.joint_upper)
        render_sim.set_state(eta, q)
        return render_sim.render(self.width, self.height, self.camera)

    # ------------------------------------------------------------------------ copy / pickle
    def __getstate__(self) -> dict[str, Any]:
        """The constructor's arguments and the episode state: the NLP and the MuJoCo models are rebuilt."""
        return {
            "init_kwargs": self.options.kwargs(),
            "np_random": self._np_random,
            "np_random_seed": getattr(self, "_np_random_seed", None),
            "task": self._task,
            "last": self._last,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        type(self).__init__(self, **state["init_kwargs"])
        self._np_random, self._np_random_seed = state["np_random"], state["np_random_seed"]
        self._task, self._last = state["task"], state["last"]
        if self._task is not None:
            self._R_d = rpy_to_matrix(self._task.pose[3:6])

    def close(self):
        # MujocoModel.render opens and closes its renderer per image; dropping the models frees MuJoCo memory.
        self._render_sim = None
        self._hold_sim = None
