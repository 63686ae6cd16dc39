"""The ``uvms-gym demo`` job: the spec, a snapshot at the panel, case studies 1 and 4, warm starts.

What a new user runs first (``make demo``): it prints tables and writes the figures and JSON of
the case studies; the command line only parses its arguments and returns :func:`run_demo`'s status
(1 when a check fails). Every spec runs in its platform's shipped scene and task distribution
where they ship (:func:`~uvms_gym.eval.case_studies.platform_of`), with case poses derived from
them for a platform other than the thesis's Girona500 (:func:`~uvms_gym.eval.case_studies.cases_for`).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..scene import get_scene
from ..spec import UVMSSpec
from .case_studies import compare_cases, platform_of, run_case_study

__all__ = ["run_demo", "reach_configuration", "render_png"]


def run_demo(spec: UVMSSpec, out: Path, n_steps: int = 100, warm_tasks: int = 20, render: bool = True) -> int:
    """Print the demo's tables and write its outputs under ``out``; 0 when every check passes, else 1.

    ``n_steps``: poses along the case-study paths; ``warm_tasks``: tasks of the warm-start table;
    ``render``: write the snapshots (needs OpenGL) and plots.
    """
    out.mkdir(parents=True, exist_ok=True)
    scene, distribution = platform_of(spec)
    print(spec.summary())
    print(f"\nscene {scene!r}, task distribution {distribution!r}")
    cases = "case study 1 (re-solve every pose) and case study 4 (KKT-sensitivity tracker)"
    if scene == "valve_panel" and distribution == "default":
        print(f"\nthesis {cases}:")
    else:
        print(f"\n{cases}, the thesis poses scaled to {spec.name}'s panel and clipped to its distribution:")
    results = {}
    for n in (1, 4):  # (the longest stage: say what runs, on stderr, so a silent minute is not a hang)
        print(
            f"  running case study {n} ({n_steps} poses{', plots and snapshots' if render else ''})...", file=sys.stderr
        )
        results[n] = run_case_study(n, out / f"case-{n}", n_steps=n_steps, render=render, spec=spec)
    print(_demo_table(results))
    checks = [c for n in (1, 4) for c in results[n]["summary"]["checks"]] + compare_cases(results)
    for line in checks:
        print(f"  {line}")
    print(f"\nJSON, plots and snapshots in {out}/case-1 and {out}/case-4")
    if render:  # case 1's last step: a verified optimum at the valve, clear of the panel
        final = results[1]["summary"]
        png = out / "uvms_valve_panel.png"
        caption = f"{spec.name} at the valve: case 1's optimum, step {n_steps - 1}"
        render_png(spec, np.array(final["final_eta"]), np.array(final["final_q"]), png, scene=scene, caption=caption)
        print(f"snapshot of the UVMS at the valve panel: {png}")
    print(
        f"\nwarm start: {warm_tasks} tasks of the {distribution!r} distribution, cold IPOPT vs the shipped policy "
        "(certified auto route):"
    )
    print(_warm_start_table(spec, n=warm_tasks, scene=scene, distribution=distribution))
    failed = [c for c in checks if not c.startswith("PASS")]
    if failed:
        print(f"\n{len(failed)} check(s) failed:", *failed, sep="\n  ")
    return 1 if failed else 0


def reach_configuration(spec: UVMSSpec) -> tuple[np.ndarray, np.ndarray]:
    """A showcase configuration: arm in the vehicle's x-z plane, EE x-axis forward, EE at the valve.

    Not an optimum (that is the NLP's job): it only places the UVMS next to the panel.
    """
    from ..models.pinocchio_model import numeric_model

    lo, hi = spec.arm.joint_lower, spec.arm.joint_upper
    q = np.clip(np.zeros(spec.n_joints), lo, hi)
    if spec.n_joints >= 3:
        q[1] = np.clip(1.2854, lo[1], hi[1])
        q[2] = np.clip(np.pi / 2 - q[1], lo[2], hi[2])
    p_V, _ = numeric_model(spec).fk(np.zeros(6), q)
    return np.concatenate([-p_V, np.zeros(3)]), q


def _demo_table(results: dict[int, dict]) -> str:
    s1, s4 = results[1]["summary"], results[4]["summary"]

    def viol(s):
        return "n/a" if s["max_violation"] is None else f"{s['max_violation']:.1e}"

    rows = [
        ("", "case 1: re-solve", "case 4: tracker"),
        ("exact solves", str(s1["exact_solves"]), str(s4["exact_solves"])),
        ("median step time", f"{1e3 * s1['median_step_time_s']:.2f} ms", f"{1e3 * s4['median_step_time_s']:.2f} ms"),
        ("final wrench margin", f"{s1['final_objective']:.4f}", f"{s4['final_objective']:.4f}"),
        ("max constraint violation", viol(s1), viol(s4)),
        ("all steps verified", str(s1["all_success"]), str(s4["all_success"])),
    ]
    width = [max(len(r[i]) for r in rows) for i in range(3)]
    return "\n".join("  " + "  ".join(c.ljust(w) for c, w in zip(r, width, strict=True)) for r in rows)


def _warm_start_table(spec: UVMSSpec, n: int, scene: str = "valve_panel", distribution: str = "default") -> str:
    from ..optim import HoverProblem
    from ..tasks import sample_tasks

    problem = HoverProblem(spec, scene=scene)
    stats: dict[str, list] = {"cold": [], "policy": []}
    for task in sample_tasks(n, seed=12345, distribution=distribution):
        for start in stats:  # interleaved, so machine drift hits both alike (policy: solver "auto")
            sol = problem.solve(task.pose, start=start, w=task.w)
            stats[start].append((sol.success, sol.solve_time_s, sol.iterations, sol.objective))
    lines = ["  start   success  median time  median iterations"]
    for start, rows in stats.items():
        ok, t, it, _ = (np.array(c, float) for c in zip(*rows, strict=True))
        lines.append(f"  {start:<7} {100 * ok.mean():5.0f}%  {1e3 * np.median(t):8.1f} ms  {np.median(it):10.0f}")
    return "\n".join(lines)


def render_png(
    spec: UVMSSpec, eta, q, path: Path, camera: str = "overview", scene: str = "valve_panel", caption: str = ""
) -> None:
    """A captioned snapshot of the UVMS at (``eta``, ``q``) in ``scene``, from a camera following the vehicle."""
    from ..models.mujoco_model import MujocoModel
    from ..models.rendering import Renderer, follow_vehicle, save_snapshot

    sim = MujocoModel(spec, scene=get_scene(scene))
    sim.set_state(eta, q)
    try:
        with Renderer(sim.model, follow_vehicle(spec, 960, 720, camera)) as renderer:
            image = renderer.render(sim.data)
    except Exception as exc:  # OpenGL/OSMesa missing: say so instead of a C traceback
        raise RuntimeError(f"offscreen rendering failed ({exc}); install libosmesa6 and set MUJOCO_GL=osmesa") from None
    save_snapshot(image, caption or f"{spec.name} in scene '{scene}'", path)
