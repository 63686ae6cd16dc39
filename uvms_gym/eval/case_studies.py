"""The thesis's reach-to-grasp case studies (thesis sec. 4.2-4.3).

Each case plans hovering configurations along a 100-pose EE path from a start pose ~4-5 m from
the valve panel to the valve head, writes the sequence as JSON, the thesis's plots (vehicle pose,
joint angles and lambda vs step) and MuJoCo snapshots at steps 0, 20, 40, 60, 80 and the last.

The first pose is solved by a small deterministic multistart (the cold start plus starts with
the vehicle placed behind the EE, see :func:`first_solution`), keeping the best verified optimum,
so that a far-from-panel start pose does not depend on the cold start alone.

The thesis poses (:data:`CASES`) are the Girona500's, in the default scene and distribution. A
platform with its own shipped scene and distribution (``uvms_gym/data/scenes/<spec>.toml`` and
``uvms_gym/data/distributions/<spec>.toml``, see :func:`platform_of`) gets the same four cases
derived from them (:func:`cases_for`): each start position is the thesis's scaled by the panel's
size relative to the default panel (``panel_half_size``; the BlueROV2's start ~2.5 m from its
small panel, not ~5 m), each goal the thesis's clipped into the distribution's box, and every
orientation clipped to the distribution's roll, pitch and yaw bounds (what the platform's arm and
vehicle are sized to reach).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserInputError
from ..fileio import atomic_write
from ..geometry import rot_z
from ..optim import HoverProblem, Solution
from ..optim.multistart import best_of
from ..planning import Plan, ee_path, plan
from ..scene import VALVE_PANEL, Scene, scene_names
from ..spec import UVMSSpec, load_spec
from ..tasks import TaskDistribution, distribution_names, get_distribution
from .plots import save_figure

__all__ = [
    "CaseStudy",
    "CASES",
    "SNAPSHOT_STEPS",
    "platform_of",
    "cases_for",
    "first_solution",
    "run_case_study",
    "compare_cases",
    "case_summary_text",
]

PI = np.pi
SNAPSHOT_STEPS = (0, 20, 40, 60, 80)  # plus the final step
SAME_OPTIMUM_GAP = 1e-6  # relative objective gap within which two verified optima have the same value


@dataclass(frozen=True)
class CaseStudy:
    number: int
    start_pose: tuple[float, ...]
    goal_pose: tuple[float, ...]
    w: float
    method: str  # "resolve" or "sensitivity"
    title: str


CASES: dict[int, CaseStudy] = {
    1: CaseStudy(1, (-4.3, 2.5, -1.1, 0.0, -PI / 8, -PI / 5), (0, 0, 0, 0, 0, 0), 0.9, "resolve", "thesis 4.2.1"),
    2: CaseStudy(2, (-4.0, -1.5, -1.0, 0.0, -PI / 8, PI / 12), (0, 0, 0, PI / 2, 0, 0), 0.9, "resolve", "thesis 4.2.2"),
    3: CaseStudy(3, (-4.5, -3.0, -1.0, 0.0, -PI / 10, PI / 6), (0, 0, 0, 0, 0, 0), 0.0, "resolve", "thesis 4.2.3"),
    4: CaseStudy(
        4, (-4.3, 2.5, -1.1, 0.0, -PI / 8, -PI / 5), (0, 0, 0, 0, 0, 0), 0.9, "sensitivity", "thesis 4.3 (case 1 path)"
    ),
}


# ---------------------------------------------------------------------------------------- platforms
def platform_of(spec: UVMSSpec) -> tuple[str, str]:
    """(scene, distribution) names of the platform ``spec`` is: its shipped scene and distribution
    (named as the spec) where they ship, else the default ``valve_panel`` and ``default``."""
    scene = spec.name if spec.name in scene_names() else "valve_panel"
    distribution = spec.name if spec.name in distribution_names() else "default"
    return scene, distribution


def cases_for(scene: Scene | None, distribution: TaskDistribution) -> dict[int, CaseStudy]:
    """The four case studies in ``scene`` for tasks of ``distribution``: :data:`CASES` itself in the
    default scene and distribution, else derived from them as the module docstring says."""
    if (scene is None or scene == VALVE_PANEL) and distribution.is_default:
        return CASES
    scale = (scene.panel_half_size if scene is not None else VALVE_PANEL.panel_half_size) / VALVE_PANEL.panel_half_size
    lo, hi = distribution.bounds[:, 0], distribution.bounds[:, 1]

    def derived(case: CaseStudy) -> CaseStudy:
        start = np.concatenate([scale * np.asarray(case.start_pose[:3]), np.clip(case.start_pose[3:], lo[3:], hi[3:])])
        goal = np.clip(np.asarray(case.goal_pose, float), lo, hi)
        title = f"{case.title}, derived for scene {getattr(scene, 'name', None)!r}, distribution {distribution.name!r}"
        return CaseStudy(case.number, tuple(map(float, start)), tuple(map(float, goal)), case.w, case.method, title)

    return {n: derived(c) for n, c in CASES.items()}


# ---------------------------------------------------------------------------------------- first pose
def _behind_ee_starts(problem: HoverProblem, pose) -> list[np.ndarray]:
    """Starts with the vehicle ~1.3 m behind and slightly above the EE, level, facing along it.

    At the case-study goals the optimum has the vehicle 1.3 m behind the EE and 0.15-0.2 m above
    it; yaw offsets of 0 and +-0.4 rad cover the arm's reach to either side.
    """
    arm = problem.spec.arm
    q_mid = 0.5 * (arm.joint_lower + arm.joint_upper)
    starts = []
    for dpsi in (0.0, -0.4, 0.4):
        psi = pose[5] + dpsi
        p = np.asarray(pose[:3], float) - rot_z(psi) @ np.array([1.3, 0.0, 0.0]) + np.array([0.0, 0.0, -0.15])
        starts.append(problem.pack([*p, 0.0, 0.0, psi], q_mid))
    return starts


def first_solution(problem: HoverProblem, pose, w: float | None = None) -> Solution:
    """The best verified optimum at ``pose`` over the cold start and three behind-the-EE starts.

    Deterministic; ties keep the earlier start. If none succeeds, the cold-start result is returned.
    """
    return best_of(problem, pose, ["cold", *_behind_ee_starts(problem, pose)], w=w)[0]


# ---------------------------------------------------------------------------------------- summary
def _checks(spec: UVMSSpec, result: Plan) -> list[str]:
    """Textual checks of the thesis observations on one case (sec. 4.2-4.3)."""
    eta, q = result.eta, result.q
    lo, hi = spec.arm.joint_lower, spec.arm.joint_upper
    rp = float(np.max(np.abs(eta[:, 3:5]))) if len(eta) else np.inf
    margin = float(np.min(np.minimum(q - lo, hi - q))) if len(q) else -np.inf
    worst = float(np.max(result.max_violation)) if len(q) else np.inf
    out = [
        f"{'PASS' if rp <= 1e-9 else 'FAIL'}: vehicle roll/pitch held at 0 (max |roll|, |pitch| = {rp:.1e} rad)",
        f"{'PASS' if margin >= -1e-9 else 'FAIL'}: joints within limits (min margin {margin:.4f} rad)",
        f"{'PASS' if result.success else 'FAIL'}: every step verified (max violation {worst:.1e}, tol 1e-6)",
    ]
    return out


def _summary(spec: UVMSSpec, case: CaseStudy, result: Plan) -> dict:
    steps = result.steps
    last = steps[-1]
    times = result.time_s
    tracked = [s.time_s for s in steps if not s.exact_solve]
    exact = [s.time_s for s in steps if s.exact_solve]
    mv = result.max_violation
    return {
        "n_steps": len(steps),
        "exact_solves": result.n_exact_solves,
        # Where the sensitivity tracker left tracking for an exact re-solve (the re-solve planner
        # solves exactly at every step by design).
        "resolves": [{"step": k, "reason": r} for k, r in result.resolves] if result.method == "sensitivity" else [],
        "median_step_time_s": float(np.median(times)),
        "median_exact_step_time_s": float(np.median(exact)) if exact else None,
        "median_tracked_step_time_s": float(np.median(tracked)) if tracked else None,
        "total_time_s": float(np.sum(times)),
        "final_objective": float(last.objective),
        "final_lam": [float(v) for v in last.lam],  # wrench margin: force along, moment about e_f/e_mu
        "max_violation": float(np.max(mv)) if np.all(np.isfinite(mv)) else None,
        "all_success": result.success,
        "final_eta": [float(v) for v in last.eta],
        "final_q": [float(v) for v in last.q],
        "checks": _checks(spec, result),
    }


def compare_cases(results: dict[int, dict]) -> list[str]:
    """Cross-case thesis observations: cases 1 and 2 end alike except q4; case 4 ends where case 1 does
    (or, where the optimum is not unique, at the same optimal value).

    Args:
        results: case number -> the dict returned by :func:`run_case_study` (or its JSON).
    """
    out = []

    def final(n):
        s = results[n]["summary"]
        return np.array(s["final_eta"]), np.array(s["final_q"])

    if 1 in results and 2 in results:
        (e1, q1), (e2, q2) = final(1), final(2)
        others = float(max(np.max(np.abs(e1 - e2)), np.max(np.abs(q1[:-1] - q2[:-1]))))
        dq4 = float(abs(q1[-1] - q2[-1]))
        ok = dq4 > 10 * max(others, 1e-3)
        out.append(
            f"{'PASS' if ok else 'FAIL'}: cases 1 and 2 end alike except q4 "
            f"(|dq4| = {dq4:.4f} rad, max other difference {others:.2e})"
        )
    if 1 in results and 4 in results:
        (e1, q1), (e4, q4) = final(1), final(4)
        d = float(max(np.max(np.abs(e1 - e4)), np.max(np.abs(q1 - q4))))
        o1, o4 = results[1]["summary"]["final_objective"], results[4]["summary"]["final_objective"]
        gap = abs(o1 - o4) / max(abs(o1), 1e-12)
        same_point = d <= 1e-4 and gap <= 5e-3
        # Where the optimum is not unique (a bound-limited wrench margin, a flat set of optimal
        # configurations, as for the BlueROV2's Alpha 5), the tracker may end at another point of
        # the set: the same optimal value to the solvers' precision is then the observation.
        same_value = gap <= SAME_OPTIMUM_GAP and results[4]["summary"]["all_success"]
        where = "ends where case 1 ends" if same_point or not same_value else "ends at case 1's optimum value"
        out.append(
            f"{'PASS' if same_point or same_value else 'FAIL'}: case 4 (sensitivity tracker) {where} "
            f"(max |d eta|, |d q| = {d:.2e}, objective gap {100 * gap:.2e} %)"
        )
    return out


def case_summary_text(result: dict) -> str:
    """A short human-readable summary of one :func:`run_case_study` result."""
    s = result["summary"]
    lines = [
        f"Case {result['case']} ({result['method']}, w = {result['w']:g}): {s['n_steps']} steps, "
        f"{s['exact_solves']} exact solves, all verified: {s['all_success']}",
        f"  median step time {1e3 * s['median_step_time_s']:.2f} ms (total {s['total_time_s']:.2f} s)",
        f"  final objective {s['final_objective']:.4f} (lam_f = {s['final_lam'][0]:.3f} N, "
        f"lam_mu = {s['final_lam'][1]:.3f} N m), max violation "
        + ("n/a" if s["max_violation"] is None else f"{s['max_violation']:.1e}"),
        "  final eta = [" + ", ".join(f"{v:.4f}" for v in s["final_eta"]) + "]",
        "  final q   = [" + ", ".join(f"{v:.4f}" for v in s["final_q"]) + "]",
    ]
    lines += [f"  {c}" for c in s["checks"]]
    if s["resolves"]:
        lines.append(f"  re-solves at steps {[r['step'] for r in s['resolves']]}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------- outputs
def _plots(spec: UVMSSpec, case: CaseStudy, result: Plan, out_dir: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = np.arange(len(result.steps))
    eta = result.eta.copy()
    eta[:, 3:] = np.unwrap(eta[:, 3:], axis=0)
    files = []
    tag = f"case-{case.number}"

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for i, name in enumerate(("x", "y", "z")):
        a1.plot(k, eta[:, i], label=name)
    a1.set_ylabel("vehicle position [m]")
    a1.legend(loc="best")
    for i, (name, ls) in enumerate((("roll", "-"), ("pitch", "--"), ("yaw", "-"))):
        a2.plot(k, eta[:, 3 + i], ls, label=name)
    a2.set_ylabel("vehicle Euler angles [rad]")
    a2.set_xlabel("step")
    a2.legend(loc="best")
    fig.suptitle(f"Case {case.number}: vehicle pose ({result.method})")
    files.append(f"{tag}-vehicle.png")
    save_figure(fig, out_dir / files[-1], dpi=100)

    n = spec.n_joints
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.8 * n + 1), sharex=True)
    for i, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(k, result.q[:, i], color=f"C{i}")
        ax.axhline(spec.arm.joint_lower[i], color="k", ls="--", lw=0.8)
        ax.axhline(spec.arm.joint_upper[i], color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"q{i + 1} [rad]")
    np.atleast_1d(axes)[-1].set_xlabel("step")
    fig.suptitle(f"Case {case.number}: joint angles (dashed: limits)")
    files.append(f"{tag}-joints.png")
    save_figure(fig, out_dir / files[-1], dpi=100)

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(k, result.lam[:, 0], label="lam_f [N]")
    ax.plot(k, result.lam[:, 1], label="lam_mu [N m]")
    exact = [i for i, s in enumerate(result.steps) if s.exact_solve]
    ax.plot(exact, result.lam[exact, 0], "k.", ms=3, label="exact solve")
    ax.set_xlabel("step")
    ax.set_ylabel("wrench magnitude")
    ax.legend(loc="best")
    fig.suptitle(f"Case {case.number}: lambda (w = {result.w:g})")
    files.append(f"{tag}-lambda.png")
    save_figure(fig, out_dir / files[-1], dpi=100)
    return files


def _snapshots(
    spec: UVMSSpec, case: CaseStudy, result: Plan, out_dir: Path, scene=None, width=800, height=600
) -> list[str]:
    """Captioned MuJoCo snapshots (case, step, planning time so far) from a camera following the vehicle."""
    from ..models.mujoco_model import MujocoModel
    from ..models.rendering import Renderer, follow_vehicle, save_snapshot

    last = len(result.steps) - 1
    steps = sorted({s for s in SNAPSHOT_STEPS if s <= last} | {last})
    elapsed = np.cumsum([s.time_s for s in result.steps])
    model = MujocoModel(spec, scene=scene)
    files = []
    with Renderer(model.model, follow_vehicle(spec, width, height)) as renderer:
        for s in steps:
            st = result.steps[s]
            model.set_state(st.eta, st.q)
            caption = f"case {case.number} ({result.method}), step {s}/{last}, t = {elapsed[s]:.2f} s of planning"
            files.append(f"case-{case.number}-step-{s:03d}.png")
            save_snapshot(renderer.render(model.data), caption, out_dir / files[-1])
    return files


def run_case_study(
    n: int,
    out_dir: str | Path,
    n_steps: int = 100,
    render: bool = True,
    problem: HoverProblem | None = None,
    spec: UVMSSpec | None = None,
) -> dict:
    """Run thesis case study ``n`` (1-4) and write ``out_dir/case-N.json``, plots and snapshots.

    Args:
        n: case number (see ``CASES``).
        out_dir: output directory (created if missing).
        n_steps: poses on the EE path (the thesis uses 100).
        render: also write the PNG plots and MuJoCo snapshots (steps 0, 20, 40, 60, 80, last).
        problem: a HoverProblem to reuse (default: a new one for ``spec`` in its platform's scene).
        spec: the UVMS (default: ``load_spec()``; ignored when ``problem`` is given).

    The poses are the thesis's (:data:`CASES`) in the default scene and distribution, else derived
    from the problem's scene and the spec's platform distribution (:func:`cases_for`).
    """
    if n not in CASES:
        raise UserInputError(f"n: expected a case number in {sorted(CASES)}, got {n!r}")
    if problem is None:
        spec = spec if spec is not None else load_spec()
        problem = HoverProblem(spec, w=CASES[n].w, scene=platform_of(spec)[0])
    spec = problem.spec
    case = cases_for(problem.scene, get_distribution(platform_of(spec)[1]))[n]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    poses = ee_path(case.start_pose, case.goal_pose, n_steps)
    t0 = time.perf_counter()
    start = first_solution(problem, poses[0], w=case.w)
    t_first = time.perf_counter() - t0
    result = plan(problem, poses, method=case.method, start=start, w=case.w)
    data = {
        "case": n,
        "method": case.method,
        "w": case.w,
        "title": case.title,
        "scene": None if problem.scene is None else problem.scene.name,
        "start_pose": [float(v) for v in case.start_pose],
        "goal_pose": [float(v) for v in case.goal_pose],
        "steps": [s.to_dict() for s in result.steps],
        "summary": _summary(spec, case, result),
    }
    data["summary"]["first_pose_multistart_time_s"] = t_first
    if render:
        snapshots = _snapshots(spec, case, result, out, scene=problem.scene)
        data["files"] = {"plots": _plots(spec, case, result, out), "snapshots": snapshots}
    atomic_write(out / f"case-{n}.json", json.dumps(data, indent=1) + "\n")
    return data
