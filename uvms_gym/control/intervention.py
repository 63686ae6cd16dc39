"""The valve intervention, closed through MuJoCo: plan, approach, grasp, turn, and the two measurements around it.

One episode of :class:`~uvms_gym.envs.valve_turn.ValveTurnEnv` (torque control, its start offset
and current randomisation) is driven by :class:`~uvms_gym.control.whole_body.WholeBodyController`:

1. **plan**: the grasp configuration (``optimal``: policy-seeded exact NLP solve at the handle,
   EE x-axis into the panel, moment weight ``w``; or ``nominal``, see
   :mod:`uvms_gym.control.configurations`), once per run;
2. **approach** along :func:`~uvms_gym.planning.ee_path` from the measured EE start pose to the
   handle, one pose per control step. For ``optimal`` the KKT-sensitivity tracker (thesis §3.4,
   approach 2) gives the configuration set-point of every control step; it is run from the grasp
   optimum back to the start pose, so the path ends exactly at the planned configuration (the
   optimal set is not a point at w = 1). For ``nominal`` the same IK rule as the grasp
   configuration is applied along the path. The offset between the measured start and the
   plan's first configuration fades out along the path's own time scaling. Each set-point carries
   its rate along the path (velocity feed-forward), so the vehicle does not lag the plan;
3. **grasp**: the env's weld closes when the EE comes within its grasp tolerance;
4. **turn**: the valve-axis rotation of the measured grasp pose is planned the same way (tracker
   or IK) and the set-point follows the *measured* valve angle; the valve is driven by a moment
   command lam_mu from a PI loop on a ramped angle reference, with the feed-forward
   tau = g + J^T h_e, h_e = [lam_f e_f; lam_mu e_mu], and the push lam_f >= 0 that balances the
   unactuated rows (thesis eq. 3.2 with the roll row of the allocation model) where the
   configuration has a lever for it;
5. **safe stop**: on a hull collision (the env terminates), or when some actuated demand stays
   beyond the actuator limits for ``saturation_hold`` s: the weld is released, the moment
   command dropped, and the vehicle holds station for 1 s.

The experiments built on it (runs of K episodes, the valve sweep, the push test, their plot and
frames) are in :mod:`uvms_gym.control.experiments`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from ..envs.valve_turn import StartConfigurationError, ValveTurnEnv
from ..errors import UserInputError
from ..geometry import matrix_to_rpy, rot_x, rpy_to_matrix, so3_log
from ..models.pinocchio_model import PinocchioModel
from ..optim.problem import HoverProblem, Solution
from ..planning import ee_path, plan, quintic
from ..scene import VALVE_PANEL, Scene, get_scene
from ..spec import DEFAULT_SPEC, UVMSSpec, load_spec
from ..validation import wrap_angle
from .configurations import (
    CONFIGURATIONS,
    GraspConfiguration,
    GraspPoseError,
    _pose_text,
    grasp_configuration,
    ik_configuration,
)
from .valve import set_valve_friction, stiffen_grasp
from .whole_body import Setpoint, WholeBodyController

__all__ = ["InterventionOptions", "Intervention"]

GAIN_CHECKS = 8  # configurations along the approach plan at which the controller's gains are checked
RATE_WINDOW = 5  # control steps of the running median behind the set-point rates (rejects a 2-step excursion)


@dataclass(frozen=True)
class InterventionOptions:
    """Timing and gains of the intervention sequence (SI units)."""

    control_hz: float = 50.0
    approach_time: float = 10.0  # s along the EE path
    grasp_wait: float = 5.0  # s of holding the path's end before giving up on the grasp
    settle_time: float = 2.0  # s after the grasp before turning (the set-point moves onto the turn plan)
    turn_rate: float = 0.3  # rad/s of the angle reference
    time_limit: float = 45.0  # s per episode
    saturation_hold: float = 1.0  # s of continuous saturation before the safe stop
    # The valve loop's gains per unit of the configuration's predicted holding moment (``turn_moment``):
    # the moment command reaches that moment at 0.5 rad of angle error, so the loop scales with the platform.
    kp_turn: float = 2.0  # 1/rad: moment per rad of angle error / turn_moment
    kd_turn: float = 0.2  # s/rad
    ki_turn: float = 2.0  # 1/(rad s)
    turn_poses: int = 41
    nominal_ik_poses: int = 21

    def check(self) -> InterventionOptions:
        for name, value in self.__dict__.items():
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise UserInputError(f"{name}: expected a positive number, got {value!r}")
        return self


class _Run:
    """One episode's loop state: steps the env under the controller and keeps the statistics."""

    def __init__(self, env: ValveTurnEnv, ctl: WholeBodyController, hold: float, target: float, frames_every: int = 0):
        self.env, self.ctl, self.sim = env, ctl, env.sim
        self.hold, self.target = hold, target
        self.dt = env.dt
        self.n = env.sim.spec.n_joints
        self.frames_every = frames_every
        self.steps, self.term, self.stop = 0, False, ""
        self.info: dict = {"grasped": False, "success": False, "collision": False}
        self.max_thrust = self.max_torque = self.max_moment = self.max_roll = 0.0
        self.sat_steps = 0
        self.frames: list = []

    def setpoint(self, x: np.ndarray, lam=(0.0, 0.0), rate: np.ndarray | None = None) -> Setpoint:
        return Setpoint(eta=x[:6], q=x[6 : 6 + self.n], lam=np.asarray(lam, float), rate=rate)

    def step(self, sp: Setpoint):
        sim = self.sim
        cmd = self.ctl.command(sp)
        a = np.where(cmd.ctrl >= 0.0, cmd.ctrl / sim.ctrl_hi, cmd.ctrl / -sim.ctrl_lo)  # the env's torque scaling
        _, _, self.term, _, self.info = self.env.step(a)
        self.steps += 1
        self.max_thrust = max(self.max_thrust, cmd.thrust_fraction)
        self.max_torque = max(self.max_torque, cmd.torque_fraction)
        self.max_moment = max(self.max_moment, float(sp.lam[1]))
        self.sat_steps = self.sat_steps + 1 if cmd.saturated else 0
        self.max_roll = max(self.max_roll, abs(float(sim.state()[0][3])))
        if self.frames_every and self.steps % self.frames_every == 0:
            self.frames.append(self.env.render())
        return cmd

    @property
    def saturated_too_long(self) -> bool:
        return self.sat_steps * self.dt >= self.hold


def _rpy_pose(p: np.ndarray, R: np.ndarray) -> np.ndarray:
    return np.concatenate([p, matrix_to_rpy(R)])


class Intervention:
    """Plans once, then runs seeded episodes of the intervention (see the module docstring)."""

    def __init__(
        self,
        spec: UVMSSpec | str = DEFAULT_SPEC,
        configuration: str = "optimal",
        w: float = 1.0,
        options: InterventionOptions | None = None,
        grasp: GraspConfiguration | None = None,
        scene: str | Scene | None = None,
        policy: str | None = None,
    ):
        """``scene``: the valve-panel scene (name, TOML path or :class:`Scene`; default the valve panel);
        ``policy``: a warm-start policy path for the plan and the env's start (default: the spec's shipped one)."""
        if configuration not in CONFIGURATIONS:
            raise UserInputError(f"configuration: expected one of {CONFIGURATIONS}, got {configuration!r}")
        self.spec = spec if isinstance(spec, UVMSSpec) else load_spec(spec)
        self.configuration = configuration
        self.w = HoverProblem.check_w(w)
        self.options = (options or InterventionOptions()).check()
        self.scene = get_scene(scene if scene is not None else VALVE_PANEL.name)
        if self.scene is None:
            raise UserInputError("scene: the intervention needs a valve panel scene, got None")
        self.policy = None if policy is None else str(policy)
        self.problem = HoverProblem(self.spec, w=self.w, scene=self.scene)
        if self.policy is not None:
            from ..policies.warm_start import WarmStart

            self.problem.policy = WarmStart.load(self.policy, spec=self.spec)
        self.model = PinocchioModel(self.spec)
        self.grasp_pose = np.zeros(6)  # the handle centre, EE x-axis into the panel (+x of {I})
        self.grasp = (
            grasp
            if grasp is not None
            else grasp_configuration(self.spec, configuration, self.grasp_pose, w, problem=self.problem)
        )
        self._grasp_solution: Solution | None = None
        if configuration == "optimal":
            sol = self.problem.solve(self.grasp_pose, start=self.problem.pack(self.grasp.eta, self.grasp.q), w=self.w)
            if not sol.success:
                raise GraspPoseError(
                    f"spec '{self.spec.name}', scene '{self.scene.name}': the optimal configuration does not "
                    f"re-solve at the grasp pose {_pose_text(self.grasp_pose)} (w = {self.w:g}: {sol.status}); "
                    "try another w or the nominal configuration"
                )
            self._grasp_solution = sol
        self.turn_moment = self._turn_moment()
        self.frame_skip = max(1, int(round(1.0 / (self.options.control_hz * 0.002))))

    def _turn_moment(self) -> float:
        """N m, the scale of the valve loop's gains: the configuration's predicted holding moment (the
        larger of the level and free-attitude predictions), else the weakest joint's torque limit."""
        m = max(self.grasp.predicted_margin, self.grasp.predicted_margin_free)
        return float(m) if m > 0 else float(np.min(self.spec.arm.torque_limits))

    # ------------------------------------------------------------------ plans
    def _tracked(self, poses: np.ndarray, start: Solution) -> tuple[np.ndarray, dict]:
        """Configurations [eta, q] along ``poses`` from the sensitivity tracker (a failed step holds the last good one)."""
        t0 = time.perf_counter()
        pl = plan(self.problem, poses, method="sensitivity", start=start, w=self.w)
        xs, last = [], None
        for s in pl.steps:
            if s.success or last is None:
                last = np.concatenate([s.eta, s.q])
            xs.append(last)
        tracked = [s.time_s for s in pl.steps if not s.exact_solve]
        stats = {
            "poses": len(pl.steps),
            "exact_solves": pl.n_exact_solves,
            "failed_steps": int(sum(not s.success for s in pl.steps)),
            "median_tracked_step_s": float(np.median(tracked)) if tracked else None,
            "plan_time_s": time.perf_counter() - t0,
        }
        return np.array(xs), stats

    def _ik(self, poses: np.ndarray, n_points: int, q_start: np.ndarray) -> tuple[np.ndarray, dict]:
        """Nominal rule along ``poses``: level vehicle, yaw = EE yaw, IK nearest the previous joints; interpolated."""
        t0 = time.perf_counter()
        idx = np.unique(np.linspace(0, len(poses) - 1, min(n_points, len(poses))).round().astype(int))
        q_ref, pts = np.asarray(q_start, float), []
        for i in idx:
            sol = ik_configuration(self.model, poses[i], 0.0, 0.0, float(poses[i][5]), q_ref)
            if sol is None:
                pts.append(pts[-1] if pts else np.concatenate([self.grasp.eta, self.grasp.q]))
                continue
            q_ref = sol[1]
            pts.append(np.concatenate(sol))
        pts = np.array(pts)
        pts[:, 5] = np.unwrap(pts[:, 5])
        k = np.arange(len(poses))
        xs = np.column_stack([np.interp(k, idx, pts[:, j]) for j in range(pts.shape[1])])
        return xs, {"poses": len(poses), "ik_points": len(idx), "plan_time_s": time.perf_counter() - t0}

    def approach_plan(self, start_pose: np.ndarray, n: int) -> tuple[np.ndarray, dict]:
        poses = ee_path(start_pose, self.grasp_pose, n=n)
        if self.configuration == "optimal":
            xs, stats = self._tracked(poses[::-1], self._grasp_solution)
            return xs[::-1], stats
        xs, stats = self._ik(poses[::-1], self.options.nominal_ik_poses, self.grasp.q)
        return xs[::-1], stats

    def turn_plan(self, p_g: np.ndarray, R_g: np.ndarray, axis_point, axis, angle: float) -> tuple[np.ndarray, dict]:
        """Configurations along the valve rotation (0..angle) of the measured grasp pose."""
        n = self.options.turn_poses
        axis = np.asarray(axis, float) / np.linalg.norm(axis)
        c = np.asarray(axis_point, float)
        poses = []
        for th in np.linspace(0.0, angle, n):
            Rv = _axis_rotation(axis, th)
            poses.append(_rpy_pose(c + Rv @ (p_g - c), Rv @ R_g))
        poses = np.array(poses)
        poses[:, 3:] = np.unwrap(poses[:, 3:], axis=0)
        if self.configuration == "optimal":
            return self._tracked(poses, self._grasp_solution)
        return self._ik(poses, self.options.nominal_ik_poses // 2 + 1, self.grasp.q)

    # ------------------------------------------------------------------ episode
    def make_env(self, render: bool = False, **env_kwargs) -> ValveTurnEnv:
        """A torque-controlled ValveTurn-v0 env on this spec and scene at the loop's rate.

        Its start configuration is the env's own (from ``policy`` when given); where the env finds
        none, the plan's grasp configuration (a verified hovering configuration with the EE at the
        handle) is passed as its start.
        """
        kwargs = {
            "spec": self.spec,
            "scene": self.scene,
            "control": "torque",
            "frame_skip": self.frame_skip,
            "render_mode": "rgb_array" if render else None,
            **({"policy": self.policy} if self.policy is not None else {}),
            **env_kwargs,
        }
        try:
            return ValveTurnEnv(**kwargs)
        except StartConfigurationError:
            if "start" in kwargs:
                raise
            return ValveTurnEnv(**kwargs, start=(self.grasp.eta.copy(), self.grasp.q.copy()))

    def episode(self, env: ValveTurnEnv, seed: int, valve_friction: float | None = None, frames_every: int = 0) -> dict:
        """One seeded episode; returns its episode record (plus diagnostics)."""
        opt = self.options
        sim = env.sim
        _, reset_info = env.reset(seed=int(seed))
        friction = set_valve_friction(sim, valve_friction)
        stiffen_grasp(sim)
        dt = env.dt
        eta0, q0, _ = sim.state()
        p_ee, R_ee = sim.data.site_xpos[sim.site_ee].copy(), sim.data.site_xmat[sim.site_ee].reshape(3, 3).copy()
        n_app = max(2, int(round(opt.approach_time / dt)))
        xs, app_stats = self.approach_plan(_rpy_pose(p_ee, R_ee), n_app)
        # The gains are placed at the start and checked along the plan's set-points and at the grasp.
        held = [(x[:6], x[6:]) for x in xs[:: max(1, n_app // GAIN_CHECKS)]] + [(self.grasp.eta, self.grasp.q)]
        ctl = WholeBodyController(
            sim,
            dt=dt,
            force_axis=self.problem.force_axis,
            moment_axis=self.problem.moment_axis,
            configurations=held,
        )
        run = _Run(env, ctl, opt.saturation_hold, float(reset_info["target_angle"]), frames_every)
        offset = np.concatenate([eta0, q0]) - xs[0]
        offset[5] = wrap_angle(float(offset[5]))
        fade = 1.0 - quintic(np.linspace(0.0, 1.0, n_app))
        xs = xs + fade[:, None] * offset
        rates = _rates(xs, dt)

        # Approach, then wait at the path's end for the env's grasp (the set-point then holds still).
        k, n_wait, grasp_step, turned = 0, int(round(opt.grasp_wait / dt)), None, False
        while not run.info["grasped"] and not run.term and k < n_app + n_wait:
            i = min(k, n_app - 1)
            run.step(run.setpoint(xs[i], rate=rates[i] if k < n_app else None))
            k += 1
            if run.saturated_too_long:
                run.stop = "saturation"
                break
        if run.info["grasped"] and not run.term and not run.stop:
            grasp_step = run.steps
            turned = self._turn(run)
        elif not run.term and not run.stop:
            run.stop = "no grasp"
        if run.term and run.info.get("collision"):
            run.stop = "collision"
        elif run.term and run.info.get("out_of_workspace"):
            run.stop = "workspace"
        if run.stop == "saturation":  # safe stop: let go, drop the moment, hold station for 1 s
            sim.release()
            eta, q, _ = sim.state()
            hold = np.concatenate([eta, q])
            hold[3:5] = 0.0
            for _ in range(int(round(1.0 / dt))):
                if run.term:
                    break
                run.step(run.setpoint(hold))
        success = bool(turned and run.info.get("success", False))
        return {
            "seed": int(seed),
            "success": success,
            "grasped": grasp_step is not None,
            "collision": bool(run.stop == "collision"),
            "valve_angle": float(sim.valve_angle),
            "steps": run.steps,
            "time_s": round(run.steps * dt, 6),
            "max_thrust_fraction": run.max_thrust,
            "max_joint_torque_fraction": run.max_torque,
            "configuration": self.configuration,
            "predicted_margin": self.grasp.predicted_margin,
            "predicted_margin_free": self.grasp.predicted_margin_free,
            "valve_friction": friction,
            "stop_reason": "success" if success else (run.stop or "timeout"),
            "grasp_time_s": None if grasp_step is None else round(grasp_step * dt, 6),
            "max_moment_command": run.max_moment,
            "max_abs_roll": run.max_roll,
            "current_at_start": [float(c) for c in reset_info["current"]],
            "approach_plan": app_stats,
            "_frames": run.frames,
        }

    def _turn(self, run: _Run) -> bool:
        """Settle on the turn plan, then turn with the moment command; True when the env reports success."""
        opt, sim = self.options, run.sim
        m, d, dt = sim.model, sim.data, run.dt
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "valve")
        axis_point, axis = d.xanchor[jid].copy(), d.xaxis[jid].copy()
        p_g, R_g = d.site_xpos[sim.site_ee].copy(), d.site_xmat[sim.site_ee].reshape(3, 3).copy()
        theta0, target = float(sim.valve_angle), run.target
        span = target - theta0
        if span < 0:
            raise UserInputError("target_angle: the moment axis turns the valve the positive way; flip moment_axis")
        xs, _ = self.turn_plan(p_g, R_g, axis_point, axis, span)
        eta, q, _ = sim.state()
        offset = np.concatenate([eta, q]) - xs[0]
        offset[5] = wrap_angle(float(offset[5]))
        thetas = np.linspace(0.0, span, len(xs))
        n_settle = max(1, int(round(opt.settle_time / dt)))
        fade = 1.0 - quintic(np.linspace(0.0, 1.0, n_settle))
        limit = int(round(opt.time_limit / dt))
        integ, ref, j = 0.0, theta0, 0
        while run.steps < limit:
            theta, omega = float(sim.valve_angle), float(d.qvel[sim.valve_dadr])
            s = float(np.clip(theta - theta0, 0.0, span))
            x = np.array([np.interp(s, thetas, xs[:, c]) for c in range(xs.shape[1])])
            mu, e = 0.0, 0.0
            if j < n_settle:
                x = x + fade[j] * offset
            else:  # PI(D) on the ramped angle reference: the moment command lam_mu >= 0
                moving = ref < target
                ref = min(target, ref + opt.turn_rate * dt)
                e = ref - theta
                pid = opt.kp_turn * e + opt.kd_turn * (opt.turn_rate * moving - omega) + opt.ki_turn * integ
                mu = max(0.0, self.turn_moment * pid)
            cmd = run.step(run.setpoint(x, (self._balancing_push(run.ctl, x, mu), mu)))
            if j >= n_settle and not cmd.saturated:
                integ += e * dt
            j += 1
            if run.term:
                return bool(run.info.get("success", False))
            if run.saturated_too_long:
                run.stop = "saturation"
                return False
        return False

    @staticmethod
    def _balancing_push(ctl: WholeBodyController, x: np.ndarray, mu: float) -> float:
        """lam_f >= 0 that best balances the unactuated rows N^T (g_v + E_v [lam_f, mu]) = 0 (thesis eq. 3.2).

        Evaluated at the set-point configuration with roll and pitch at 0, as the LP does: the push
        the prediction relies on (at mu = lam_mu* it is the LP's lam_f*), not a reaction to the
        measured passive roll.
        """
        N = ctl.allocator.N
        if N.shape[0] == 0:
            return 0.0
        n = ctl.n
        eta = np.array(x[:6], float)
        eta[3:5] = 0.0
        q = np.asarray(x[6 : 6 + n], float)
        g = ctl.sim.restoring(eta, q)
        E = ctl.wrench_map(eta, q)
        C = N @ E[:6]
        r = N @ g[:6] + C[:, 1] * mu
        cc = float(C[:, 0] @ C[:, 0])
        if cc < 1e-6:  # no lever: the force cannot help (e.g. along the roll axis)
            return 0.0
        return max(0.0, -float(C[:, 0] @ r) / cc)


def _running_median(a: np.ndarray, window: int) -> np.ndarray:
    """The running median of ``a`` along its rows over ``window`` (odd) rows, the ends held."""
    h = window // 2
    padded = np.pad(a, ((h, h), (0, 0)), mode="edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(padded, 2 * h + 1, axis=0), axis=-1)


def _rates(xs: np.ndarray, dt: float, window: int = RATE_WINDOW) -> np.ndarray:
    """The rates of a set-point sequence [eta, q] held ``dt`` each: [linear, angular velocity in {I}, qdot].

    Forward differences (step k moves the set-point to step k + 1; the angular velocity from the
    relative rotation of successive attitudes, exact at any roll and pitch), the last step at rest,
    each through a running median over ``window`` steps: of the set-points first (an excursion onto
    another branch and back, a flicker between two near optima), then of the differences (a step
    onto another branch). The plan's exact re-solves make those within a control step; they are not
    a motion the vehicle is to follow.
    """
    xs = np.asarray(xs, float).copy()
    xs[:, 3:6] = np.unwrap(xs[:, 3:6], axis=0)
    xs = _running_median(xs, window)
    d = np.zeros_like(xs)
    d[:-1, :3], d[:-1, 6:] = np.diff(xs[:, :3], axis=0) / dt, np.diff(xs[:, 6:], axis=0) / dt
    Rs = [rpy_to_matrix(x[3:6]) for x in xs]
    for k in range(len(xs) - 1):
        d[k, 3:6] = so3_log(Rs[k + 1] @ Rs[k].T) / dt
    out = _running_median(d, window)
    out[-1] = 0.0
    return out


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    if np.allclose(axis, [1.0, 0.0, 0.0]):
        return rot_x(angle)
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K
