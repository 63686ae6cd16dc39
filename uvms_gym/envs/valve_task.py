"""The ValveTurn task (dm_control's Task): episode randomisation, observation, reward and termination.

The physics is :class:`~uvms_gym.envs._valve_sim.ValveSim`; the set-point controller is
:class:`~uvms_gym.envs.setpoint_controller.SetpointController`; the Gymnasium env
(:mod:`uvms_gym.envs.valve_turn`) only validates its input and calls these in order:
``initialize_episode`` at reset, then per step ``after_step`` (current, grasp),
``get_observation``, ``get_reward`` and ``get_termination``.

* :class:`ValveTask`: ValveTurn-v0 (per-step distance cost, failure penalty 10);
* :class:`ValveTaskV1`: ValveTurn-v1 (potential-based shaping in which every failure returns
  less than any full-horizon episode, the set-point offset in the observation, ``is_success``);
* :class:`ValveTaskV2`: ValveTurn-v2 (v1 plus the set-point controller's integral action observed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import UserInputError
from ..validation import check_scalar, check_vector
from ._valve_sim import ValveSim
from .setpoint_controller import SetpointController

__all__ = [
    "ValveTask",
    "ValveTaskV1",
    "ValveTaskV2",
    "StepEvents",
    "OPTION_KEYS",
    "MAX_CURRENT",
    "MAX_CURRENT_SIGMA",
    "MAX_TARGET_ANGLE",
]

OPTION_KEYS = ("target_angle", "current", "ee_offset")

# Physical bounds of the currents and options (the env docstring's Arguments and Starting State).
# The strongest tidal streams run at about 5 m/s; the damping model holds far beyond (MuJoCo stays
# finite to ~100 m/s, then the quadratic damping makes it unstable), so 5 m/s refuses nothing real.
MAX_CURRENT = 5.0  # m/s, the speed of the constant part of the current (|options['current']|, current_speed)
MAX_CURRENT_SIGMA = 1.0  # m/s, the OU variation's stationary standard deviation per axis
MAX_TARGET_ANGLE = 4 * math.pi  # rad, |target_angle| (two full turns either way)


def _slices(fields: list[tuple[str, int]]) -> dict[str, slice]:
    out, start = {}, 0
    for name, size in fields:
        out[name] = slice(start, start + size)
        start += size
    return out


@dataclass
class StepEvents:
    """What happened in one env step (computed once in :meth:`ValveTask.after_step`)."""

    dist: float
    grasp_now: bool
    grasped: bool
    angle: float
    err: float
    progress: float
    success: bool
    collision: bool
    outside: bool
    effort: float
    saturation: float


class ValveTask:
    """ValveTurn-v0's task; parameters as the env's kwargs of the same names (validated by the env).

    Episode state: the target angle, the current's mean and OU deviation, the previous angle error.
    ``observation_structure`` maps each named part of the observation (``"vehicle_position"``,
    ``"handle_minus_ee"``, ``"grasp"``, ``"current"``, ...) to its slice of the vector, for this
    spec's n joints, the control mode and ``observe_current``.
    """

    version = 0
    REWARD_TERMS = (
        "reward_turn",
        "reward_distance",
        "reward_effort",
        "reward_saturation",
        "reward_grasp",
        "reward_success",
        "reward_failure",
    )

    def __init__(
        self,
        sim: ValveSim,
        start: tuple[np.ndarray, np.ndarray],
        dt: float,
        target_angle: float,
        angle_tolerance: float,
        grasp_tolerance: float,
        current_speed: np.ndarray,
        current_sigma: float,
        current_tau: float,
        observe_current: bool,
        workspace: np.ndarray,
        weights: dict[str, float],
        control: str = "torque",
    ):
        spec = sim.spec
        self.control = control
        self.n, self.p = spec.n_joints, spec.n_thrusters
        self.start_eta, self.start_q = start
        self.target_angle_default = float(target_angle)
        self.angle_tolerance, self.grasp_tolerance = float(angle_tolerance), float(grasp_tolerance)
        self.current_speed, self.current_sigma, self.current_tau = (
            current_speed,
            float(current_sigma),
            float(current_tau),
        )
        self.observe_current = bool(observe_current)
        self.weights = dict(weights)
        self.workspace = workspace
        self.q_lo, self.q_hi = spec.arm.joint_lower.copy(), spec.arm.joint_upper.copy()
        self.handle = sim.data.xpos[sim.body_valve].copy()  # the T-bar centre lies on the hinge axis
        ws_mid, ws_half = workspace.mean(axis=1), 0.5 * (workspace[:, 1] - workspace[:, 0])
        q_mid, q_half = 0.5 * (self.q_hi + self.q_lo), 0.5 * (self.q_hi - self.q_lo)
        self._ws_list = workspace.tolist()
        self._handle_list = self.handle.tolist()
        self._ws_mid_list, self._ws_half_list = ws_mid.tolist(), ws_half.tolist()
        self._q_mid_list, self._q_half_list = q_mid.tolist(), q_half.tolist()
        self._qadr_list, self._dadr_list = sim.qpos_joints.tolist(), sim.dof_joints.tolist()
        self._ctrl_lists = ((-sim.ctrl_lo).tolist(), sim.ctrl_hi.tolist())
        self._ou_k = dt / self.current_tau  # OU: dev <- (1 - k) dev + sigma sqrt(2 k) N(0, 1)
        self._ou_noise = self.current_sigma * math.sqrt(2.0 * self._ou_k)
        self.current_mean = np.zeros(3)
        self.current_dev = np.zeros(3)
        self.target = self.target_angle_default
        self.prev_err = 0.0
        self.observation_structure: dict[str, slice] = _slices(self.observation_fields())
        self.observation_size = sum(size for _, size in self.observation_fields())

    def observation_fields(self) -> list[tuple[str, int]]:
        """The observation's named parts and their lengths, in order (``observation_structure`` slices them)."""
        n = self.n
        fields = [
            ("vehicle_position", 3),
            ("attitude_sincos", 6),
            ("body_velocity", 6),
            ("joint_angles", n),
            ("joint_velocities", n),
            ("handle_minus_ee", 3),
            ("valve_angle_sincos_rate", 3),
            ("angle_error", 1),
            ("grasp", 1),
        ]
        return fields + self.setpoint_fields() + ([("current", 3)] if self.observe_current else [])

    def setpoint_fields(self) -> list[tuple[str, int]]:
        """v0 does not observe the set-point."""
        return []

    # ----------------------------------------------------------------------------- episode
    def initialize_episode(
        self, sim: ValveSim, rng: np.random.Generator, options: dict
    ) -> tuple[np.ndarray, np.ndarray]:
        """Draw the start state and the current (the docstring's Starting State); returns (eta, q) set in ``sim``."""
        given = self.check_options(options)  # every option before any draw: a refused reset changes nothing
        yaw = float(self.start_eta[5] + rng.uniform(-0.1, 0.1))
        margin = 0.02 * (self.q_hi - self.q_lo)
        q = np.clip(self.start_q + rng.uniform(-0.05, 0.05, self.n), self.q_lo + margin, self.q_hi - margin)
        if "ee_offset" in given:
            offset = given["ee_offset"]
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
        eta[:3] = self.handle + offset - p_ee

        speed = rng.uniform(*self.current_speed)
        heading = rng.uniform(-np.pi, np.pi)
        self.current_dev = self.current_sigma * rng.normal(size=3)
        if "current" in given:
            self.current_mean = given["current"]
        else:
            self.current_mean = speed * np.array([math.cos(heading), math.sin(heading), 0.0])
        if "target_angle" in given:
            self.target = given["target_angle"]
        else:
            self.target = self.target_angle_default

        sim.reset_physics()
        sim.set_state(eta, q)
        sim.current = self.current_mean + self.current_dev
        self.prev_err = abs(self.target - sim.valve_angle)
        return eta, q

    def check_options(self, options: dict) -> dict:
        """The reset options, validated and bounded (ValueError naming the option and its range).

        ``target_angle`` within +-4 pi rad; ``current`` a 3-vector of at most :data:`MAX_CURRENT` m/s;
        ``ee_offset`` a 3-vector that keeps the EE start (handle + offset) inside the workspace box.
        """
        unknown = sorted(set(options) - set(OPTION_KEYS))
        if unknown:
            raise UserInputError(f"options: unknown key(s) {unknown} (expected some of {list(OPTION_KEYS)})")
        given: dict = {}
        if "ee_offset" in options:
            offset = check_vector(options["ee_offset"], 3, "options['ee_offset']")
            lo, hi = self.workspace[:, 0] - self.handle, self.workspace[:, 1] - self.handle
            if not np.all((lo <= offset) & (offset <= hi)):
                box = ", ".join(f"{a} in [{u:g}, {v:g}]" for a, u, v in zip("xyz", lo, hi, strict=True))
                raise UserInputError(
                    f"options['ee_offset']: the EE start (handle + offset) must lie in the workspace box: "
                    f"{box} m, got {offset.tolist()}"
                )
            given["ee_offset"] = offset
        if "current" in options:
            current = check_vector(options["current"], 3, "options['current']")
            speed = math.hypot(*current.tolist())  # no overflow to inf on the way
            if not speed <= MAX_CURRENT:
                raise UserInputError(
                    f"options['current']: expected a current of at most {MAX_CURRENT:g} m/s, got {speed:g} m/s"
                )
            given["current"] = current
        if "target_angle" in options:
            given["target_angle"] = check_scalar(
                options["target_angle"], "options['target_angle']", -MAX_TARGET_ANGLE, MAX_TARGET_ANGLE
            )
        return given

    def after_step(self, sim: ValveSim, rng: np.random.Generator, ctrl: np.ndarray) -> StepEvents:
        """Advance the current (OU, per env step), grasp on contact range, and measure the step's events."""
        dev = self.current_dev
        dev *= 1.0 - self._ou_k
        dev += self._ou_noise * rng.standard_normal(3)
        sim.set_current_unchecked(self.current_mean + dev)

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
        err = abs(self.target - angle)
        progress = self.prev_err - err
        self.prev_err = err
        success = grasped and err <= self.angle_tolerance
        collision = sim.hull_contact()
        x, y, z = d.qpos[sim.qpos_vehicle : sim.qpos_vehicle + 3].tolist()
        (x0, x1), (y0, y1), (z0, z1) = self._ws_list
        outside = not (x0 <= x <= x1 and y0 <= y <= y1 and z0 <= z <= z1)
        # |ctrl| / limit on the command's side: effort = mean square, saturation = share within 1 % of a limit.
        ratios = [c / hi if c >= 0.0 else -c / lo for c, lo, hi in zip(ctrl.tolist(), *self._ctrl_lists, strict=True)]
        effort = sum(r * r for r in ratios) / len(ratios)
        saturation = sum(r >= 0.99 for r in ratios) / len(ratios)
        return StepEvents(
            dist, grasp_now, grasped, angle, err, progress, bool(success), collision, outside, effort, saturation
        )

    def get_termination(self, ev: StepEvents) -> bool:
        return bool(ev.success or ev.collision or ev.outside)

    # ----------------------------------------------------------------------------- reward
    def get_reward(self, ev: StepEvents) -> tuple[float, dict[str, float]]:
        """v0: turn progress - d_EE - effort - saturation + grasp/success bonuses - failure penalty."""
        wts = self.weights
        terms = {
            "reward_turn": wts["turn_weight"] * ev.progress,
            "reward_distance": -wts["distance_weight"] * ev.dist,
            "reward_effort": -wts["effort_weight"] * ev.effort,
            "reward_saturation": -wts["saturation_weight"] * ev.saturation,
            "reward_grasp": wts["grasp_bonus"] if ev.grasp_now else 0.0,
            "reward_success": wts["success_bonus"] if ev.success else 0.0,
            "reward_failure": -wts["failure_penalty"] if (ev.collision or ev.outside) else 0.0,
        }
        return float(sum(terms.values())), terms

    # ------------------------------------------------------------------------- observation
    def observation_values(self, sim: ValveSim) -> list[float]:
        """The v0 observation before the current (layout in the env docstring), as Python floats."""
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
            (self.target - angle) / math.pi,
            1.0 if sim.grasped else 0.0,
        ]
        return vals

    def current_values(self, sim: ValveSim) -> list[float]:
        """The current in {V} / 0.5 m/s (empty with ``observe_current=False``)."""
        if not self.observe_current:
            return []
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = sim.data.xmat[sim.body_vehicle].tolist()
        cx, cy, cz = sim.current.tolist()
        return [
            2.0 * (r00 * cx + r10 * cy + r20 * cz),
            2.0 * (r01 * cx + r11 * cy + r21 * cz),
            2.0 * (r02 * cx + r12 * cy + r22 * cz),
        ]

    def get_observation(self, sim: ValveSim, controller: SetpointController | None) -> np.ndarray:
        vals = self.observation_values(sim) + self.current_values(sim)
        return np.array([-1.0 if v < -1.0 else (1.0 if v > 1.0 else v) for v in vals], dtype=np.float32)


class ValveTaskV1(ValveTask):
    """ValveTurn-v1's task: potential-based shaping, the controller's state observed, ``is_success``.

    Potential (the env docstring's Rewards): Phi(s) = -distance_weight min(d_EE, D_MAX)
    - turn_weight min(|e|, E_MAX) + grasp_bonus [grasped]; a failure ends in an absorbing state of
    potential PHI_MIN (the lowest value Phi can take), so the failing step's shaping pays
    PHI_MIN - Phi(s_t) and the return of any failing episode is PHI_MIN - Phi(s_0)
    - failure_penalty - costs <= -failure_penalty - costs.
    """

    version = 1
    D_MAX = 1.0  # m, distance cap of the potential
    E_MAX = 2.0 * math.pi  # rad, angle-error cap of the potential
    SP_POS_SCALE, SP_YAW_SCALE = 0.6, 1.0  # m, rad: twice the controller's lead (offsets stay inside +-1)
    REWARD_TERMS = (
        "reward_distance",
        "reward_turn",
        "reward_grasp",
        "reward_effort",
        "reward_saturation",
        "reward_success",
        "reward_failure",
    )

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._q_range_list = (self.q_hi - self.q_lo).tolist()
        self.prev_dist, self.prev_grasped, self.prev_err_shaping, self.prev_potential = 0.0, False, 0.0, 0.0

    @property
    def potential_min(self) -> float:
        w = self.weights
        return -w["distance_weight"] * self.D_MAX - w["turn_weight"] * self.E_MAX

    def potential(self, dist: float, err: float, grasped: bool) -> float:
        w = self.weights
        return (
            -w["distance_weight"] * min(dist, self.D_MAX)
            - w["turn_weight"] * min(err, self.E_MAX)
            + (w["grasp_bonus"] if grasped else 0.0)
        )

    def setpoint_fields(self) -> list[tuple[str, int]]:
        """The set-point offset, observed in set-point mode only."""
        if self.control != "setpoint":
            return []
        return [("position_setpoint_offset", 3), ("yaw_setpoint_offset", 1), ("joint_setpoint_offsets", self.n)]

    def initialize_episode(self, sim, rng, options):
        eta, q = super().initialize_episode(sim, rng, options)
        dist = float(np.linalg.norm(self.handle - sim.data.site_xpos[sim.site_ee]))
        self.prev_dist, self.prev_grasped, self.prev_err_shaping = dist, False, self.prev_err
        self.prev_potential = self.potential(dist, self.prev_err, False)
        return eta, q

    def get_reward(self, ev: StepEvents) -> tuple[float, dict[str, float]]:
        w = self.weights
        d0, d1 = min(self.prev_dist, self.D_MAX), min(ev.dist, self.D_MAX)
        e0, e1 = min(self.prev_err_shaping, self.E_MAX), min(ev.err, self.E_MAX)
        failed = ev.collision or ev.outside
        phi = self.potential(ev.dist, ev.err, ev.grasped)
        terms = {
            "reward_distance": w["distance_weight"] * (d0 - d1),
            "reward_turn": w["turn_weight"] * (e0 - e1),
            "reward_grasp": w["grasp_bonus"] * (float(ev.grasped) - float(self.prev_grasped)),
            "reward_effort": -w["effort_weight"] * ev.effort,
            "reward_saturation": -w["saturation_weight"] * ev.saturation,
            "reward_success": w["success_bonus"] if ev.success else 0.0,
            # The absorbing failure state has potential PHI_MIN: give back everything above it, and the penalty.
            "reward_failure": (self.potential_min - phi - w["failure_penalty"]) if failed else 0.0,
        }
        self.prev_dist, self.prev_grasped, self.prev_err_shaping, self.prev_potential = ev.dist, ev.grasped, ev.err, phi
        return float(sum(terms.values())), terms

    def setpoint_values(self, controller: SetpointController) -> list[float]:
        off = controller.offset()
        ps, ys = self.SP_POS_SCALE, self.SP_YAW_SCALE
        return [off[0] / ps, off[1] / ps, off[2] / ps, off[3] / ys] + [
            v / r for v, r in zip(off[4:], self._q_range_list, strict=True)
        ]

    def get_observation(self, sim: ValveSim, controller: SetpointController | None) -> np.ndarray:
        vals = self.observation_values(sim)
        if controller is not None:
            vals += self.setpoint_values(controller)
        vals += self.current_values(sim)
        return np.array([-1.0 if v < -1.0 else (1.0 if v > 1.0 else v) for v in vals], dtype=np.float32)


class ValveTaskV2(ValveTaskV1):
    """ValveTurn-v2's task: v1's, with the set-point controller's integral action observed.

    In set-point mode the observation gets ``setpoint_integral`` (6 + n entries after v1's set-point
    offsets): :meth:`SetpointController.integral_body` divided by each DOF's ``capacity`` (so within
    [-1, 1] by the anti-windup clamp; 0 for a passive DOF), the rest of the controller's state.
    """

    version = 2

    def setpoint_fields(self) -> list[tuple[str, int]]:
        fields = super().setpoint_fields()
        return fields + ([("setpoint_integral", 6 + self.n)] if fields else [])

    def setpoint_values(self, controller: SetpointController) -> list[float]:
        cap = controller.capacity
        scaled = np.divide(controller.integral_body(), cap, out=np.zeros_like(cap), where=cap > 0)
        return super().setpoint_values(controller) + scaled.tolist()
