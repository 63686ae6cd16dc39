"""Benchmark plots (matplotlib, PNG): solve-time CDF, success rates, objective vs best."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..fileio import atomic_open

__all__ = ["save_figure", "series_styles", "benchmark_plots", "path_plots", "rl_curve_plot"]

_LINESTYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 3)), (0, (8, 2)))
_MARKERS = ("o", "s", "^", "D", "v", "P", "X")


def series_styles(keys) -> dict[tuple[str, str], tuple[str, object, str]]:
    """(colour, line style, marker) per (start, solver) series: a colour per start and a line style and
    marker per solver, so every series differs from every other (up to 20 starts, 7 solvers)."""
    import matplotlib

    keys = list(dict.fromkeys(keys))
    starts = list(dict.fromkeys(k[0] for k in keys))
    solvers = list(dict.fromkeys(k[1] for k in keys))
    palette = matplotlib.colormaps["tab10" if len(starts) <= 10 else "tab20"].colors
    return {
        (a, b): (
            matplotlib.colors.to_hex(palette[starts.index(a) % len(palette)]),
            _LINESTYLES[solvers.index(b) % len(_LINESTYLES)],
            _MARKERS[solvers.index(b) % len(_MARKERS)],
        )
        for a, b in keys
    }


def save_figure(fig, path: str | Path, dpi: int = 120) -> Path:
    """Lay out, write (atomically: never a truncated image) and close a matplotlib figure; returns its path."""
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, dpi=dpi, format=Path(path).suffix.lstrip(".").lower() or "png")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return Path(path)


def benchmark_plots(out: dict, directory: str | Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    by_series: dict[tuple[str, str], list[dict]] = {}
    for r in out["results"]:
        by_series.setdefault((r["start"], r["solver"]), []).append(r)
    styles = series_styles(by_series)
    groups = {f"{a}/{b}": rs for (a, b), rs in by_series.items()}
    style = {f"{a}/{b}": v for (a, b), v in styles.items()}
    paths = []

    fig, ax = plt.subplots(figsize=(7.2, 4.6))
    for key, rs in groups.items():
        t = np.sort([1e3 * r["solve_time_s"] for r in rs if r["success"]])
        if len(t):
            colour, ls, _ = style[key]
            ax.step(t, np.arange(1, len(t) + 1) / len(rs), where="post", label=key, color=colour, ls=ls)
    ax.set_xscale("log")
    ax.set_xlabel("solve time of successful solves [ms]")
    ax.set_ylabel("fraction of tasks solved")
    ax.set_ylim(0, 1)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2 if len(groups) > 8 else 1, title="start/solver (colour/line)", title_fontsize=7)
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
            colour, _, marker = style[key]
            ax.scatter(b, o, s=10, label=key, alpha=0.7, color=colour, marker=marker)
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
            colour, ls, _ = style[key]
            kw = dict(histtype="step", label=label, color=colour, ls=ls)
            axes[0].hist([r["iterations"] for r in sel], bins=np.arange(0, 101, 2), **kw)
            t = np.array([1e3 * r["solve_time_s"] for r in sel])
            axes[1].hist(t, bins=np.logspace(-1, 3, 60), **kw)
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


def rl_curve_plot(out: dict, directory: str | Path) -> list[Path]:
    """Evaluation success rate against env steps (an RL curves JSON): per-seed lines, mean and min-max band.

    One colour per condition (algo, from scratch or with demos); seeds are the thin lines.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    groups: dict[str, list[dict]] = {}
    for r in out["runs"]:
        start = "from scratch" if r["from_scratch"] else f"with {r.get('demos', '?')} demos"
        label = f"{r['algo'].upper()} {start}" + (f" ({r['variant']})" if r.get("variant") else "")
        groups.setdefault(label, []).append(r)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for (label, runs), colour in zip(groups.items(), plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False):
        for r in runs:
            c = [p for p in r["curve"] if p["success_rate"] is not None]
            ax.plot([p["steps"] for p in c], [100 * p["success_rate"] for p in c], color=colour, lw=0.7, alpha=0.45)
        steps = sorted({p["steps"] for r in runs for p in r["curve"]})
        table = {
            t: [
                100 * p["success_rate"]
                for r in runs
                for p in r["curve"]
                if p["steps"] == t and p["success_rate"] is not None
            ]
            for t in steps
        }
        steps = [t for t in steps if len(table[t]) == len(runs)]  # where every seed has an evaluation
        if steps:
            lo, hi = [min(table[t]) for t in steps], [max(table[t]) for t in steps]
            ax.fill_between(steps, lo, hi, color=colour, alpha=0.15, lw=0)
            ax.plot(steps, [np.mean(table[t]) for t in steps], color=colour, lw=2, label=f"{label} ({len(runs)} seeds)")
    ax.set_xlabel("env steps of RL (0: before RL, after behaviour cloning with demos)")
    ax.set_ylabel("eval success [%]")
    ax.set_ylim(-2, 102)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{out.get('env', 'ValveTurn-v1')}: success rate (mean, min-max over seeds)")
    return [save_figure(fig, directory / "learning_curves.png")]
