"""The closed-loop experiments: runs of seeded intervention episodes, the valve sweep, the push test, their outputs.

* :func:`run_intervention` (``uvms-gym intervene``): K seeded episodes of
  :class:`~uvms_gym.control.intervention.Intervention`, with the first one's frames and GIF;
* :func:`valve_sweep` (``uvms-gym valve-sweep``): success against the valve's dry friction per
  configuration, and :func:`sweep_plot`;
* :func:`push_test` (``uvms-gym push-test``): ramps an external EE wrench on the free-floating
  UVMS held at its grasp configuration and measures the largest wrench it holds.
"""

from __future__ import annotations

import math
import platform
import time
from pathlib import Path

import numpy as np

from ..envs.valve_task import MAX_CURRENT
from ..errors import UserInputError
from ..fileio import atomic_open
from ..geometry import so3_log
from ..provenance import package_commit
from ..spec import DEFAULT_SPEC, UVMSSpec, load_spec
from ..validation import check_vector
from .configurations import CONFIGURATIONS
from .intervention import Intervention, InterventionOptions
from .whole_body import Setpoint, WholeBodyController

__all__ = ["run_intervention", "valve_sweep", "sweep_plot", "push_test", "DEFAULT_FRICTION_FRACTIONS"]

# Valve-sweep frictions as fractions of the optimal configuration's predicted margin: 8 levels
# from 0.2x to 1.6x, denser around 1 where the measured limit should fall.
DEFAULT_FRICTION_FRACTIONS = (0.2, 0.4, 0.6, 0.8, 0.9, 1.0, 1.2, 1.6)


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
    scene=None,
    policy: str | None = None,
) -> dict:
    """``uvms-gym intervene``: K seeded episodes (seeds seed .. seed + K - 1): episode records, summary and meta.

    ``scene`` and ``policy``: see :class:`~uvms_gym.control.intervention.Intervention`.
    """
    if int(episodes) != episodes or episodes < 1:
        raise UserInputError(f"episodes: expected a positive integer, got {episodes!r}")
    if valve_friction is not None and not (math.isfinite(valve_friction) and valve_friction >= 0):
        raise UserInputError(f"valve_friction: expected a finite non-negative number (N m), got {valve_friction!r}")
    t0 = time.perf_counter()
    iv = intervention or Intervention(spec, configuration, w, options, scene=scene, policy=policy)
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
            "scene": iv.scene.name,
            "policy": iv.policy,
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
    scene=None,
    policy: str | None = None,
) -> dict:
    """``uvms-gym valve-sweep``: success rate against the valve's dry friction for each configuration.

    Default frictions: :data:`DEFAULT_FRICTION_FRACTIONS` times the optimal configuration's
    predicted (level) margin. Every (configuration, friction) cell runs the same seeds.
    """
    if int(episodes) != episodes or episodes < 1:
        raise UserInputError(f"episodes: expected a positive integer, got {episodes!r}")
    t0 = time.perf_counter()
    spec = spec if isinstance(spec, UVMSSpec) else load_spec(spec)
    given = interventions or {}
    ivs = {
        c: given[c] if c in given else Intervention(spec, c, w, options, scene=scene, policy=policy)
        for c in configurations
    }
    ref = ivs["optimal"].grasp.predicted_margin if "optimal" in ivs else None
    if frictions is None:
        if not ref:
            raise UserInputError("frictions: give them explicitly (no optimal configuration margin to scale)")
        frictions = [round(f * ref, 6) for f in DEFAULT_FRICTION_FRACTIONS]
    frictions = [float(f) for f in frictions]
    for f in frictions:
        if not (math.isfinite(f) and f >= 0):
            raise UserInputError(f"frictions: expected finite non-negative numbers (N m), got {f!r}")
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
            "scene": next(iter(ivs.values())).scene.name,
            "policy": policy,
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
    ax.plot([], [], color="0.4", ls="-", lw=0.8, label="predicted margin (level)")
    ax.plot([], [], color="0.4", ls=":", lw=1.2, label="predicted margin (free attitude)")
    ax.legend(fontsize=8)
    fig.suptitle("Valve sweep: grasp-and-turn success and peak thrust against valve friction")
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
    scene=None,
    policy: str | None = None,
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
            raise UserInputError(f"{name}: expected a positive number, got {v!r}")
    current_v = check_vector(current, 3, "current")
    if not math.hypot(*current_v.tolist()) <= MAX_CURRENT:
        raise UserInputError(f"current: expected at most {MAX_CURRENT:g} m/s, got {current_v.tolist()}")
    t0 = time.perf_counter()
    iv = intervention or Intervention(
        spec, configuration, w, InterventionOptions(control_hz=control_hz), scene=scene, policy=policy
    )
    g = iv.grasp
    level = g.predicted_margin >= g.predicted_margin_free - 1e-9 or g.predicted_margin > 0
    lam_star = np.asarray(g.lam if level else g.lam_free, float)
    predicted = float(lam_star[1])
    sim = ValveSim(iv.spec, scene=iv.scene)
    sim.current = current_v
    sim.set_state(g.eta, g.q)  # (the controller's gains are placed at the configuration it holds)
    ctl = WholeBodyController(sim, dt=iv.frame_skip * float(sim.model.opt.timestep))
    dt = ctl.dt
    p_ref, R_ref = sim.fk(g.eta, g.q)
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
                "scene": iv.scene.name,
                "policy": iv.policy,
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
