"""The ValveTurn-v1 RL baselines: runs per seed and condition, their learning curves, model selection, shipping.

:func:`baselines` trains from-scratch and with-demonstrations runs (in parallel processes), writes
the curves JSON and selects the best model (:func:`select_best`); :func:`ship_agent` evaluates it
on held-out seeds and exports it pickle-free; :func:`merge_curves` joins two curves files.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..errors import UserInputError
from ..fileio import MAX_CONFIG_BYTES, MAX_RESULTS_BYTES, atomic_write, read_json_object, read_text
from ..policies.agent import export_agent
from ..policies.sb3 import load_sb3_agent
from .rl import cpu_seconds, evaluate_model, make_env, train

__all__ = ["baselines", "merge_curves", "select_best", "ship_agent", "parse_condition", "VALIDATION_SEEDS_FROM"]


def _baseline_run(args: tuple) -> dict:
    """One baseline run in a worker process (one torch thread: ``jobs`` runs share the CPU's cores)."""
    import torch

    torch.set_num_threads(1)
    env_id, algo, steps, seed, run_dir, n_demos, eval_freq, eval_episodes, *hp = args
    s = train(
        env_id,
        algo,
        steps,
        seed,
        run_dir,
        demos=n_demos,
        hyperparams=hp[0] if hp else None,
        eval_freq=eval_freq,
        eval_episodes=eval_episodes,
        progress_bar=False,
    )
    return s


def _machine() -> dict:
    import os
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        for line in read_text("/proc/cpuinfo", MAX_CONFIG_BYTES, "cpuinfo", OSError).splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "system": platform.system()}


def baselines(
    out: str | Path,
    algo: str = "ppo",
    steps: int = 20_000,
    seeds: tuple[int, ...] = (0, 1, 2),
    demos: int = 20,
    eval_freq: int = 5000,
    eval_episodes: int = 10,
    heldout_episodes: int = 100,
    curves_json: str | Path | None = None,
    ship: str | Path | None = None,
    jobs: int = 1,
    command: str | None = None,
    conditions: list[tuple] | None = None,
) -> dict:
    """From-scratch and with-demos runs of ``algo`` per seed; the curves JSON; the best agent exported.

    ``conditions``: (demos, hyperparameter YAML or None for the default[, env steps instead of
    ``steps``]) per run of each seed; default ``[(0, None), (demos, None)]``. ``jobs`` runs go in
    parallel (processes, one torch thread each). The best agent (:func:`select_best`: highest
    curve success, ties by 100 validation seeds; its ``bc_model.zip`` when the best evaluation came
    before any RL step, else the EvalCallback's ``best_model.zip``) is evaluated on
    ``heldout_episodes`` seeds from 100_000 (disjoint from training, demo, eval and validation
    seeds) and, with ``ship`` (a path stem, e.g. ``uvms_gym/data/policies/valveturn_v1``),
    exported pickle-free with those numbers on its card.
    """
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    out = Path(out)
    env_id = "uvms_gym/ValveTurn-v1"
    t0 = time.perf_counter()
    conditions = [
        (c[0], c[1], c[2] if len(c) > 2 and c[2] else steps) for c in conditions or [(0, None), (demos, None)]
    ]
    tasks = [
        (
            env_id,
            algo,
            n_steps,
            seed,
            str(out / (f"{algo}_s{seed}_d{n_demos}" + (f"_{Path(hp).stem}" if hp else ""))),
            n_demos,
            eval_freq,
            eval_episodes,
            hp,
        )
        for seed in seeds
        for n_demos, hp, n_steps in conditions
    ]
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
            summaries = list(pool.map(_baseline_run, tasks))
    else:
        summaries = [_baseline_run(t) for t in tasks]
    runs, candidates = [], []
    for task, s in zip(tasks, summaries, strict=True):
        runs.append(
            {
                "algo": algo,
                "seed": s["seed"],
                "from_scratch": s["demos"] == 0,
                "demos": s["demos"],
                "steps": s["steps"],
                "hyperparams_file": Path(task[8]).name if task[8] else f"valveturn_{algo}.yml",
                "variant": Path(task[8]).stem if task[8] else None,
                "hyperparams": s["hyperparams"],
                "curve": s["curve"],
                "eval_freq": eval_freq,
                "eval_episodes": eval_episodes,
                "wall_time_s": s["wall_time_s"],
                "cpu_time_s": s["cpu_time_s"],
            }
        )
        candidates.append((s, Path(task[4])))
    result = {
        "env": env_id,
        "algo": algo,
        "steps_per_run": steps,
        "eval": {"freq_env_steps": eval_freq, "episodes": eval_episodes, "seeds_from": "10_000 + seed"},
        "demos": demos,
        "conditions": [[n, Path(hp).name if hp else None, n_steps] for n, hp, n_steps in conditions],
        "meta": {
            "command": command or f"baselines(algo={algo!r}, steps={steps}, seeds={tuple(seeds)}, demos={demos})",
            "machine": _machine(),
            "jobs": jobs,
            "wall_time_s": None,
        },
        "runs": runs,
    }
    if candidates:
        s, model_file, selection = select_best(candidates, algo)
        result["selection"] = selection
        result["best"] = ship_agent(model_file, algo, s, heldout_episodes, ship)
    result["meta"]["wall_time_s"] = round(time.perf_counter() - t0, 1)
    if curves_json:
        Path(curves_json).parent.mkdir(parents=True, exist_ok=True)
        atomic_write(curves_json, json.dumps(result, indent=1))
    return result


def _read_curves(path: str | Path) -> dict:
    """A curves JSON written by :func:`baselines`, checked for the fields a merge reads."""
    doc = read_json_object(path, MAX_RESULTS_BYTES, "curves JSON")
    shape = {"runs": list, "conditions": list, "eval": dict, "meta": dict}
    for key, kind in shape.items():
        if not isinstance(doc, dict) or not isinstance(doc.get(key), kind):
            raise UserInputError(
                f"curves JSON '{path}': {key}: missing or not a {kind.__name__} (not a baselines file)"
            )
    for key in ("freq_env_steps", "episodes", "seeds_from"):
        if key not in doc["eval"]:
            raise UserInputError(f"curves JSON '{path}': eval.{key}: missing")
    for key in ("command", "wall_time_s"):
        if key not in doc["meta"]:
            raise UserInputError(f"curves JSON '{path}': meta.{key}: missing")
    if not all(isinstance(r, dict) for r in doc["runs"]):
        raise UserInputError(f"curves JSON '{path}': runs: expected objects")
    return doc


def merge_curves(first: str | Path, second: str | Path, out: str | Path) -> dict:
    """One curves JSON from two :func:`baselines` runs made with different settings (e.g. 1M-step
    runs from scratch and short runs with demonstrations): the runs of both, each with its own
    eval settings; ``second``'s selection and shipped agent; ``first``'s best under
    ``"best_of_first"``; both commands in ``meta.made_by``."""
    a, b = (_read_curves(p) for p in (first, second))
    for doc in (a, b):
        for r in doc["runs"]:
            r.setdefault("eval_freq", doc["eval"]["freq_env_steps"])
            r.setdefault("eval_episodes", doc["eval"]["episodes"])
    merged = dict(b)
    merged["runs"] = a["runs"] + b["runs"]
    merged["conditions"] = a["conditions"] + b["conditions"]
    merged["eval"] = {
        "freq_env_steps": "per run (eval_freq)",
        "episodes": "per run",
        "seeds_from": b["eval"]["seeds_from"],
    }
    if "best" in a:
        merged["best_of_first"] = a["best"]
    made_by = [f"{d['meta']['command']}  # {d['meta']['wall_time_s']} s" for d in (a, b)]
    wall = sum(d["meta"]["wall_time_s"] or 0.0 for d in (a, b))
    merged["meta"] = {**b["meta"], "command": "make rl-baselines", "made_by": made_by, "wall_time_s": round(wall, 1)}
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write(out, json.dumps(merged, indent=1))
    return merged


VALIDATION_SEEDS_FROM = 50_000  # model selection; the held-out report uses seeds from 100_000


def _best_model_file(s: dict, run_dir: Path) -> Path:
    bc_only = s["best"]["steps"] == 0 and s["demos"]  # the best evaluation came before any RL step
    model_file = run_dir / ("bc_model.zip" if bc_only else "best_model.zip")
    return model_file if model_file.is_file() else run_dir / "model.zip"


def select_best(
    candidates: list[tuple[dict, Path]], algo: str, validation_episodes: int = 100
) -> tuple[dict, Path, dict]:
    """The run (summary, run dir) whose best model to ship: highest eval-curve success; ties by validation.

    The curve's evaluations are ``eval_episodes`` (10) episodes, so several runs tie at the top;
    each tied run's model then plays ``validation_episodes`` seeds from ``VALIDATION_SEEDS_FROM``
    (disjoint from training, demo, eval and held-out seeds) and the highest success, then return,
    wins. Returns (summary, model file, a record of the selection).
    """
    top = max(s["best"]["success_rate"] or 0.0 for s, _ in candidates)
    tied = [(s, d) for s, d in candidates if (s["best"]["success_rate"] or 0.0) == top]
    record = {"rule": "eval-curve success, ties by validation", "curve_success": top, "tied": []}
    if len(tied) == 1:
        s, d = tied[0]
        record["tied"].append({"run": d.name, "model": _best_model_file(s, d).name})
        return s, _best_model_file(s, d), record
    scored = []
    for s, d in tied:
        f = _best_model_file(s, d)
        model = _load_run_model(f, s, algo)
        v = evaluate_model(model, s["env"], validation_episodes, VALIDATION_SEEDS_FROM, s.get("env_kwargs", {}))
        record["tied"].append(
            {
                "run": d.name,
                "model": f.name,
                "validation_success": v["success_rate"],
                "validation_return": v["mean_return"],
            }
        )
        scored.append(((v["success_rate"], v["mean_return"]), s, f))
    record.update(validation_episodes=validation_episodes, validation_seeds_from=VALIDATION_SEEDS_FROM)
    _, s, f = max(scored, key=lambda x: x[0])
    return s, f, record


def _load_run_model(model_file: Path, summary: dict, algo: str):
    """A run's SB3 model rebuilt pickle-free (:func:`load_sb3_agent`) for the env its summary names."""
    env = make_env(summary["env"], **summary.get("env_kwargs", {}))
    try:
        return load_sb3_agent(model_file, env, algo)
    finally:
        env.close()


def ship_agent(
    model_file: str | Path, algo: str, summary: dict, heldout_episodes: int = 100, ship: str | Path | None = None
) -> dict:
    """Evaluate an SB3 model on ``heldout_episodes`` seeds from 100_000; with ``ship``, export it with that card."""
    env_id = summary["env"]
    model_file = Path(model_file)
    model = _load_run_model(model_file, summary, algo)
    c0 = cpu_seconds()
    held = evaluate_model(model, env_id, heldout_episodes, 100_000, summary.get("env_kwargs", {}))
    rl_steps = summary["steps"]
    if model_file.name == "bc_model.zip":
        rl_steps = 0
    elif model_file.name == "best_model.zip" and len(summary["curve"]) > 1:  # EvalCallback: the first best return
        rl_steps = max(summary["curve"][1:], key=lambda c: c["mean_return"])["steps"]
    out = {
        "run": model_file.parent.name,
        "model": model_file.name,
        "rl_steps": rl_steps,
        "heldout_seeds_from": 100_000,
        "heldout_episodes": heldout_episodes,
        "heldout_success_rate": held["success_rate"],
        "heldout_mean_return": held["mean_return"],
        "heldout_failures": [e["seed"] for e in held["episodes"] if not e["success"]],
    }
    if ship:
        training = {
            "algo": algo,
            "model": model_file.name,
            "rl_steps": rl_steps,
            "run_steps": summary["steps"],
            "seeds": {
                "train": summary["seed"],
                "demos_from": 20_000 + summary["seed"],
                "eval_from": 10_000 + summary["seed"],
            },
            "demos": summary["demos"],
            "bc": summary["hyperparams"].get("bc", {}) if summary["demos"] else None,
            "hyperparams": {k: v for k, v in summary["hyperparams"].items() if k != "bc"},
            "wall_time_s": summary["wall_time_s"],
            "cpu_time_s": summary["cpu_time_s"],
        }
        metrics = {
            "heldout_episodes": heldout_episodes,
            "heldout_seeds_from": 100_000,
            "success_rate": held["success_rate"],
            "mean_return": held["mean_return"],
            "eval_cpu_time_s": round(cpu_seconds() - c0, 2),
            "failed_seeds": out["heldout_failures"],
        }
        export_agent(model, algo, ship, {"env": env_id, "env_kwargs": {}, "training": training, "metrics": metrics})
        out["shipped"] = str(Path(ship).with_suffix(".json"))
    return out


def parse_condition(text: str) -> tuple[int, str | None, int | None]:
    """A ``--condition`` value ``DEMOS[:YAML[:STEPS]]`` as (demos, hyperparameter YAML or None, env steps or None)."""
    parts = text.split(":")
    if not 1 <= len(parts) <= 3 or not parts[0].isdigit() or (len(parts) == 3 and not parts[2].isdigit()):
        raise UserInputError(f"--condition: expected DEMOS[:YAML[:STEPS]], got {text!r}")
    return int(parts[0]), (parts[1] or None) if len(parts) > 1 else None, int(parts[2]) if len(parts) == 3 else None
