"""The ``uvms-gym demo`` job: the spec, a snapshot at the panel, case studies 1 and 4, warm starts.

What a new user runs first (``make demo``): it prints tables and writes the figures and JSON of
the case studies; the command line only parses its arguments.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..spec import UVMSSpec
from .case_studies import compare_cases, run_case_study

__all__ = ["run_demo", "reach_configuration", "render_png"]


def run_demo(spec: UVMSSpec, out: Path) -> None:
    """Print the demo's tables and write its outputs under ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    print(spec.summary())
    eta, q = reach_configuration(spec)
    png = out / "uvms_valve_panel.png"
    render_png(spec, eta, q, png)
    print(f"\nsnapshot of the UVMS at the valve panel: {png}")

    print("\nthesis case study 1 (re-solve every pose) and case study 4 (KKT-sensitivity tracker):")
    results = {n: run_case_study(n, out / f"case-{n}", spec=spec) for n in (1, 4)}
    print(_demo_table(results))
    for line in compare_cases(results):
        print(f"  {line}")
    print(f"\nJSON, plots and snapshots in {out}/case-1 and {out}/case-4")
    print(
        "\nwarm start: 20 tasks of the default distribution, cold IPOPT vs the shipped policy (certified auto route):"
    )
    print(_warm_start_table(spec, n=20))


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


def _warm_start_table(spec: UVMSSpec, n: int) -> str:
    from ..optim import HoverProblem
    from ..tasks import sample_tasks

    problem = HoverProblem(spec)
    stats: dict[str, list] = {"cold": [], "policy": []}
    for task in sample_tasks(n, seed=12345):
        for start in stats:  # interleaved, so machine drift hits both alike (policy: solver "auto")
            sol = problem.solve(task.pose, start=start, w=task.w)
            stats[start].append((sol.success, sol.solve_time_s, sol.iterations, sol.objective))
    lines = ["  start   success  median time  median iterations"]
    for start, rows in stats.items():
        ok, t, it, _ = (np.array(c, float) for c in zip(*rows, strict=True))
        lines.append(f"  {start:<7} {100 * ok.mean():5.0f}%  {1e3 * np.median(t):8.1f} ms  {np.median(it):10.0f}")
    return "\n".join(lines)


def render_png(spec: UVMSSpec, eta, q, path: Path, camera: str = "overview") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..models.mujoco_model import MujocoModel

    sim = MujocoModel(spec, scene="valve_panel")
    sim.set_state(eta, q)
    try:
        image = sim.render(width=960, height=720, camera=camera)
    except Exception as exc:  # OpenGL/OSMesa missing: say so instead of a C traceback
        raise RuntimeError(f"offscreen rendering failed ({exc}); install libosmesa6 and set MUJOCO_GL=osmesa") from None
    plt.imsave(path, image)
