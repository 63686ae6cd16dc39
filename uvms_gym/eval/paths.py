"""Path benchmark: warm re-solve vs the KKT-sensitivity tracker along reach-to-grasp paths.

Both planners run on the same poses, one after the other, path by path, from the same first
exact solution; per-step times include the independent verification each step gets. The
tracker's objective gap is measured against the re-solve's exact optimum at the same pose.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..optim import HoverProblem
from ..planning import ee_path, plan
from ..spec import DEFAULT_SPEC, load_spec
from ..tasks import get_distribution, sample_tasks
from .case_studies import cases_for, first_solution

__all__ = ["random_paths", "run_path_benchmark"]


def random_paths(n: int, seed: int = 0, n_steps: int = 50, distribution="default") -> list[tuple[np.ndarray, float]]:
    """``n`` reach-to-grasp paths: from 2-4 m behind a goal pose drawn from ``distribution`` to the goal."""
    rng = np.random.default_rng([seed, 101])
    paths = []
    for task in sample_tasks(n, seed=seed, distribution=distribution):
        start = task.pose.copy()
        start[:3] += [-rng.uniform(2.0, 4.0), rng.uniform(-1.5, 1.5), rng.uniform(-1.0, 0.5)]
        start[3:] += rng.uniform(-0.3, 0.3, 3)
        paths.append((ee_path(start, task.pose, n=n_steps), task.w))
    return paths


def _compare(problem: HoverProblem, poses: np.ndarray, w: float, start, with_policy: bool) -> dict:
    first = first_solution(problem, poses[0], w=w) if start is None else start
    resolve = plan(problem, poses, method="resolve", start=first, w=w)
    track = plan(problem, poses, method="sensitivity", start=first, w=w)
    seeded = plan(problem, poses, method="sensitivity", start="policy", w=w) if with_policy else None
    tracked = [k for k, s in enumerate(track.steps) if not s.exact_solve]
    gaps = []
    for r, t in zip(resolve.steps, track.steps, strict=True):
        if r.success and t.success and r.objective > 1e-9:
            gaps.append((r.objective - t.objective) / r.objective)
    viol = [s.max_violation for s in track.steps if s.success]  # failed steps say so via success
    return {
        "n_steps": len(poses),
        "w": w,
        "resolve_success": resolve.success,
        "tracker_success": track.success,
        "resolve_step_time_s": [s.time_s for s in resolve.steps[1:]],
        "tracker_step_time_s": [track.steps[k].time_s for k in tracked],
        "resolve_step_time_at_tracked_s": [resolve.steps[k].time_s for k in tracked],
        "tracker_resolves": track.n_exact_solves - 1,
        "resolve_reasons": [note for _, note in track.resolves],
        "max_gap": float(max(gaps)) if gaps else None,
        "median_gap": float(np.median(gaps)) if gaps else None,
        "tracker_max_violation": float(max(viol)) if viol else None,  # over verified steps
        "tracker_failed_steps": sum(not s.success for s in track.steps),
        "resolve_failed_steps": sum(not s.success for s in resolve.steps),
    } | (_seeded_row(seeded) if seeded is not None else {})


def _seeded_row(seeded) -> dict:
    """The policy-seeded tracker: the first solve and every re-solve start from the policy."""
    return {
        "policy_tracker_success": seeded.success,
        "policy_tracker_step_time_s": [s.time_s for s in seeded.steps],
        "policy_tracker_resolves": seeded.n_exact_solves - 1,
        "policy_tracker_failed_steps": sum(not s.success for s in seeded.steps),
    }


def run_path_benchmark(
    n: int = 50,
    seed: int = 0,
    n_steps: int = 50,
    spec: str = DEFAULT_SPEC,
    include_cases: bool = True,
    with_policy: bool = True,
    progress: Callable[[int], None] | None = None,
    compiled: bool = False,
    scene="valve_panel",
    distribution="default",
    policy: str | None = None,
) -> dict:
    """Case-study paths (1, 2; w = 0.9) and ``n`` random paths; per-path rows and a summary.

    ``compiled``: the exact (re-)solves run IPOPT on the compiled NLP. ``scene`` and
    ``distribution`` (names, TOML paths or objects) size the problem and the random paths' goals;
    ``policy`` (a trained policy's stem or card) seeds the policy tracker instead of the spec's
    shipped one, refused (``PolicyLoadError``) when it was trained for another spec.
    ``progress(1)`` is called after each path (the case-study paths included).
    """
    problem = HoverProblem(load_spec(spec) if isinstance(spec, str) else spec, compiled=compiled, scene=scene)
    if policy is not None and with_policy:
        from ..policies import WarmStart

        problem.policy = WarmStart.load(policy, spec=problem.spec)
    rows = []
    if include_cases:
        cases = cases_for(problem.scene, get_distribution(distribution))  # the platform's own case paths
        for number in (1, 2):
            case = cases[number]
            poses = ee_path(case.start_pose, case.goal_pose, n=100)
            rows.append({"path": f"case-{number}"} | _compare(problem, poses, case.w, None, with_policy))
            if progress:
                progress(1)
    for i, (poses, w) in enumerate(random_paths(n, seed=seed, n_steps=n_steps, distribution=distribution)):
        rows.append({"path": f"random-{i}"} | _compare(problem, poses, w, None, with_policy))
        if progress:
            progress(1)
    import os
    import platform

    meta = {
        "n": n,
        "seed": seed,
        "n_steps": n_steps,
        "compiled": bool(compiled),
        "spec": problem.spec.name,
        "scene": problem.scene.name if problem.scene is not None else None,
        "distribution": get_distribution(distribution).name,
        "policy": policy,
        "machine": f"{platform.machine()} {os.cpu_count()} cores",
    }
    return {"paths": rows, "summary": summarize_paths(rows), "meta": meta}


def summarize_paths(rows: list[dict]) -> dict:
    def cat(key):
        return np.concatenate([r[key] for r in rows if r[key]]) if any(r[key] for r in rows) else np.array([])

    t_res, t_trk, t_res_at = (
        cat("resolve_step_time_s"),
        cat("tracker_step_time_s"),
        cat("resolve_step_time_at_tracked_s"),
    )
    gaps = [r["max_gap"] for r in rows if r["max_gap"] is not None]
    viol = [r["tracker_max_violation"] for r in rows if r["tracker_max_violation"] is not None]
    med = float(np.median(t_trk)) if len(t_trk) else None
    seeded = [r for r in rows if "policy_tracker_success" in r]
    extra = {}
    if seeded:
        t_pol = np.concatenate([r["policy_tracker_step_time_s"] for r in seeded])
        extra = {
            "policy_tracker_success_rate": float(np.mean([r["policy_tracker_success"] for r in seeded])),
            "median_policy_tracker_step_s": float(np.median(t_pol)),
            "policy_tracker_resolves_total": int(sum(r["policy_tracker_resolves"] for r in seeded)),
        }
    return extra | {
        "paths": len(rows),
        "resolve_success_rate": float(np.mean([r["resolve_success"] for r in rows])),
        "tracker_success_rate": float(np.mean([r["tracker_success"] for r in rows])),
        "median_resolve_step_s": float(np.median(t_res)) if len(t_res) else None,
        "median_tracker_step_s": med,
        "speedup_at_tracked_steps": float(np.median(t_res_at) / med) if med else None,
        "tracked_step_fraction": float(len(t_trk) / max(1, len(t_res))),
        "tracker_resolves_total": int(sum(r["tracker_resolves"] for r in rows)),
        "max_objective_gap": float(max(gaps)) if gaps else None,
        "paths_within_0p5pct": float(np.mean([g <= 0.005 for g in gaps])) if gaps else None,
        "max_violation": float(max(viol)) if viol else None,
    }
