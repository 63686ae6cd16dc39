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
   plan's first configuration fades out along the path's own time scaling;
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

:func:`push_test` ramps an external EE wrench on the free-floating UVMS held at its grasp
configuration; :func:`valve_sweep` measures success against the valve's dry friction.
"""

from __future__ import annotations

import math
import platform
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..envs.valve_task import MAX_CURRENT
from ..envs.valve_turn import ValveTurnEnv
from ..fileio import atomic_open
from ..geometry import matrix_to_rpy, rot_x
from ..models.pinocchio_model import PinocchioModel
from ..optim.problem import HoverProblem, Solution
from ..planning import ee_path, plan, quintic
from ..provenance import package_commit
from ..spec import DEFAULT_SPEC, UVMSSpec, load_spec
from ..validation import check_vector, wrap_angle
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

__all__ = [
    "InterventionOptions",
    "Intervention",
    "run_intervention",
    "valve_sweep",
    "push_test",
    "DEFAULT_FRICTION_FRACTIONS",
]

# Valve-sweep frictions as fractions of the optimal configuration's predicted margin: 8 levels
# from 0.2x to 1.6x, denser around 1 where the measured limit should fall.
DEFAULT_FRICTION_FRACTIONS = (0.2, 0.4, 0.6, 0.8, 0.9, 1.0, 1.2, 1.6)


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
    kp_turn: float = 20.0  # N m/rad, moment per rad of angle error
    kd_turn: float = 2.0  # N m s/rad
    ki_turn: float = 20.0  # N m/(rad s)
    turn_poses: int = 41
    nominal_ik_poses: int = 21

    def check(self) -> InterventionOptions:
        for name, value in self.__dict__.items():
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a positive number, got {value!r}")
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

    def setpoint(self, x: np.ndarray, lam=(0.0, 0.0)) -> Setpoint:
        return Setpoint(eta=x[:6], q=x[6 : 6 + self.n], lam=np.asarray(lam, float))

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
    ):
        if configuration not in CONFIGURATIONS:
            raise ValueError(f"configuration: expected one of {CONFIGURATIONS}, got {configuration!r}")
        self.spec = spec if isinstance(spec, UVMSSpec) else load_spec(spec)
        self.configuration = configuration
        self.w = HoverProblem.check_w(w)
        self.options = (options or InterventionOptions()).check()
        self.problem = HoverProblem(self.spec, w=self.w)
        self.model = PinocchioModel(self.spec)
        self.grasp_pose = np.zeros(6)  # the handle centre, EE x-axis into the panel (+x of {I})
        self.grasp = grasp if grasp is not None else grasp_configuration(self.spec, configuration, self.grasp_pose, w)
        self._grasp_solution: Solution | None = None
        if configuration == "optimal":
            sol = self.problem.solve(self.grasp_pose, start=self.problem.pack(self.grasp.eta, self.grasp.q), w=self.w)
            if not sol.success:
                raise GraspPoseError(
                    f"spec '{self.spec.name}': the optimal configuration does not re-solve at the grasp pose "
                    f"{_pose_text(self.grasp_pose)} (w = {self.w:g}: {sol.status}); try another w or the nominal "
                    "configuration"
                )
            self._grasp_solution = sol
        self.frame_skip = max(1, int(round(1.0 / (self.options.control_hz * 0.002))))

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
        return ValveTurnEnv(
            spec=self.spec,
            control="torque",
            frame_skip=self.frame_skip,
            render_mode="rgb_array" if render else None,
            **env_kwargs,
        )

    def episode(self, env: ValveTurnEnv, seed: int, valve_friction: float | None = None, frames_every: int = 0) -> dict:
        """One seeded episode; returns the issue's episode record (plus diagnostics)."""
        opt = self.options
        sim = env.sim
        _, reset_info = env.reset(seed=int(seed))
        friction = set_valve_friction(sim, valve_friction)
        stiffen_grasp(sim)
        ctl = WholeBodyController(
            sim, dt=env.dt, force_axis=self.problem.force_axis, moment_axis=self.problem.moment_axis
        )
        run = _Run(env, ctl, opt.saturation_hold, float(reset_info["target_angle"]), frames_every)
        dt = env.dt
        eta0, q0, _ = sim.state()
        p_ee, R_ee = sim.data.site_xpos[sim.site_ee].copy(), sim.data.site_xmat[sim.site_ee].reshape(3, 3).copy()
        n_app = max(2, int(round(opt.approach_time / dt)))
        xs, app_stats = self.approach_plan(_rpy_pose(p_ee, R_ee), n_app)
        offset = np.concatenate([eta0, q0]) - xs[0]
        offset[5] = wrap_angle(float(offset[5]))
        fade = 1.0 - quintic(np.linspace(0.0, 1.0, n_app))

        # Approach, then wait at the path's end for the env's grasp.
        k, n_wait, grasp_step, turned = 0, int(round(opt.grasp_wait / dt)), None, False
        while not run.info["grasped"] and not run.term and k < n_app + n_wait:
            i = min(k, n_app - 1)
            run.step(run.setpoint(xs[i] + fade[i] * offset))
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
            raise ValueError("target_angle: the moment axis turns the valve the positive way; flip moment_axis")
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
                mu = max(0.0, opt.kp_turn * e + opt.kd_turn * (opt.turn_rate * moving - omega) + opt.ki_turn * integ)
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


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    if np.allclose(axis, [1.0, 0.0, 0.0]):
        return rot_x(angle)
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


def _meta(command: str | None, extra: dict) -> dict:
    commit = package_commit()
    return {
        "command": command,
        "machine": f"{platform.machine()} {platform.system()}",
        "commit": commit or None,
        **extra,
    }


# ---------------------------------------------------------------------------------------------- runs
def _summary(episodes: list[dict]) -> dict:
    n = len(episodes)
    ok = [e for e in episodes if e["success"]]
    reasons: dict[str, int] = {}
    for e in episodes:
        reasons[e["stop_reason"]] = reasons.get(e["stop_reason"], 0) + 1
    thrust = max((e["max_thrust_fraction"] for e in episodes), default=0.0)
    torque = max((e["max_joint_torque_fraction"] for e in episodes), default=0.0)
    return {
        "episodes": n,
        "success_rate": len(ok) / n if n else 0.0,
        "grasp_rate": sum(e["grasped"] for e in episodes) / n if n else 0.0,
        "collision_rate": sum(e["collision"] for e in episodes) / n if n else 0.0,
        "median_time_s": float(np.median([e["time_s"] for e in ok])) if ok else None,
        "max_thrust_fraction": thrust,
        "max_joint_torque_fraction": torque,
        "limit_exceeded": bool(max(thrust, torque) > 1.0 + 1e-9),
        "stop_reasons": reasons,
    }


def _write_frames(frames: list, out: Path, fps: float) -> dict:
    """PNG frames and a half-size animated GIF in ``out``, each file written atomically (never a half image)."""
    from PIL import Image

    out.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    for i, im in enumerate(images):
        with atomic_open(out / f"frame_{i:04d}.png", "wb") as fh:
            im.save(fh, format="PNG")
    gif = out / "episode.gif"
    if images:
        small = [im.resize((im.width // 2, im.height // 2)) for im in images]
        with atomic_open(gif, "wb") as fh:
            small[0].save(
                fh, format="GIF", save_all=True, append_images=small[1:], duration=int(round(1000 / fps)), loop=0
            )
    return {"dir": str(out), "frames": len(images), "gif": str(gif) if images else None}


def run_intervention(
    spec: UVMSSpec | str = DEFAULT_SPEC,
    episodes: int = 10,
    seed: int = 0,
    configuration: str = "optimal",
    valve_friction: float | None = None,
    w: float = 1.0,
    frames_dir: str | Path | None = None,
    options: InterventionOptions | None = None,
    intervention: Intervention | None = None,
    command: str | None = None,
    progress=None,
) -> dict:
    """``uvms-gym intervene``: K seeded episodes (seeds seed .. seed + K - 1); the issue's JSON dict."""
    if int(episodes) != episodes or episodes < 1:
        raise ValueError(f"episodes: expected a positive integer, got {episodes!r}")
    if valve_friction is not None and not (math.isfinite(valve_friction) and valve_friction >= 0):
        raise ValueError(f"valve_friction: expected a finite non-negative number (N m), got {valve_friction!r}")
    t0 = time.perf_counter()
    iv = intervention or Intervention(spec, configuration, w, options)
    env = iv.make_env()
    fps = 10.0
    rows, frames_info = [], None
    for i in range(int(episodes)):
        s = int(seed) + i
        if i == 0 and frames_dir is not None:
            renv = iv.make_env(render=True)
            every = max(1, int(round(1.0 / (fps * renv.dt))))
            rec = iv.episode(renv, s, valve_friction, frames_every=every)
            frames_info = _write_frames(rec["_frames"], Path(frames_dir), fps)
            renv.close()
        else:
            rec = iv.episode(env, s, valve_friction)
        rec.pop("_frames", None)
        rows.append(rec)
        if progress is not None:
            progress(rec)
    env.close()
    summary = _summary(rows) | {
        "configuration": iv.configuration,
        "predicted_margin": iv.grasp.predicted_margin,
        "predicted_margin_free": iv.grasp.predicted_margin_free,
        "valve_friction": rows[0]["valve_friction"],
    }
    meta = _meta(
        command,
        {
            "spec": iv.spec.name,
            "seed": int(seed),
            "w": iv.w,
            "control_hz": 1.0 / env.dt,
            "options": iv.options.__dict__,
            "grasp": iv.grasp.to_dict(),
            "frames": frames_info,
            "wall_time_s": time.perf_counter() - t0,
        },
    )
    return {"episodes": rows, "summary": summary, "meta": meta}


def valve_sweep(
    spec: UVMSSpec | str = DEFAULT_SPEC,
    episodes: int = 10,
    seed: int = 0,
    frictions=None,
    w: float = 1.0,
    configurations=CONFIGURATIONS,
    options: InterventionOptions | None = None,
    command: str | None = None,
    progress=None,
    interventions: dict | None = None,
) -> dict:
    """``uvms-gym valve-sweep``: success rate against the valve's dry friction for each configuration.

    Default frictions: :data:`DEFAULT_FRICTION_FRACTIONS` times the optimal configuration's
    predicted (level) margin. Every (configuration, friction) cell runs the same seeds.
    """
    if int(episodes) != episodes or episodes < 1:
        raise ValueError(f"episodes: expected a positive integer, got {episodes!r}")
    t0 = time.perf_counter()
    spec = spec if isinstance(spec, UVMSSpec) else load_spec(spec)
    given = interventions or {}
    ivs = {c: given[c] if c in given else Intervention(spec, c, w, options) for c in configurations}
    ref = ivs["optimal"].grasp.predicted_margin if "optimal" in ivs else None
    if frictions is None:
        if not ref:
            raise ValueError("frictions: give them explicitly (no optimal configuration margin to scale)")
        frictions = [round(f * ref, 6) for f in DEFAULT_FRICTION_FRACTIONS]
    frictions = [float(f) for f in frictions]
    for f in frictions:
        if not (math.isfinite(f) and f >= 0):
            raise ValueError(f"frictions: expected finite non-negative numbers (N m), got {f!r}")
    rows, summary = [], {}
    for c, iv in ivs.items():
        env = iv.make_env()
        for f in frictions:
            eps = [iv.episode(env, int(seed) + i, f) for i in range(int(episodes))]
            for e in eps:
                e.pop("_frames", None)
            s = _summary(eps)
            row = {
                "configuration": c,
                "valve_friction": f,
                "episodes": len(eps),
                "success_rate": s["success_rate"],
                "predicted_margin": iv.grasp.predicted_margin,
                "predicted_margin_free": iv.grasp.predicted_margin_free,
                "friction_fraction": f / ref if ref else None,
                "stop_reasons": s["stop_reasons"],
                "max_thrust_fraction": s["max_thrust_fraction"],
                "max_joint_torque_fraction": s["max_joint_torque_fraction"],
            }
            rows.append(row)
            if progress is not None:
                progress(row)
        env.close()
        mine = [r for r in rows if r["configuration"] == c]
        turning = [r["valve_friction"] for r in mine if r["success_rate"] >= 0.5]
        below = [r["success_rate"] for r in mine if r["valve_friction"] <= 0.8 * iv.grasp.predicted_margin]
        measured = max(turning) if turning else 0.0
        summary[c] = {
            "predicted_margin": iv.grasp.predicted_margin,
            "predicted_margin_free": iv.grasp.predicted_margin_free,
            "measured_margin": measured,  # largest friction turned in >= 50% of the episodes
            "measured_over_predicted": measured / iv.grasp.predicted_margin if iv.grasp.predicted_margin else None,
            "measured_over_predicted_free": (
                measured / iv.grasp.predicted_margin_free if iv.grasp.predicted_margin_free else None
            ),
            "min_success_at_or_below_0.8_predicted": min(below) if below else None,
        }
    meta = _meta(
        command,
        {
            "spec": spec.name,
            "seed": int(seed),
            "w": float(w),
            "frictions": frictions,
            "friction_fractions_of": "the optimal configuration's predicted (level) margin",
            "options": next(iter(ivs.values())).options.__dict__,
            "wall_time_s": time.perf_counter() - t0,
        },
    )
    return {"rows": rows, "summary": summary, "meta": meta}


def sweep_plot(out: dict, path: str | Path, extra: tuple[dict, ...] = ()) -> None:
    """Success rate and peak thrust use against valve friction per configuration, predicted margins marked.

    ``extra``: further sweeps (e.g. finer levels near the limit) whose rows join the same lines.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for o in (out, *extra) for r in o["rows"]]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.6, 3.8))
    styles = {"optimal": ("tab:blue", "o", "-"), "nominal": ("tab:orange", "s", "--")}
    for c in dict.fromkeys(r["configuration"] for r in rows):
        mine = sorted((r for r in rows if r["configuration"] == c), key=lambda r: r["valve_friction"])
        col, mk, ls = styles.get(c, (None, "^", ":"))
        f = [r["valve_friction"] for r in mine]
        ax.plot(f, [r["success_rate"] for r in mine], marker=mk, ls=ls, color=col, label=c, mfc="none")
        bx.plot(f, [r["max_thrust_fraction"] for r in mine], marker=mk, ls=ls, color=col, label=c, mfc="none")
        s = out["summary"][c]
        for axis in (ax, bx):
            axis.axvline(s["predicted_margin"], color=col, ls="-", lw=0.8, alpha=0.5)
            axis.axvline(s["predicted_margin_free"], color=col, ls=":", lw=1.2, alpha=0.7)
    ax.set_xlabel("valve dry friction (N m)")
    ax.set_ylabel("grasp-and-turn success rate")
    ax.set_ylim(-0.05, 1.05)
    bx.set_xlabel("valve dry friction (N m)")
    bx.set_ylabel("peak thrust / limit over the episodes")
    bx.set_ylim(0, 1.05)
    ax.set_title("vertical lines: predicted margin (solid level, dotted free attitude)", fontsize=8)
    ax.legend()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:  # the format from the suffix, as savefig(path) would
        fig.savefig(fh, dpi=120, format=Path(path).suffix[1:].lower() or "png")
    plt.close(fig)


def push_test(
    spec: UVMSSpec | str = DEFAULT_SPEC,
    configuration: str = "optimal",
    w: float = 1.0,
    ramp_time: float = 40.0,
    ramp_to: float = 1.5,
    settle_time: float = 3.0,
    pos_tol: float = 0.01,
    ang_tol: float = 0.02,
    current=(0.0, 0.0, 0.0),
    control_hz: float = 50.0,
    intervention: Intervention | None = None,
    command: str | None = None,
) -> dict:
    """``uvms-gym push-test``: ramp an external EE wrench along the task axes; the largest held vs the LP.

    The free-floating UVMS (no grasp) starts at rest at its grasp configuration; after
    ``settle_time`` the EE wrench h_e = s [lam_f* e_f; lam_mu* e_mu] (the wrench the EE exerts;
    the environment pushes back with -h_e) ramps s from 0 to ``ramp_to`` over ``ramp_time``,
    with lam* the LP's maximiser for the prediction (level attitude, or the free-attitude one when
    the level LP holds no moment). The controller knows h_e (its feed-forward). The measured
    margin is the moment s lam_mu* at the last instant the EE was still within ``pos_tol`` m and
    ``ang_tol`` rad of its pose at the start of the ramp, every instant before included.
    """
    from ..envs._valve_sim import ValveSim

    for name, v in (("ramp_time", ramp_time), ("ramp_to", ramp_to), ("pos_tol", pos_tol), ("ang_tol", ang_tol)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name}: expected a positive number, got {v!r}")
    current_v = check_vector(current, 3, "current")
    if not math.hypot(*current_v.tolist()) <= MAX_CURRENT:
        raise ValueError(f"current: expected at most {MAX_CURRENT:g} m/s, got {current_v.tolist()}")
    t0 = time.perf_counter()
    iv = intervention or Intervention(spec, configuration, w, InterventionOptions(control_hz=control_hz))
    g = iv.grasp
    level = g.predicted_margin >= g.predicted_margin_free - 1e-9 or g.predicted_margin > 0
    lam_star = np.asarray(g.lam if level else g.lam_free, float)
    predicted = float(lam_star[1])
    sim = ValveSim(iv.spec)
    sim.current = current_v
    ctl = WholeBodyController(sim, dt=iv.frame_skip * float(sim.model.opt.timestep))
    dt = ctl.dt
    sim.set_state(g.eta, g.q)
    p_ref, R_ref = sim.fk(g.eta, g.q)
    from ..geometry import so3_log

    e_f = R_ref @ iv.problem.force_axis
    e_mu = R_ref @ iv.problem.moment_axis
    n_settle, n_ramp = int(round(settle_time / dt)), int(round(ramp_time / dt))
    held, failed_at, sat_onset, trace = 0.0, None, None, []
    max_thrust = max_torque = 0.0
    for k in range(n_settle + n_ramp):
        s = 0.0 if k < n_settle else ramp_to * (k - n_settle) / n_ramp
        lam = s * lam_star
        cmd = ctl.command(Setpoint(g.eta, g.q, lam))
        h = np.concatenate([lam[0] * e_f, lam[1] * e_mu])
        sim.step(cmd.ctrl, ee_wrench=h, n_steps=iv.frame_skip)
        max_thrust, max_torque = max(max_thrust, cmd.thrust_fraction), max(max_torque, cmd.torque_fraction)
        d = sim.data
        p, R = d.site_xpos[sim.site_ee], d.site_xmat[sim.site_ee].reshape(3, 3)
        pe, ae = float(np.linalg.norm(p - p_ref)), float(np.linalg.norm(so3_log(R_ref.T @ R)))
        if cmd.saturated and sat_onset is None and k >= n_settle:
            sat_onset = float(lam[1])
        inside = pe <= pos_tol and ae <= ang_tol
        if k >= n_settle:
            if inside and failed_at is None:
                held = float(lam[1])
            elif failed_at is None:
                failed_at = {"moment": float(lam[1]), "position_error": pe, "angle_error": ae}
        elif not inside and k == n_settle - 1:
            failed_at = {"moment": 0.0, "position_error": pe, "angle_error": ae}
        if k % 5 == 0:
            eta = sim.state()[0]
            trace.append(
                [round(k * dt, 3), float(lam[1]), pe, ae, float(eta[3]), cmd.thrust_fraction, cmd.torque_fraction]
            )
    return {
        "configuration": iv.configuration,
        "w": iv.w,
        "predicted_margin": g.predicted_margin,
        "predicted_margin_free": g.predicted_margin_free,
        "prediction_used": "level" if level else "free",
        "predicted": predicted,
        "measured_margin": held,
        "measured_over_predicted": held / predicted if predicted > 0 else None,
        "wrench_direction": lam_star.tolist(),
        "first_saturation_moment": sat_onset,
        "left_tolerance": failed_at,
        "max_thrust_fraction": max_thrust,
        "max_joint_torque_fraction": max_torque,
        "tolerance": {"position_m": pos_tol, "angle_rad": ang_tol},
        "trace_columns": [
            "t_s",
            "moment_Nm",
            "ee_position_error_m",
            "ee_angle_error_rad",
            "roll_rad",
            "thrust_fraction",
            "joint_torque_fraction",
        ],
        "trace": trace,
        "meta": _meta(
            command,
            {
                "spec": iv.spec.name,
                "ramp_time_s": ramp_time,
                "ramp_to": ramp_to,
                "settle_time_s": settle_time,
                "current": list(map(float, current)),
                "control_hz": 1.0 / dt,
                "grasp": g.to_dict(),
                "wall_time_s": time.perf_counter() - t0,
            },
        ),
    }
