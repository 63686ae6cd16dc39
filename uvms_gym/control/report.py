"""README tables and figures of the closed loop, rendered from the JSON of ``intervene``, ``valve-sweep`` and ``push-test``.

``uvms-gym report --json FILE --block NAME`` hands a closed-loop JSON to :func:`render`. FILE is
one command's output, or a bundle that names several (paths relative to the bundle)::

    {"closed_loop": {"intervene": ["intervene_optimal.json", "intervene_nominal.json"],
                     "valve_sweep": ["valve_sweep.json", "valve_sweep_fine.json"],
                     "push_test": ["push_optimal.json", "push_nominal.json"]}}
"""

from __future__ import annotations

from pathlib import Path

from ..errors import UserInputError
from ..fileio import MAX_RESULTS_BYTES, atomic_open, read_json_object

__all__ = ["kind", "render", "sweep_table", "intervene_table", "push_table", "push_plot"]


def kind(out: dict) -> str | None:
    """Which closed-loop JSON this is ("bundle", "intervene", "valve_sweep", "push_test"), or None."""
    if "closed_loop" in out:
        return "bundle"
    if "episodes" in out and isinstance(out.get("episodes"), list) and "summary" in out:
        return "intervene"
    if "rows" in out and out["rows"] and "valve_friction" in out["rows"][0]:
        return "valve_sweep"
    if "measured_margin" in out and "trace" in out:
        return "push_test"
    return None


def _f(v, spec: str = ".2f") -> str:
    return "n/a" if v is None else format(v, spec)


def intervene_table(outs: list[dict]) -> str:
    lines = [
        "| configuration | valve friction | episodes | success | grasped | collisions | median time | "
        "max thrust / limit | max joint torque / limit | predicted margin (level / free) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for out in outs:
        s = out["summary"]
        lines.append(
            f"| {s['configuration']} | {s['valve_friction']:.2f} N m | {s['episodes']} | {100 * s['success_rate']:.0f}% "
            f"| {100 * s['grasp_rate']:.0f}% | {100 * s['collision_rate']:.0f}% | {_f(s['median_time_s'], '.1f')} s "
            f"| {s['max_thrust_fraction']:.3f} | {s['max_joint_torque_fraction']:.3f} "
            f"| {s['predicted_margin']:.2f} / {s['predicted_margin_free']:.2f} N m |"
        )
    return "\n".join(lines)


def sweep_table(out: dict) -> str:
    configs = list(dict.fromkeys(r["configuration"] for r in out["rows"]))
    frictions = list(dict.fromkeys(r["valve_friction"] for r in out["rows"]))
    cell = {(r["configuration"], r["valve_friction"]): r for r in out["rows"]}
    head = "| valve friction (N m) | " + " | ".join(f"{c} success" for c in configs) + " |"
    lines = [head, "|---:|" + "---:|" * len(configs)]
    for f in frictions:
        vals = [cell.get((c, f)) for c in configs]
        lines.append(
            f"| {f:.2f} | " + " | ".join("" if v is None else f"{100 * v['success_rate']:.0f}%" for v in vals) + " |"
        )
    lines += [
        "",
        "| configuration | predicted margin: level / free attitude | measured margin (largest friction turned in "
        ">= 50%) | measured / predicted: level / free | min success at <= 0.8 x predicted: level / free |",
        "|---|---:|---:|---:|---:|",
    ]

    def low(c, margin):
        vals = [
            r["success_rate"] for r in out["rows"] if r["configuration"] == c and r["valve_friction"] <= 0.8 * margin
        ]
        return "n/a" if not vals or margin <= 0 else f"{100 * min(vals):.0f}%"

    for c in configs:
        s = out["summary"][c]
        lines.append(
            f"| {c} | {s['predicted_margin']:.2f} / {s['predicted_margin_free']:.2f} N m | {s['measured_margin']:.2f} N m "
            f"| {_f(s['measured_over_predicted'])} / {_f(s['measured_over_predicted_free'])} "
            f"| {low(c, s['predicted_margin'])} / {low(c, s['predicted_margin_free'])} |"
        )
    episodes = out["rows"][0]["episodes"] if out["rows"] else 0
    return "\n".join(lines) + f"\n\n({episodes} episodes per cell, seeds {out['meta'].get('seed', 0)} onwards.)"


def push_table(outs: list[dict]) -> str:
    lines = [
        "| configuration | prediction (attitude) | predicted (N m) | held (N m) | held / predicted | "
        "first saturation (N m) | left the tolerance by |",
        "|---|---|---:|---:|---:|---:|---|",
    ]
    for o in outs:
        lt = o.get("left_tolerance") or {}
        tol = o["tolerance"]
        why = (
            "n/a"
            if not lt
            else ("angle" if lt["angle_error"] > tol["angle_rad"] else "position")
            + f" ({lt['angle_error']:.3f} rad, {1000 * lt['position_error']:.1f} mm)"
        )
        lines.append(
            f"| {o['configuration']} | {o['prediction_used']} | {o['predicted']:.2f} | {o['measured_margin']:.2f} "
            f"| {_f(o['measured_over_predicted'], '.3f')} | {_f(o['first_saturation_moment'])} | {why} |"
        )
    return "\n".join(lines)


def push_plot(outs: list[dict], path: Path) -> None:
    """EE angle error and thrust use against the applied moment; tolerance and predictions marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.6, 3.8))
    styles = {"optimal": ("tab:blue", "-"), "nominal": ("tab:orange", "--")}
    for o in outs:
        cols = o["trace_columns"]
        tr = [dict(zip(cols, row, strict=True)) for row in o["trace"]]
        col, ls = styles.get(o["configuration"], (None, ":"))
        m = [r["moment_Nm"] for r in tr]
        ax.plot(m, [r["ee_angle_error_rad"] for r in tr], color=col, ls=ls, label=o["configuration"])
        bx.plot(m, [r["thrust_fraction"] for r in tr], color=col, ls=ls, label=o["configuration"])
        for axis in (ax, bx):
            axis.axvline(o["predicted"], color=col, ls=ls, lw=0.8, alpha=0.6)
    ax.axhline(outs[0]["tolerance"]["angle_rad"], color="k", lw=0.8, ls=":", label="tolerance")
    ax.set_xlabel("applied moment about the valve axis (N m)")
    ax.set_ylabel("EE angle error (rad)")
    ax.set_ylim(0, 3 * outs[0]["tolerance"]["angle_rad"])
    ax.set_title("push test (vertical lines: the LP's prediction)", fontsize=8)
    ax.legend()
    bx.set_xlabel("applied moment about the valve axis (N m)")
    bx.set_ylabel("thrust / limit")
    bx.set_ylim(0, 1.05)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, dpi=120, format="png")
    plt.close(fig)


def _load_one(path: Path) -> dict:
    """One closed-loop JSON a bundle names, or a UserInputError naming the file."""
    return read_json_object(path, MAX_RESULTS_BYTES, "closed-loop JSON")


def _load(base: Path, name: str, entry) -> list[dict]:
    names = entry if isinstance(entry, list) else [entry]
    if not names or not all(isinstance(n, str) for n in names):
        raise UserInputError(f"closed_loop.{name}: expected a file name or a list of them, got {entry!r}")
    return [_load_one(base / n) for n in names]


def render(out: dict, json_path: str | Path, readme_dir: Path, plots_dir: str | None) -> list[str] | None:
    """The Markdown lines of the README block for a closed-loop JSON (None: not one of ours)."""
    k = kind(out)
    if k is None:
        return None
    base = Path(json_path).parent
    parts = out["closed_loop"] if k == "bundle" else {k: None}
    if not isinstance(parts, dict):
        raise UserInputError(f"{json_path}: closed_loop: expected an object of command names to files")
    data = {name: (_load(base, name, entry) if k == "bundle" else [out]) for name, entry in parts.items()}
    lines = [f"Made from `{json_path}` (closed loop: `uvms-gym intervene`, `valve-sweep`, `push-test`).", ""]
    for name in ("intervene", "valve_sweep", "push_test"):
        if name not in data:
            continue
        outs = data[name]
        cmds = sorted({o.get("meta", {}).get("command") or "" for o in outs} - {""})
        if name == "intervene":
            lines += [intervene_table(outs), ""]
        elif name == "valve_sweep":  # the first is the main sweep; any others (e.g. finer levels) follow
            for o in outs:
                lines += [sweep_table(o), ""]
        else:
            lines += [push_table(outs), ""]
        lines += [f"`{c}`" + "  " for c in cmds] + [""]
        if plots_dir:
            target = readme_dir / plots_dir
            if name == "valve_sweep":
                from .experiments import sweep_plot

                sweep_plot(outs[0], target / "valve_sweep.png", tuple(outs[1:]))
                lines += [f"![Valve sweep]({plots_dir.rstrip('/')}/valve_sweep.png)", ""]
            elif name == "push_test":
                push_plot(outs, target / "push_test.png")
                lines += [f"![Push test]({plots_dir.rstrip('/')}/push_test.png)", ""]
    return lines
