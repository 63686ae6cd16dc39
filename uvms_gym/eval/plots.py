"""Benchmark plots (matplotlib, PNG): solve-time CDF, success rates, objective vs best."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["save_figure", "benchmark_plots", "path_plots"]


def save_figure(fig, path: str | Path, dpi: int = 120) -> Path:
    """Lay out, write and close a matplotlib figure; returns its path."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return Path(path)


def benchmark_plots(out: dict, directory: str | Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    groups: dict[str, list[dict]] = {}
    for r in out["results"]:
        groups.setdefault(f"{r['start']}/{r['solver']}", []).append(r)
    paths = []

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for key, rs in groups.items():
        t = np.sort([1e3 * r["solve_time_s"] for r in rs if r["success"]])
        if len(t):
            ax.step(t, np.arange(1, len(t) + 1) / len(rs), where="post", label=key)
    ax.set_xscale("log")
    ax.set_xlabel("solve time of successful solves [ms]")
    ax.set_ylabel("fraction of tasks solved")
    ax.set_ylim(0, 1)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Solve-time CDF (verified successes)")
    paths.append(save_figure(fig, directory / "solve_time_cdf.png"))

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    keys = list(groups)
    rates = [100 * np.mean([r["success"] for r in groups[k]]) for k in keys]
    ax.bar(range(len(keys)), rates, color="tab:blue")
    ax.set_xticks(range(len(keys)), keys, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("verified success [%]")
    ax.set_ylim(0, 100)
    for i, v in enumerate(rates):
        ax.text(i, v + 1, f"{v:.0f}%", ha="center", fontsize=8)
    ax.set_title("Success rate per start / solver")
    paths.append(save_figure(fig, directory / "success_rate.png"))

    best: dict[int, float] = {}
    for r in out["results"]:
        if r["success"]:
            best[r["task"]] = max(best.get(r["task"], -np.inf), r["objective"])
    fig, ax = plt.subplots(figsize=(5, 5))
    for key, rs in groups.items():
        pts = [(best[r["task"]], r["objective"]) for r in rs if r["success"]]
        if pts:
            b, o = np.array(pts).T
            ax.scatter(b, o, s=8, label=key, alpha=0.7)
    lim = max(best.values(), default=1.0) * 1.05
    ax.plot([0, lim], [0, lim], "k--", lw=0.8)
    ax.set_xlabel("best verified objective of the task")
    ax.set_ylabel("objective reached")
    ax.legend(fontsize=8)
    ax.set_title("Objective vs best found")
    paths.append(save_figure(fig, directory / "objective_scatter.png"))

    # iterations and time histograms (the auto rows split by the path that produced them)
    fig, axes = plt.subplots(1, 2, figsize=(9.6, 3.8))
    for key, rs in groups.items():
        split = {f"{key} [{r}]" for r in {x.get("route") or "" for x in rs} - {""}}
        for label in sorted(split) or [key]:
            sel = [r for r in rs if not split or f"{key} [{r.get('route')}]" == label]
            sel = [r for r in sel if not r.get("proven_infeasible")]
            if not sel:
                continue
            axes[0].hist([r["iterations"] for r in sel], bins=np.arange(0, 101, 2), histtype="step", label=label)
            t = np.array([1e3 * r["solve_time_s"] for r in sel])
            axes[1].hist(t, bins=np.logspace(-1, 3, 60), histtype="step", label=label)
    axes[0].set_xlabel("iterations")
    axes[1].set_xlabel("solve time [ms]")
    axes[1].set_xscale("log")
    for ax in axes:
        ax.set_ylabel("tasks")
        ax.grid(True, alpha=0.3)
    axes[1].legend(fontsize=7)
    fig.suptitle("Iterations and solve time (tasks not proven infeasible)")
    paths.append(save_figure(fig, directory / "iterations_time_histogram.png"))
    return paths


def path_plots(out: dict, directory: str | Path) -> list[Path]:
    """Per-step time along paths: warm re-solve, tracker (tracked steps), policy-seeded tracker."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    series = {
        "warm re-solve": "resolve_step_time_s",
        "tracker (tracked steps)": "tracker_step_time_s",
        "policy-seeded tracker (all steps)": "policy_tracker_step_time_s",
    }
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for label, key in series.items():
        t = [v for r in out["paths"] for v in r.get(key, [])]
        if t:
            t = np.sort(1e3 * np.asarray(t))
            ax.step(t, np.arange(1, len(t) + 1) / len(t), where="post", label=f"{label} (n = {len(t)})")
    ax.set_xscale("log")
    ax.set_xlabel("time per path step [ms]")
    ax.set_ylabel("fraction of steps")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Per-step time along reach-to-grasp paths")
    return [save_figure(fig, directory / "path_step_times.png")]
