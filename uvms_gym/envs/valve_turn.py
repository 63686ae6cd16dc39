"""ValveTurn-v0: MuJoCo dynamics of the UVMS reaching, grasping and turning the panel's T-bar valve."""

from __future__ import annotations

import math
import os
import sys
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..models.rendering import CameraConfig, Renderer
from ..spec import UVMSSpec, load_spec
from ..validation import check_scalar, check_vector
from ._valve_sim import ValveSim

__all__ = ["ValveTurnEnv", "DEFAULT_START"]

# The start configuration of the default spec: the HoverProblem optimum for the EE at the valve
# handle, pointing into the panel (pose 0, w = 0.9: thesis case 1's goal). Other specs solve it
# at construction.
DEFAULT_START = {
    "girona500_arm5e": (
        np.array([-1.24769192, 0.30696181, -0.16625466, 0.0, 0.0, -0.42166744]),
        np.array([0.42166744, 0.84079633, 0.73, 0.0]),
    )
}

_OPTION_KEYS = ("target_angle", "current", "ee_offset")


def _display_available() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _wrap(angle):
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _start_configuration(spec: UVMSSpec, sim: ValveSim, handle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A level hovering configuration with the EE at the handle, pointing into the panel (+x)."""
    if spec.name in DEFAULT_START:
        eta, q = DEFAULT_START[spec.name]
        p, R = sim.fk(eta, q)
        if np.linalg.norm(p - handle) < 1e-3 and R[0, 0] > 0.999:  # still valid for this (possibly edited) spec
            return eta.copy(), q.copy()
    from ..optim.problem import HoverProblem  # only for other specs

    sol = HoverProblem(spec).solve(np.concatenate([handle, np.zeros(3)]), w=0.9)
    if not sol.success:
        raise RuntimeError(f"ValveTurnEnv: no hovering configuration with the EE at the valve for spec '{spec.name}'")
    return sol.eta.copy(), sol.q.copy()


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

    Gains: vehicle Kp = [450, 450, 450] N/m and [0, 160, 160] N m/rad (roll, pitch, yaw), Kd =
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
    ``reset(options=...)`` accepts ``"target_angle"`` (rad), ``"current"`` (a constant 3-vector
    in {I}, m/s, replacing the random mean) and ``"ee_offset"`` (3-vector, m, the EE start offset
    from the handle centre); anything else raises ``ValueError``.

    ## Episode End

    * terminated, success: grasped and |e| <= ``angle_tolerance`` (0.05 rad);
    * terminated, failure: a vehicle hull touches the panel, valve or seabed, or the vehicle
      leaves the workspace box x in [-4, 0.15], y in [-3, 3], z in [-2.5, 1.7] m;
    * truncated: after ``max_episode_steps`` = 1000 env steps (40 s at the default
      ``frame_skip`` = 20 and 2 ms physics steps, i.e. a 25 Hz agent), by the TimeLimit of the registration.

    ``info`` reports ``success``, ``collision``, ``out_of_workspace``, ``grasped``,
    ``valve_angle``, ``ee_distance``, ``effort``, ``saturation`` and the current.

    ## Arguments

    ```python
    gymnasium.make("uvms_gym/ValveTurn-v0", spec="girona500_arm5e", control="torque",
                   frame_skip=20, target_angle=math.pi / 2, angle_tolerance=0.05,
                   grasp_tolerance=0.03, current_speed=(0.0, 0.2), current_sigma=0.03,
                   current_tau=10.0, observe_current=True, render_mode=None, width=640, height=480, camera="overview")
    ```

    | argument | default | meaning |
    |---|---|---|
    | ``spec`` | ``"girona500_arm5e"`` | spec name, TOML path or :class:`UVMSSpec` |
    | ``control`` | ``"torque"`` | ``"torque"`` or ``"setpoint"`` (see Action Space) |
    | ``frame_skip`` | 20 | physics steps (``timestep`` = 2 ms) per env step (25 Hz agent) |
    | ``target_angle``, ``angle_tolerance`` | pi/2, 0.05 | rad |
    | ``grasp_tolerance`` | 0.03 | m, EE-to-handle distance that triggers the grasp |
    | ``current_speed``, ``current_sigma``, ``current_tau`` | (0, 0.2), 0.03, 10 | m/s range of the constant part; OU std (m/s) and correlation time (s) |
    | ``observe_current`` | True | include the true current in the observation (False: the agent must cope unseen) |
    | ``setpoint_step`` | (0.02, 0.04, 0.08) | max set-point change per step: m (x, y, z), rad (yaw), rad (joints) |
    | reward weights | see Rewards | ``turn_weight``, ``distance_weight``, ``effort_weight``, ``saturation_weight``, ``grasp_bonus``, ``success_bonus``, ``failure_penalty`` |
    | ``render_mode`` | None | ``"rgb_array"`` (offscreen; headless needs MUJOCO_GL=osmesa or egl) or ``"human"`` (passive viewer, needs a display) |
    | ``width``, ``height``, ``camera`` | 640, 480, ``"overview"`` | image size and MuJoCo camera (``"overview"``, ``"side"``, ``"wide"``) |

    Attributes of interest: ``sim`` (the :class:`~uvms_gym.envs._valve_sim.ValveSim`, a
    ``MujocoModel``: ``sim.state()``, ``sim.model``, ``sim.data``), ``dt`` (s per env step),
    ``weights`` (the reward weights).

    ## Version History

    * v0: initial version.
    """

    metadata = {
        "render_modes": ["rgb_array", "human"] if _display_available() else ["rgb_array"],
        "render_fps": 25,
    }

    # Controller gains (setpoint mode), per body-frame axis [surge, sway, heave, roll, pitch, yaw] and joint.
    KP_VEHICLE = np.array([450.0, 450.0, 450.0, 0.0, 160.0, 160.0])
    KD_VEHICLE = np.array([500.0, 500.0, 500.0, 0.0, 150.0, 150.0])

    def __init__(
        self,
        spec: str | UVMSSpec = "girona500_arm5e",
        control: str = "torque",
        frame_skip: int = 20,
        target_angle: float = math.pi / 2,
        angle_tolerance: float = 0.05,
        grasp_tolerance: float = 0.03,
        current_speed: tuple[float, float] = (0.0, 0.2),
        current_sigma: float = 0.03,
        current_tau: float = 10.0,
        observe_current: bool = True,
        setpoint_step: tuple[float, float, float] = (0.02, 0.04, 0.08),
        turn_weight: float = 10.0,
        distance_weight: float = 1.0,
        effort_weight: float = 0.05,
        saturation_weight: float = 0.1,
        grasp_bonus: float = 2.0,
        success_bonus: float = 10.0,
        failure_penalty: float = 10.0,
        workspace: tuple = ((-4.0, 0.15), (-3.0, 3.0), (-2.5, 1.7)),
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        camera: str = "overview",
    ):
        if control not in ("torque", "setpoint"):
            raise ValueError(f"control: expected 'torque' or 'setpoint', got {control!r}")
        if render_mode is not None and render_mode not in ("rgb_array", "human"):
            raise ValueError(f"render_mode: expected None, 'rgb_array' or 'human', got {render_mode!r}")
        if render_mode == "human" and not _display_available():
            raise RuntimeError(
                "render_mode='human' needs a display for mujoco.viewer (none found: DISPLAY/WAYLAND_DISPLAY unset); "
                "use render_mode='rgb_array' on a headless machine"
            )
        if isinstance(frame_skip, bool) or not isinstance(frame_skip, (int, np.integer)) or frame_skip < 1:
            raise ValueError(f"frame_skip: expected a positive integer, got {frame_skip!r}")
        self._check_positive(angle_tolerance=angle_tolerance, grasp_tolerance=grasp_tolerance, current_tau=current_tau)
        weights = {
            "turn_weight": turn_weight,
            "distance_weight": distance_weight,
            "effort_weight": effort_weight,
            "saturation_weight": saturation_weight,
            "grasp_bonus": grasp_bonus,
            "success_bonus": success_bonus,
            "failure_penalty": failure_penalty,
            "current_sigma": current_sigma,
        }
        for name, value in weights.items():
            check_scalar(value, name, 0.0)
        target_angle = check_scalar(target_angle, "target_angle", -4 * math.pi, 4 * math.pi)
        speed = check_vector(current_speed, 2, "current_speed")
        if speed[0] < 0 or speed[1] < speed[0]:
            raise ValueError(f"current_speed: expected (low, high) with 0 <= low <= high, got {tuple(speed)}")
        step = check_vector(setpoint_step, 3, "setpoint_step")
        if np.any(step <= 0):
            raise ValueError(f"setpoint_step: expected positive numbers, got {tuple(step)}")
        box = np.asarray(workspace, dtype=float)
        if box.shape != (3, 2) or not np.all(np.isfinite(box)) or np.any(box[:, 0] >= box[:, 1]):
            raise ValueError(f"workspace: expected ((xmin, xmax), (ymin, ymax), (zmin, zmax)), got {workspace!r}")

        self.spec_uvms = spec if isinstance(spec, UVMSSpec) else load_spec(spec)
        self.control = control
        self.frame_skip = int(frame_skip)
        self.target_angle_default = float(target_angle)
        self.angle_tolerance, self.grasp_tolerance = float(angle_tolerance), float(grasp_tolerance)
        self.current_speed, self.current_sigma, self.current_tau = speed, float(current_sigma), float(current_tau)
        self.weights = {k: float(v) for k, v in weights.items() if k != "current_sigma"}
        self.workspace = box
        self.render_mode = render_mode
        self.width, self.height, self.camera = int(width), int(height), str(camera)

        self.sim = ValveSim(self.spec_uvms)
        sim, spec_u = self.sim, self.spec_uvms
        self.n, self.p = spec_u.n_joints, spec_u.n_thrusters
        self.dt = float(sim.model.opt.timestep) * self.frame_skip
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        self._q_lo, self._q_hi = spec_u.arm.joint_lower.copy(), spec_u.arm.joint_upper.copy()
        self._ctrl_lo, self._ctrl_hi = sim.ctrl_lo.copy(), sim.ctrl_hi.copy()
        self._handle = sim.data.xpos[sim.body_valve].copy()  # the T-bar centre lies on the hinge axis
        self._start_eta, self._start_q = _start_configuration(spec_u, sim, self._handle)
        self._S_pinv = np.linalg.pinv(spec_u.thrusters.tcm)
        n = self.n
        # Joint gains: stiff enough to hold, soft enough for the zero-order hold at the env rate.
        self._kp_q = np.full(n, 40.0)
        self._kd_q = np.full(n, 4.0)
        if n >= 2:
            self._kp_q[-2:], self._kd_q[-2:] = [20.0, 10.0], [0.5, 0.0]
        self._sp_step = np.concatenate([np.full(3, step[0]), [step[1]], np.full(n, step[2])])

        nu = self.p + n
        self.action_space = spaces.Box(-1.0, 1.0, shape=(nu if control == "torque" else 4 + n,), dtype=np.float32)
        self.observe_current = bool(observe_current)
        size = 34 + 2 * (n - 4) - (0 if self.observe_current else 3)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(size,), dtype=np.float32)
        self._ws_mid, self._ws_half = box.mean(axis=1), 0.5 * (box[:, 1] - box[:, 0])
        self._ws_list = box.tolist()
        self._q_mid, self._q_half = 0.5 * (self._q_hi + self._q_lo), 0.5 * (self._q_hi - self._q_lo)
        self._nact = self.action_space.shape[0]
        self._act_shape = self.action_space.shape
        self._handle_list = self._handle.tolist()
        self._ws_mid_list, self._ws_half_list = self._ws_mid.tolist(), self._ws_half.tolist()
        self._q_mid_list, self._q_half_list = self._q_mid.tolist(), self._q_half.tolist()
        self._qadr_list, self._dadr_list = sim.qpos_joints.tolist(), sim.dof_joints.tolist()
        self._ctrl_lists = ((-self._ctrl_lo).tolist(), self._ctrl_hi.tolist())
        self._err_buf, self._vel_buf, self._ctrl_buf = np.zeros(6), np.zeros(6), np.zeros(nu)
        self._ou_k = self.dt / self.current_tau  # OU: dev <- (1 - k) dev + sigma sqrt(2 k) N(0, 1)
        self._ou_noise = self.current_sigma * math.sqrt(2.0 * self._ou_k)

        self._current_mean = np.zeros(3)
        self._current_dev = np.zeros(3)
        self._target = self.target_angle_default
        self._setpoint = np.zeros(4 + n)
        self._prev_err = 0.0
        self._reset_done = False
        self._renderer: Renderer | None = None
        self._viewer = None

    @staticmethod
    def _check_positive(**values) -> None:
        for name, value in values.items():
            if check_scalar(value, name) <= 0:
                raise ValueError(f"{name}: expected a positive number, got {value!r}")

    # ----------------------------------------------------------------------------- reset
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = {} if options is None else options
        if not isinstance(options, dict):
            raise ValueError(f"options: expected a dict, got {type(options).__name__}")
        unknown = sorted(set(options) - set(_OPTION_KEYS))
        if unknown:
            raise ValueError(f"options: unknown key(s) {unknown} (expected some of {list(_OPTION_KEYS)})")
        rng = self.np_random
        sim = self.sim

        yaw = float(self._start_eta[5] + rng.uniform(-0.1, 0.1))
        margin = 0.02 * (self._q_hi - self._q_lo)
        q = np.clip(self._start_q + rng.uniform(-0.05, 0.05, self.n), self._q_lo + margin, self._q_hi - margin)
        if "ee_offset" in options:
            offset = check_vector(options["ee_offset"], 3, "options['ee_offset']")
        else:
            while True:  # a direction away from the panel: x component <= -0.05 m at the shortest length
                direction = rng.normal(size=3)
                direction /= np.linalg.norm(direction)
                if direction[0] <= -0.5:
                    break
            offset = rng.uniform(0.1, 0.3) * direction
        level = np.array([0.0, 0.0, 0.0, 0.0, 0.0, yaw])
        p_ee, _ = sim.fk(level, q)  # EE position relative to the vehicle origin, in {I}
        eta = level.copy()
        eta[:3] = self._handle + offset - p_ee

        speed = rng.uniform(*self.current_speed)
        heading = rng.uniform(-np.pi, np.pi)
        self._current_dev = self.current_sigma * rng.normal(size=3)
        if "current" in options:
            self._current_mean = check_vector(options["current"], 3, "options['current']")
        else:
            self._current_mean = speed * np.array([math.cos(heading), math.sin(heading), 0.0])
        if "target_angle" in options:
            self._target = check_scalar(options["target_angle"], "options['target_angle']", -4 * math.pi, 4 * math.pi)
        else:
            self._target = self.target_angle_default

        sim.reset_physics()
        sim.set_state(eta, q)
        sim.current = self._current_mean + self._current_dev
        self._setpoint = np.concatenate([eta[:3], [yaw], q])
        self._prev_err = abs(self._target - sim.valve_angle)
        self._reset_done = True
        obs = self._observation()
        info = self._info(np.zeros(sim.nu))
        if self.render_mode == "human":
            self.render()
        return obs, info

    # ----------------------------------------------------------------------------- control
    def _ctrl_from_action(self, a: np.ndarray) -> np.ndarray:
        if self.control == "torque":
            return a * np.where(a >= 0.0, self._ctrl_hi, -self._ctrl_lo)
        return self._setpoint_control(a)

    def _setpoint_control(self, a: np.ndarray) -> np.ndarray:
        """The built-in controller (see Action Space); 3-vector algebra in Python floats for speed."""
        sim = self.sim
        d = sim.data
        g, R = sim.restoring_now()
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = R.ravel().tolist()
        vq, vd = sim.qpos_vehicle, sim.dof_vehicle
        x, y, z = d.qpos[vq : vq + 3].tolist()
        yaw = math.atan2(r10, r00)
        sp = (self._setpoint + a * self._sp_step).tolist()
        lead = 0.3
        sx = x + max(-lead, min(lead, sp[0] - x))
        sy = y + max(-lead, min(lead, sp[1] - y))
        sz = z + max(-lead, min(lead, sp[2] - z))
        syaw = yaw + max(-0.5, min(0.5, (sp[3] - yaw + math.pi) % (2.0 * math.pi) - math.pi))
        sq = np.array(sp[4:]).clip(self._q_lo, self._q_hi)
        self._setpoint = np.array([sx, sy, sz, syaw, *sq.tolist()])
        # Attitude error: rotation vector of E = R^T Rz(yaw_sp) (roll and pitch set-points 0).
        c, s = math.cos(syaw), math.sin(syaw)
        e00, e01, e02 = r00 * c + r10 * s, -r00 * s + r10 * c, r20
        e10, e11, e12 = r01 * c + r11 * s, -r01 * s + r11 * c, r21
        e20, e21, e22 = r02 * c + r12 * s, -r02 * s + r12 * c, r22
        v0, v1, v2 = 0.5 * (e21 - e12), 0.5 * (e02 - e20), 0.5 * (e10 - e01)
        sn = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        scale = math.atan2(sn, max(-1.0, min(1.0, 0.5 * (e00 + e11 + e22 - 1.0)))) / sn if sn > 1e-9 else 1.0
        dx, dy, dz = sx - x, sy - y, sz - z
        err = self._err_buf
        err[:] = (
            r00 * dx + r10 * dy + r20 * dz,  # R^T (p_sp - p)
            r01 * dx + r11 * dy + r21 * dz,
            r02 * dx + r12 * dy + r22 * dz,
            scale * v0,
            scale * v1,
            scale * v2,
        )
        vel = self._vel_buf
        vel[:3] = d.qvel[vd : vd + 3] @ R  # body velocity v1 = R^T qvel[:3]
        vel[3:] = d.qvel[vd + 3 : vd + 6]
        tau_v = g[:6] + self.KP_VEHICLE * err - self.KD_VEHICLE * vel
        ctrl = self._ctrl_buf
        ctrl[: self.p] = self._S_pinv @ tau_v
        ctrl[self.p :] = g[6:] + self._kp_q * (sq - d.qpos[sim.qpos_joints]) - self._kd_q * d.qvel[sim.dof_joints]
        return ctrl.clip(self._ctrl_lo, self._ctrl_hi)

    # ------------------------------------------------------------------------------ step
    def _check_action(self, action) -> np.ndarray:
        if type(action) is np.ndarray and action.dtype.kind == "f" and action.shape == self._act_shape:
            a = action.astype(float)  # the agents' float32 arrays: the fast path
            if np.isfinite(a).all():
                return a.clip(-1.0, 1.0)
        return check_vector(action, self._nact, "action").clip(-1.0, 1.0)  # refuses with a named error

    def step(self, action):
        if not self._reset_done:
            raise RuntimeError("call reset() before step()")
        a = self._check_action(action)
        sim = self.sim
        ctrl = self._ctrl_from_action(a)
        sim.advance(ctrl, self.frame_skip)

        # Current: Ornstein-Uhlenbeck deviation around the episode's mean, updated per env step.
        dev = self._current_dev
        dev *= 1.0 - self._ou_k
        dev += self._ou_noise * self.np_random.standard_normal(3)
        sim.set_current_unchecked(self._current_mean + dev)

        d = sim.data
        ex, ey, ez = d.site_xpos[sim.site_ee].tolist()
        hx, hy, hz = self._handle_list
        dist = math.sqrt((hx - ex) ** 2 + (hy - ey) ** 2 + (hz - ez) ** 2)
        grasp_now = False
        if not sim.grasped and dist <= self.grasp_tolerance:
            sim.attach()
            grasp_now = True
        grasped = sim.grasped
        angle = float(d.qpos[sim.valve_qadr])
        err = abs(self._target - angle)
        progress = self._prev_err - err
        self._prev_err = err
        success = grasped and err <= self.angle_tolerance
        collision = sim.hull_contact()
        x, y, z = d.qpos[sim.qpos_vehicle : sim.qpos_vehicle + 3].tolist()
        (x0, x1), (y0, y1), (z0, z1) = self._ws_list
        outside = not (x0 <= x <= x1 and y0 <= y <= y1 and z0 <= z <= z1)
        # |ctrl| / limit on the command's side: effort = mean square, saturation = share within 1 % of a limit.
        ratios = [c / hi if c >= 0.0 else -c / lo for c, lo, hi in zip(ctrl.tolist(), *self._ctrl_lists, strict=True)]
        effort = sum(r * r for r in ratios) / len(ratios)
        saturation = sum(r >= 0.99 for r in ratios) / len(ratios)

        wts = self.weights
        terms = {
            "reward_turn": wts["turn_weight"] * progress,
            "reward_distance": -wts["distance_weight"] * dist,
            "reward_effort": -wts["effort_weight"] * effort,
            "reward_saturation": -wts["saturation_weight"] * saturation,
            "reward_grasp": wts["grasp_bonus"] if grasp_now else 0.0,
            "reward_success": wts["success_bonus"] if success else 0.0,
            "reward_failure": -wts["failure_penalty"] if (collision or outside) else 0.0,
        }
        reward = float(sum(terms.values()))
        terminated = bool(success or collision or outside)
        obs = self._observation()
        info = {
            "valve_angle": angle,
            "target_angle": self._target,
            "ee_distance": dist,
            "grasped": grasped,
            "success": bool(success),
            "collision": collision,
            "out_of_workspace": outside,
            "effort": effort,
            "saturation": saturation,
            "current": sim.current,
            "ctrl": ctrl,
            "setpoint": self._setpoint.copy(),
            **terms,
        }
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, info

    # ---------------------------------------------------------------------------- observation
    def _observation(self) -> np.ndarray:
        """The observation (layout in the class docstring), assembled with Python floats from MuJoCo's data."""
        sim = self.sim
        d = sim.data
        qpos, qvel = d.qpos.tolist(), d.qvel.tolist()
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = d.xmat[sim.body_vehicle].tolist()
        vq, vd = sim.qpos_vehicle, sim.dof_vehicle
        x, y, z = qpos[vq : vq + 3]
        (mx, my, mz), (sx, sy, sz) = self._ws_mid_list, self._ws_half_list
        roll, pitch, yaw = math.atan2(r21, r22), math.asin(max(-1.0, min(1.0, -r20))), math.atan2(r10, r00)
        vx, vy, vz, wx, wy, wz = qvel[vd : vd + 6]
        ex, ey, ez = d.site_xpos[sim.site_ee].tolist()
        hx, hy, hz = self._handle_list
        angle, rate = qpos[sim.valve_qadr], qvel[sim.valve_dadr]
        cx, cy, cz = sim.current.tolist()
        vals = [
            (x - mx) / sx,
            (y - my) / sy,
            (z - mz) / sz,
            math.sin(roll),
            math.cos(roll),
            math.sin(pitch),
            math.cos(pitch),
            math.sin(yaw),
            math.cos(yaw),
            r00 * vx + r10 * vy + r20 * vz,  # v1 = R^T qvel[:3]
            r01 * vx + r11 * vy + r21 * vz,
            r02 * vx + r12 * vy + r22 * vz,
            wx,
            wy,
            wz,
        ]
        vals += [
            (qpos[i] - m) / h for i, m, h in zip(self._qadr_list, self._q_mid_list, self._q_half_list, strict=True)
        ]
        vals += [0.5 * qvel[i] for i in self._dadr_list]
        vals += [
            hx - ex,
            hy - ey,
            hz - ez,
            math.sin(angle),
            math.cos(angle),
            0.5 * rate,
            (self._target - angle) / math.pi,
            1.0 if sim.grasped else 0.0,
        ]
        if self.observe_current:
            vals += [
                2.0 * (r00 * cx + r10 * cy + r20 * cz),  # current in {V} / 0.5 m/s
                2.0 * (r01 * cx + r11 * cy + r21 * cz),
                2.0 * (r02 * cx + r12 * cy + r22 * cz),
            ]
        return np.array([-1.0 if v < -1.0 else (1.0 if v > 1.0 else v) for v in vals], dtype=np.float32)

    def _info(self, ctrl: np.ndarray) -> dict[str, Any]:
        sim = self.sim
        ee = sim.data.site_xpos[sim.site_ee]
        return {
            "valve_angle": float(sim.valve_angle),
            "target_angle": float(self._target),
            "ee_distance": float(np.linalg.norm(self._handle - ee)),
            "grasped": sim.grasped,
            "current": sim.current,
            "ctrl": np.array(ctrl, dtype=float),
            "setpoint": self._setpoint.copy(),
        }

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
