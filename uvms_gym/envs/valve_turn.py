"""ValveTurn-v0: the Gymnasium adapter over the valve physics, task and set-point controller.

Three parts, as dm_control separates Physics, Task and Environment:
:class:`~uvms_gym.envs._valve_sim.ValveSim` (MuJoCo model with the grasp weld),
:class:`~uvms_gym.envs.valve_task.ValveTask` (reset randomisation, observation, reward,
termination) and :class:`~uvms_gym.envs.setpoint_controller.SetpointController` (gains, control
law). :class:`ValveTurnEnv` validates arguments, options and actions and calls them in order.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..errors import UserInputError
from ..models.rendering import CameraConfig, Renderer
from ..scene import VALVE_PANEL, Scene, get_scene
from ..spec import DEFAULT_SPEC, UVMSSpec, load_spec, spec_hash
from ..validation import check_scalar, check_vector
from ._valve_sim import ValveSim
from .options import EnvOptions, option, signature, with_arguments
from .setpoint_controller import CONTROLLERS, SetpointController
from .valve_task import MAX_CURRENT, MAX_CURRENT_SIGMA, MAX_TARGET_ANGLE, StepEvents, ValveTask

__all__ = [
    "ValveTurnEnv",
    "ValveTurnOptions",
    "V0_DEFAULTS",
    "WEIGHT_NAMES",
    "DEFAULT_START",
    "RECORDED_STARTS",
    "StartConfigurationError",
    "MAX_WORKSPACE",
    "MAX_WEIGHT",
]

MAX_WORKSPACE = 100.0  # m, |each workspace bound|: the scene is a few metres across
MAX_WEIGHT = 1e6  # per reward weight: the terms (<= ~10 units each) then sum to a finite reward


class StartConfigurationError(UserInputError, RuntimeError):
    """No start configuration exists for this spec and scene (a UserInputError: the CLI's one-line error).

    Also a RuntimeError, which this failure raised before.
    """


# The start configuration of the default spec: a HoverProblem optimum (local) for the EE at the
# valve handle, pointing into the panel (pose 0, w = 0.9: thesis case 1's goal), recorded so that
# the env's start never depends on the solver. Other specs find one at construction.
DEFAULT_START = {
    "girona500_arm5e": (
        np.array([-1.24769192, 0.30696181, -0.16625466, 0.0, 0.0, -0.42166744]),
        np.array([0.42166744, 0.84079633, 0.73, 0.0]),
    )
}

# Recorded nominal-start optima of shipped specs in shipped scenes, keyed by (spec_hash, scene name)
# and used only where the scene is the shipped one of that name: the start stays bit-identical
# whatever the solver's numerics (the envs' golden rollouts depend on it).
RECORDED_STARTS = {
    ("fb197c6566a9c63402984f6040eeeb41b57265684ef5f9d7f0df120aaba8f654", "bluerov2_heavy_alpha5"): (
        np.array([-0.5602430935777811, -1.4510236383772726e-13, -0.052005077524503486, 0.0, 0.0, 0.0]),
        np.array([3.141592653592817, 2.819879576064755, 2.8198795760647553, 2.0943951023962186]),
    ),
    ("fb197c6566a9c63402984f6040eeeb41b57265684ef5f9d7f0df120aaba8f654", "valve_panel"): (
        np.array([-0.5602323956576222, -1.4510236547566576e-13, -0.051806182159733385, 0.0, 0.0, 0.0]),
        np.array([3.1415926535928045, 2.8185579048099494, 2.81855790480995, 2.094395102396206]),
    ),
}

WEIGHT_NAMES = (
    "turn_weight",
    "distance_weight",
    "effort_weight",
    "saturation_weight",
    "grasp_bonus",
    "success_bonus",
    "failure_penalty",
)
_BOUND = " (see Rewards; in [0, 1e6], ``MAX_WEIGHT``: the reward stays finite)"


@dataclass(frozen=True)
class ValveTurnOptions(EnvOptions):
    """The arguments of ValveTurn (every version; each version's defaults are an instance of it)."""

    spec: str | UVMSSpec = option(DEFAULT_SPEC, "spec name, TOML path or :class:`UVMSSpec`")
    control: str = option("torque", '``"torque"`` or ``"setpoint"`` (see Action Space)')
    frame_skip: int = option(20, "physics steps (``timestep`` = 2 ms) per env step (25 Hz agent)")
    target_angle: float = option(math.pi / 2, "rad, the valve angle to reach (within +-4 pi)", shown="pi/2")
    angle_tolerance: float = option(0.05, "rad, the angle error that counts as success")
    grasp_tolerance: float = option(0.03, "m, EE-to-handle distance that triggers the grasp")
    current_speed: tuple[float, float] = option(
        (0.0, 0.2), "m/s, range of the current's constant part (0 <= low <= high <= 5 m/s)"
    )
    current_sigma: float = option(0.03, "m/s, the OU variation's standard deviation per axis (at most 1)")
    current_tau: float = option(
        10.0, "s, the OU correlation time (at least the env step ``dt``, where the discrete OU update stays stable)"
    )
    observe_current: bool = option(
        True, "include the true current in the observation (False: the agent must cope unseen)"
    )
    setpoint_step: tuple[float, float, float] = option(
        (0.02, 0.04, 0.08), "max set-point change per step: m (x, y, z), rad (yaw), rad (joints)"
    )
    turn_weight: float = option(10.0, "weight of the valve-turn term" + _BOUND)
    distance_weight: float = option(1.0, "weight of the EE-to-handle distance term" + _BOUND)
    effort_weight: float = option(0.05, "weight of the actuator-effort cost" + _BOUND)
    saturation_weight: float = option(0.1, "weight of the saturation cost" + _BOUND)
    grasp_bonus: float = option(2.0, "paid on the grasp" + _BOUND)
    success_bonus: float = option(10.0, "paid on success" + _BOUND)
    failure_penalty: float = option(10.0, "charged on a collision or on leaving the workspace" + _BOUND)
    workspace: tuple = option(
        ((-4.0, 0.15), (-3.0, 3.0), (-2.5, 1.7)),
        "m, the vehicle-position box in {I} that ends an episode when left; bounds within +-100 m (``MAX_WORKSPACE``)",
    )
    scene: str | Scene = option(
        "valve_panel",
        'a shipped scene name (e.g. ``"bluerov2_heavy_alpha5"``), a scene TOML path or a '
        ":class:`~uvms_gym.scene.Scene`: panel, seabed, clearances and the valve's friction and damping",
    )
    render_mode: str | None = option(
        None,
        '``"rgb_array"`` (offscreen; headless needs MUJOCO_GL=osmesa or egl) or ``"human"`` '
        "(passive viewer, needs a display)",
    )
    width: int = option(640, "image width, pixels")
    height: int = option(480, "image height, pixels")
    camera: str = option("overview", 'MuJoCo camera (``"overview"``, ``"side"``, ``"wide"``)')
    controller: str = option(
        "reference",
        '``"reference"`` (the Girona500-tuned PD gains, scaled down for the zero-order hold) or ``"spec"`` '
        "(PID gains placed from the spec's inertia, damping and thrust/torque limits, with anti-windup); "
        "set-point mode only",
    )
    start: tuple | None = option(
        None,
        "``(eta, q)``: the start configuration (6-vector, m and rad; n joint angles within their limits) "
        "instead of the one found from the spec and scene (see Starting State)",
    )
    policy: Any = option(
        None,
        "a warm-start policy (a path of a ``train`` output's ``warm_start``, or a loaded "
        ":class:`~uvms_gym.policies.warm_start.WarmStart`) that seeds the start configuration's search "
        "(default: the policy shipped for the spec, if any)",
    )

    @property
    def weights(self) -> dict[str, float]:
        """The reward weights by name."""
        return {name: getattr(self, name) for name in WEIGHT_NAMES}


V0_DEFAULTS = ValveTurnOptions()


def _display_available() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _check_start(start, spec: UVMSSpec) -> tuple[np.ndarray, np.ndarray]:
    """The ``start`` argument: (eta, q) with a 6-vector eta and n joint angles within their limits."""
    if not isinstance(start, (tuple, list)) or len(start) != 2:
        raise UserInputError(f"start: expected (eta, q), a 6-vector and {spec.n_joints} joint angles, got {start!r}")
    eta = check_vector(start[0], 6, "start[0] (eta)")
    q = check_vector(start[1], spec.n_joints, "start[1] (q)")
    lo, hi = spec.arm.joint_lower, spec.arm.joint_upper
    bad = np.flatnonzero((q < lo) | (q > hi))
    if bad.size:
        i = int(bad[0])
        raise UserInputError(
            f"start[1] (q): joint {i + 1} at {q[i]:g} rad is outside its limits [{lo[i]:g}, {hi[i]:g}] rad"
        )
    return eta, q


def _start_policy(spec: UVMSSpec, policy):
    """The warm-start policy that seeds the start search: ``policy`` (a path is loaded for ``spec``),
    else the one shipped for ``spec``, else None."""
    from ..policies.card import PolicyLoadError
    from ..policies.warm_start import WarmStart, policy_for_spec

    if policy is not None:
        return WarmStart.load(Path(policy), spec=spec) if isinstance(policy, (str, os.PathLike)) else policy
    try:
        return WarmStart.load(policy_for_spec(spec), spec=spec)
    except PolicyLoadError:
        return None


def _start_configuration(
    spec: UVMSSpec, sim: ValveSim, handle: np.ndarray, start=None, policy=None
) -> tuple[np.ndarray, np.ndarray]:
    """A level hovering configuration with the EE at the handle, pointing into the panel (+x).

    In order: ``start`` (validated); the recorded default start (still valid for the spec) or a
    recorded optimum (:data:`RECORDED_STARTS`); the optimum from the nominal start; the optimum found by
    :func:`~uvms_gym.optim.multistart.find_configuration` (the policy's start, a geometric cold
    start, then seeded random ones). Nothing found: :class:`StartConfigurationError`.
    """
    if start is not None:
        return _check_start(start, spec)
    if policy is not None:
        policy = _start_policy(spec, policy)  # a bad path or a policy for another spec: refused now
    if spec.name in DEFAULT_START and sim.scene == VALVE_PANEL:
        eta, q = DEFAULT_START[spec.name]
        p, R = sim.fk(eta, q)
        if np.linalg.norm(p - handle) < 1e-3 and R[0, 0] > 0.999:  # still valid for this (possibly edited) spec
            return eta.copy(), q.copy()
    recorded = RECORDED_STARTS.get((spec_hash(spec), sim.scene.name))
    if recorded is not None and sim.scene == get_scene(sim.scene.name):
        return recorded[0].copy(), recorded[1].copy()
    from ..optim.problem import HoverProblem  # only for other specs

    problem = HoverProblem(spec, scene=sim.scene)
    pose = np.concatenate([handle, np.zeros(3)])
    sol = problem.solve(pose, w=0.9)
    if not sol.success:
        from ..optim.multistart import find_configuration

        sol = find_configuration(problem, pose, policy=_start_policy(spec, policy), k=8, seed=0)
    if not sol.success:
        raise StartConfigurationError(
            f"spec '{spec.name}': no hovering configuration with the EE at the valve of scene '{sim.scene.name}' "
            f"(route {sol.route or 'cold'}: {sol.message}); check that the vehicle can hover there (thrust limits against its net buoyancy, "
            "the arm's reach past the hull to the panel) or pass start=(eta, q)"
        )
    return sol.eta.copy(), sol.q.copy()


def _check_render_mode(render_mode: str | None) -> None:
    if render_mode is not None and render_mode not in ("rgb_array", "human"):
        raise UserInputError(f"render_mode: expected None, 'rgb_array' or 'human', got {render_mode!r}")
    if render_mode == "human" and not _display_available():
        raise RuntimeError(
            "render_mode='human' needs a display for mujoco.viewer (none found: DISPLAY/WAYLAND_DISPLAY unset); "
            "use render_mode='rgb_array' on a headless machine"
        )


def _check_ranges(o: ValveTurnOptions) -> None:
    """The current's speed range, the set-point step and the workspace box."""
    speed = check_vector(o.current_speed, 2, "current_speed")
    if speed[0] < 0 or speed[1] < speed[0] or speed[1] > MAX_CURRENT:
        raise UserInputError(
            f"current_speed: expected (low, high) with 0 <= low <= high <= {MAX_CURRENT:g} m/s, got {tuple(speed)}"
        )
    step = check_vector(o.setpoint_step, 3, "setpoint_step")
    if np.any(step <= 0):
        raise UserInputError(f"setpoint_step: expected positive numbers, got {tuple(step)}")
    workspace = o.workspace
    box = np.asarray(workspace, dtype=float)
    if box.shape != (3, 2) or not np.all(np.isfinite(box)) or np.any(box[:, 0] >= box[:, 1]):
        raise UserInputError(f"workspace: expected ((xmin, xmax), (ymin, ymax), (zmin, zmax)), got {workspace!r}")
    if np.abs(box).max() > MAX_WORKSPACE:
        raise UserInputError(f"workspace: expected bounds within +-{MAX_WORKSPACE:g} m, got {box.tolist()}")


def _valve_scene(scene: str | Scene) -> Scene:
    try:
        scene_obj = get_scene(scene)
    except (ValueError, OSError) as exc:
        raise UserInputError(str(exc) if str(exc).startswith("scene") else f"scene: {exc}") from None
    if scene_obj is None:
        raise UserInputError("scene: ValveTurn needs a valve panel scene, got None")
    return scene_obj


class ValveTurnEnv(gym.Env):
    """Reach, grasp and turn a T-bar valve with the Girona500 + ARM 5E in MuJoCo, against a current.

    ## Description

    The UVMS (vehicle with 5 thrusters, roll unactuated, and a 4-joint arm) hovers in front of
    the vertical valve panel of :mod:`uvms_gym.scene` (panel plane x = 0.15 m facing -x, valve
    head at the origin of {I}, NED: z down). The valve is a T-bar on a hinge along the {I} x
    axis with dry friction and damping. The agent must bring the gripper (the EE site) to the
    handle centre, where it grasps automatically, and turn the valve to a target angle (a
    quarter turn by default), while a water current pushes the vehicle through its hydrodynamic
    damping. The physics is :class:`uvms_gym.models.mujoco_model.MujocoModel` (hydrostatics at
    each body's centre of buoyancy, linear + quadratic damping relative to the current, added
    mass, thruster geometry reproducing the TCM exactly).

    **Grasp mechanism.** The model carries a weld equality between the last arm link and the
    valve body, inactive at first. When the EE site comes within ``grasp_tolerance`` (3 cm) of
    the handle centre, the weld is activated at the current relative pose (``model.eq_data`` is
    rewritten, ``data.eq_active`` set), so the gripper holds the T-bar where it is, without a
    snap. The gripper never collides with the valve (a contact exclusion), only with the panel
    and seabed; the grasp lasts until the episode ends.

    **Current.** At reset a constant current of speed uniform in ``current_speed`` (m/s) and a
    uniformly random horizontal direction is drawn; an Ornstein-Uhlenbeck variation (stationary
    standard deviation ``current_sigma`` m/s per axis, correlation time ``current_tau`` s) is
    added at every env step. It acts through the damping model (``sim.current``).

    ## Action Space

    ``control="torque"`` (default): ``Box(-1, 1, (9,), float32)``: 5 thruster commands then 4
    joint torques, each scaled to its MuJoCo ctrlrange piecewise linearly so that 0 is no
    force: ``ctrl = a * hi`` for a >= 0 and ``ctrl = -a * lo`` for a < 0 (thrusts in
    [-104.659, 95.122] N, joint torques within [30, 70, 40, 10] N m).

    ``control="setpoint"``: ``Box(-1, 1, (8,), float32)``: a normalised change of the
    configuration set-point [x, y, z, yaw, q1..q4], scaled by ``setpoint_step`` (default 0.02 m,
    0.04 rad, 0.08 rad per env step), tracked by a built-in controller evaluated once per env
    step (zero-order hold over ``frame_skip`` physics steps):

    * vehicle: PD on the pose error in the body frame (position R^T (p_sp - p), attitude the
      rotation vector of R^T R_sp with R_sp = Rz(yaw_sp), i.e. roll and pitch set-points 0) plus
      compensation of the restoring force g_v from :meth:`MujocoModel.restoring`, allocated by
      the pseudo-inverse of the TCM and clipped to the thrust limits (roll stays passive);
    * joints: PD on the joint error plus gravity/buoyancy compensation g_m, clipped to the motor
      limits.

    Gains (``controller="reference"``, the default in v0 and v1; ``"spec"`` gives ValveTurn-v2's PID
    from the platform's numbers, :func:`~uvms_gym.envs.setpoint_controller.spec_gains`): vehicle Kp = [450, 450, 450] N/m and [0, 160, 160] N m/rad (roll, pitch, yaw), Kd =
    [500, 500, 500] N s/m and [0, 150, 150] N m s/rad; joints Kp = [40, 40, 20, 10] N m/rad, Kd =
    [4, 4, 0.5, 0] N m s/rad (the light wrist joints rely on their joint damping; the gains keep
    the loop stable under the 40 ms hold).

    The set-point is clipped to the joint limits and to within 0.3 m / 0.5 rad of the current
    vehicle pose. NaN/inf actions or a wrong shape raise ``ValueError``; finite values outside
    [-1, 1] are clipped.

    ## Observation Space

    ``Box(-1, 1, (34,), float32)`` (31 with ``observe_current=False``); every entry is a documented quantity divided by a scale
    and clipped to [-1, 1]:

    | index | observation | scale |
    |---|---|---|
    | 0-2 | vehicle position, normalised to the workspace box | box centre / half-size |
    | 3-8 | sin, cos of vehicle roll, pitch, yaw | 1 |
    | 9-11 | body linear velocity v1 ({V}) | 1 m/s |
    | 12-14 | body angular velocity v2 ({V}) | 1 rad/s |
    | 15-18 | joint angles, normalised to their limits | limits |
    | 19-22 | joint velocities | 2 rad/s |
    | 23-25 | handle centre minus EE position, {I} | 1 m |
    | 26-27 | sin, cos of the valve angle | 1 |
    | 28 | valve angular velocity | 2 rad/s |
    | 29 | target angle minus valve angle | pi rad |
    | 30 | grasp flag (1 when the weld is active) | 1 |
    | 31-33 | water current in {V} (an ideal current estimate; left out with ``observe_current=False``) | 0.5 m/s |

    ``env.observation_structure`` (the task's) maps the names ``vehicle_position``,
    ``attitude_sincos``, ``body_velocity``, ``joint_angles``, ``joint_velocities``,
    ``handle_minus_ee``, ``valve_angle_sincos_rate``, ``angle_error``, ``grasp`` and ``current``
    to their slices of the observation.

    ## Rewards

    Per env step, with e = target_angle - valve_angle:

    ``reward = turn_weight * (|e_prev| - |e|) - distance_weight * d_EE - effort_weight * effort
    - saturation_weight * saturation + grasp_bonus [on grasp] + success_bonus [on success]
    - failure_penalty [on collision or leaving the workspace]``

    * ``|e_prev| - |e|``: rad of valve rotation toward the target during the step;
    * ``d_EE``: m, distance from the EE site to the handle centre;
    * ``effort``: mean over the 9 actuators of (ctrl / limit)^2, the limit on the side of the
      command's sign (0..1);
    * ``saturation``: fraction of actuators commanded within 1 % of a limit.

    Defaults: turn_weight 10, distance_weight 1, effort_weight 0.05, saturation_weight 0.1,
    grasp_bonus 2, success_bonus 10, failure_penalty 10. ``info`` carries each weighted term
    (``reward_turn``, ``reward_distance``, ``reward_effort``, ``reward_saturation``,
    ``reward_grasp``, ``reward_success``, ``reward_failure``) and the raw quantities.

    ## Starting State

    The vehicle hovers level and at rest near the hovering optimum for the EE at the handle
    (``DEFAULT_START``), with the yaw perturbed by U(-0.1, 0.1) rad, the joints by U(-0.05,
    0.05) rad (within limits), and the EE displaced from the handle centre by a random vector of
    length U(0.1, 0.3) m pointing away from the panel (its x component <= -0.05 m); the vehicle
    position follows. The valve starts at angle 0 and at rest; the current is drawn as above.
    The start configuration is ``start`` if given; else a recorded one (the shipped specs in their
    scenes); else the HoverProblem optimum (w = 0.9) for the EE at the handle from the nominal
    start; else the first one :func:`~uvms_gym.optim.multistart.find_configuration` finds (the
    ``policy``'s start or the policy shipped for the spec, the geometric cold start, 8 seeded random
    starts). ``reset(options=...)`` accepts ``"target_angle"`` (rad, within +-4 pi), ``"current"`` (a
    constant 3-vector in {I}, m/s, replacing the random mean; at most ``MAX_CURRENT`` = 5 m/s in
    norm, the strongest tidal streams) and ``"ee_offset"`` (3-vector, m, the EE start offset from
    the handle centre; handle + offset must lie inside the ``workspace`` box, e.g. x in [-4, 0.15],
    y in [-3, 3], z in [-2.5, 1.7] m for the default box and handle). An unknown key or a value
    outside these ranges raises ``ValueError`` naming the option and the range, before anything
    is drawn or changed.

    ## Episode End

    * terminated, success: grasped and |e| <= ``angle_tolerance`` (0.05 rad);
    * terminated, failure: a vehicle hull touches the panel, valve or seabed, or the vehicle
      leaves the workspace box x in [-4, 0.15], y in [-3, 3], z in [-2.5, 1.7] m;
    * truncated: after ``max_episode_steps`` = 1000 env steps (40 s at the default
      ``frame_skip`` = 20 and 2 ms physics steps, i.e. a 25 Hz agent), by the TimeLimit of the registration.

    ``info`` reports ``success`` (also as ``is_success``, from ``reset()`` too), ``collision``, ``out_of_workspace``, ``grasped``,
    ``valve_angle``, ``ee_distance``, ``effort``, ``saturation`` and the current.

    ## Arguments

    ```python
    gymnasium.make("uvms_gym/ValveTurn-v0", control="setpoint", current_speed=(0.0, 0.5), observe_current=False)
    ```

    {ARGUMENTS}

    The defaults are :data:`V0_DEFAULTS` (a :class:`ValveTurnOptions`; the env keeps its bound
    arguments in ``options``).

    Attributes of interest: ``sim`` (the :class:`~uvms_gym.envs._valve_sim.ValveSim`, a
    ``MujocoModel``: ``sim.state()``, ``sim.model``, ``sim.data``), ``task`` (the
    :class:`~uvms_gym.envs.valve_task.ValveTask`: randomisation, observation, reward,
    termination), ``controller`` (the
    :class:`~uvms_gym.envs.setpoint_controller.SetpointController`; its ``setpoint`` is the
    controller's state), ``dt`` (s per env step), ``weights`` (the reward weights).

    The 1000-step limit is the registration's ``max_episode_steps``: an env constructed directly
    (``ValveTurnEnv(...)``, not ``gymnasium.make``) never truncates; wrap it in
    ``gymnasium.wrappers.TimeLimit`` yourself. ``copy.deepcopy`` and pickle (cloudpickle too)
    give an env that steps bit-identically to the original; the pickle holds the spec, the
    arguments and the MuJoCo state (about 10 kB), not the compiled model.

    A spec and scene with no hovering configuration at the valve raise
    :class:`StartConfigurationError` (a ``ValueError``, one line) naming the spec and the scene;
    ``start=(eta, q)`` supplies one.

    ## Version History

    * v0 (revision, same id): ``controller`` (``"reference"``, these gains; ``"spec"``: ValveTurn-v2's
      PID from the spec), ``start`` and ``policy`` arguments; a spec whose nominal start solve fails
      gets its start from the multistart search instead of an error. Dynamics unchanged.
    * v0 (revision, same id): ``info["is_success"]`` (from ``reset()`` and ``step()``, equal to
      ``success``); the arguments come from :class:`ValveTurnOptions`. Dynamics unchanged.
    * v0 (revision, same id): arguments and reset options bounded to physical ranges (above);
      the dynamics of every accepted input are unchanged.
    * v0 (revision, same id): ``scene`` argument; set-point gains bounded per DOF by the
      zero-order-hold limits of :class:`~uvms_gym.envs.setpoint_controller.SetpointController`
      (identical gains, hence identical dynamics, for the default spec and scene).
    * v0: initial version. Kept registered and unchanged for reproducibility; new work should
      use ``uvms_gym/ValveTurn-v1`` (:class:`~uvms_gym.envs.valve_turn_v1.ValveTurnV1Env`:
      a reward that never pays for crashing, the set-point offset observed, ``is_success``).
    """

    metadata = {
        "render_modes": ["rgb_array", "human"] if _display_available() else ["rgb_array"],
        "render_fps": 25,
    }
    _task_cls: type[ValveTask] = ValveTask
    defaults: ClassVar[ValveTurnOptions] = V0_DEFAULTS
    __doc__ = with_arguments(__doc__, defaults)
    __signature__ = signature(defaults)

    # Controller gains (setpoint mode), kept here for callers of v0's class attributes.
    KP_VEHICLE = SetpointController.KP_VEHICLE
    KD_VEHICLE = SetpointController.KD_VEHICLE

    def __init__(self, *args: Any, **kwargs: Any):
        o = self.options = self.defaults.bind(type(self).__name__, args, kwargs)
        self._check_options(o)
        control = o.control
        self.spec_uvms = o.spec if isinstance(o.spec, UVMSSpec) else load_spec(o.spec)
        self.control = control
        self.frame_skip = int(o.frame_skip)
        self.render_mode = o.render_mode
        self.width, self.height, self.camera = int(o.width), int(o.height), str(o.camera)

        self.sim = ValveSim(self.spec_uvms, scene=_valve_scene(o.scene))
        sim = self.sim
        self.n, self.p = self.spec_uvms.n_joints, self.spec_uvms.n_thrusters
        self.dt = float(sim.model.opt.timestep) * self.frame_skip
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        handle = sim.data.xpos[sim.body_valve].copy()
        start = _start_configuration(self.spec_uvms, sim, handle, o.start, o.policy)
        self.task = self._task_cls(
            sim,
            start,
            self.dt,
            target_angle=float(o.target_angle),
            angle_tolerance=float(o.angle_tolerance),
            grasp_tolerance=float(o.grasp_tolerance),
            current_speed=check_vector(o.current_speed, 2, "current_speed"),
            current_sigma=float(o.current_sigma),
            current_tau=float(o.current_tau),
            observe_current=bool(o.observe_current),
            workspace=np.asarray(o.workspace, dtype=float),
            weights={k: float(v) for k, v in o.weights.items()},
            control=control,
        )
        sim.set_state(*start)  # the controller's gain bounds use the inertia at the start configuration
        self.controller = SetpointController(
            sim, check_vector(o.setpoint_step, 3, "setpoint_step"), hold=self.dt, gains=o.controller
        )

        nu = self.p + self.n
        self.action_space = spaces.Box(
            -1.0, 1.0, shape=(nu if control == "torque" else self.controller.size,), dtype=np.float32
        )
        size = self.task.observation_size
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(size,), dtype=np.float32)
        self._ctrl_lo, self._ctrl_hi = sim.ctrl_lo.copy(), sim.ctrl_hi.copy()
        self._nact = self.action_space.shape[0]
        self._act_shape = self.action_space.shape
        self._reset_done = False
        self._renderer: Renderer | None = None
        self._viewer = None

    def _check_options(self, o: ValveTurnOptions) -> None:
        """Refuse bad arguments (UserInputError naming the argument) before anything is built."""
        if o.control not in ("torque", "setpoint"):
            raise UserInputError(f"control: expected 'torque' or 'setpoint', got {o.control!r}")
        if o.controller not in CONTROLLERS:
            raise UserInputError(f"controller: expected one of {list(CONTROLLERS)}, got {o.controller!r}")
        _check_render_mode(o.render_mode)
        frame_skip = o.frame_skip
        if isinstance(frame_skip, bool) or not isinstance(frame_skip, (int, np.integer)) or frame_skip < 1:
            raise UserInputError(f"frame_skip: expected a positive integer, got {frame_skip!r}")
        self._check_positive(
            angle_tolerance=o.angle_tolerance, grasp_tolerance=o.grasp_tolerance, current_tau=o.current_tau
        )
        hold = ValveSim.TIMESTEP * int(frame_skip)  # s per env step: the OU update is stable for tau >= it
        if o.current_tau < hold:
            raise UserInputError(
                f"current_tau: expected at least the env step ({hold:g} s: frame_skip x {ValveSim.TIMESTEP:g} s), "
                f"got {o.current_tau!r}"
            )
        for name, value in o.weights.items():
            check_scalar(value, name, 0.0, MAX_WEIGHT)
        check_scalar(o.current_sigma, "current_sigma", 0.0, MAX_CURRENT_SIGMA)
        check_scalar(o.target_angle, "target_angle", -MAX_TARGET_ANGLE, MAX_TARGET_ANGLE)
        _check_ranges(o)

    @staticmethod
    def _check_positive(**values) -> None:
        for name, value in values.items():
            if check_scalar(value, name) <= 0:
                raise UserInputError(f"{name}: expected a positive number, got {value!r}")

    # Task parameters and episode state, read through the task (one owner).
    @property
    def weights(self) -> dict[str, float]:
        return self.task.weights

    @property
    def angle_tolerance(self) -> float:
        return self.task.angle_tolerance

    @property
    def grasp_tolerance(self) -> float:
        return self.task.grasp_tolerance

    @property
    def observe_current(self) -> bool:
        return self.task.observe_current

    @property
    def target_angle_default(self) -> float:
        return self.task.target_angle_default

    @property
    def workspace(self) -> np.ndarray:
        return self.task.workspace

    @property
    def observation_structure(self) -> dict[str, slice]:
        """Name -> slice of the observation vector (:attr:`ValveTask.observation_structure`)."""
        return self.task.observation_structure

    @property
    def _target(self) -> float:  # read by uvms_gym.control.intervention
        return self.task.target

    @property
    def _current_mean(self) -> np.ndarray:  # read by uvms_gym.control.intervention
        return self.task.current_mean

    # ----------------------------------------------------------------------------- reset
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = {} if options is None else options
        if not isinstance(options, dict):
            raise UserInputError(f"options: expected a dict, got {type(options).__name__}")
        eta, q = self.task.initialize_episode(self.sim, self.np_random, options)
        self.controller.reset(eta, q)
        self._reset_done = True
        obs = self._get_obs()
        info = self._get_reset_info()
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _get_reset_info(self) -> dict[str, Any]:
        sim = self.sim
        ee = sim.data.site_xpos[sim.site_ee]
        return {
            "valve_angle": float(sim.valve_angle),
            "target_angle": float(self.task.target),
            "ee_distance": float(np.linalg.norm(self.task.handle - ee)),
            "grasped": sim.grasped,
            "current": sim.current,
            "ctrl": np.zeros(sim.nu),
            "setpoint": self.controller.setpoint.copy(),
            "is_success": False,
        }

    # ------------------------------------------------------------------------------ step
    def _check_action(self, action) -> np.ndarray:
        if type(action) is np.ndarray and action.dtype.kind == "f" and action.shape == self._act_shape:
            a = action.astype(float)  # the agents' float32 arrays: the fast path
            if np.isfinite(a).all():
                return a.clip(-1.0, 1.0)
        return check_vector(action, self._nact, "action").clip(-1.0, 1.0)  # refuses with a named error

    def _ctrl_from_action(self, a: np.ndarray) -> np.ndarray:
        if self.control == "torque":
            return a * np.where(a >= 0.0, self._ctrl_hi, -self._ctrl_lo)
        return self.controller.control(a)

    def step(self, action):
        if not self._reset_done:
            raise RuntimeError("call reset() before step()")
        a = self._check_action(action)
        ctrl = self._ctrl_from_action(a)
        self.sim.advance(ctrl, self.frame_skip)
        ev = self.task.after_step(self.sim, self.np_random, ctrl)
        reward, reward_info = self._get_rew(ev)
        terminated = self.task.get_termination(ev)
        obs = self._get_obs()
        info = self._get_info(ev, ctrl, reward_info)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, info

    def _get_obs(self) -> np.ndarray:
        return self.task.get_observation(self.sim, self.controller if self.control == "setpoint" else None)

    def _get_rew(self, ev: StepEvents) -> tuple[float, dict[str, float]]:
        return self.task.get_reward(ev)

    def _get_info(self, ev: StepEvents, ctrl: np.ndarray, reward_info: dict[str, float]) -> dict[str, Any]:
        return {
            "valve_angle": ev.angle,
            "target_angle": self.task.target,
            "ee_distance": ev.dist,
            "grasped": ev.grasped,
            "success": ev.success,
            "is_success": ev.success,
            "collision": ev.collision,
            "out_of_workspace": ev.outside,
            "effort": ev.effort,
            "saturation": ev.saturation,
            "current": self.sim.current,
            "ctrl": ctrl,
            "setpoint": self.controller.setpoint.copy(),
            **reward_info,
        }

    # ------------------------------------------------------------------------ copy / pickle
    def __getstate__(self) -> dict[str, Any]:
        # The renderer and viewer hold GL contexts: a copy makes its own on its first render().
        state = self.__dict__.copy()
        state["_renderer"], state["_viewer"] = None, None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)  # the sim rebuilds its model, data and views (MujocoModel.__setstate__)

    # ------------------------------------------------------------------------------- render
    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                "Set render_mode='rgb_array' or 'human' when making the environment."
            )
            return None
        sim = self.sim
        if self.render_mode == "human":
            from mujoco import viewer as mj_viewer

            if self._viewer is None:
                self._viewer = mj_viewer.launch_passive(sim.model, sim.data)
            self._viewer.sync()
            return None
        if self._renderer is None:
            self._renderer = Renderer(sim.model, CameraConfig(self.camera, self.width, self.height))
        return self._renderer.render(sim.data)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()  # explicit: an OSMesa context left to the garbage collector may crash at exit
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
