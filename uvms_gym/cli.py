"""The ``uvms-gym`` command line: one entry point, subcommands, ``--json`` for scripts.

This is the package's only argument parser. Each handler imports what it runs when it runs, so
``uvms-gym --help`` and ``uvms-gym CMD --help`` load no solver, simulator or learning library.
Bad input (a :class:`~uvms_gym.errors.UserInputError`) and a path that cannot be read or written
(an ``OSError``) are one ``uvms-gym: error:`` line and exit status 2; anything else is a bug and
keeps its traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import json
import math
import os
import signal
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

from .errors import UserInputError
from .fileio import MAX_RESULTS_BYTES, atomic_write, read_json_object
from .spec import DEFAULT_SPEC, load_spec

__all__ = ["CLIError", "build_parser", "main"]


class CLIError(UserInputError):
    """A user error found by the command line: printed as one line, exit status 2."""


# Bytes the output probe writes (and removes) before any work: a full disk or a quota shows up now,
# not as an ENOSPC without the path after the work.
PROBE_BYTES = 64 * 1024

# The choices of the flags, written here so that building the parser imports no solver; the
# libraries' own tuples (statics.NORMS, statics.ACTUATORS, optim.SOLVERS, optim.starts.start_names(),
# the RL algorithms of train.rl) are the reference, and tests/test_cli.py checks these agree with them.
NORMS = ("l1", "l2", "linf")
ACTUATORS = ("allocation", "box")
SOLVERS = ("ipopt", "sqp", "slsqp", "auto")
STARTS = ("cold", "policy", "nearest")
BENCHMARK_STARTS = ("cold", "policy", "nearest", "multistart", "fallback")  # eval.benchmark.STARTS
RL_ALGOS = ("ppo", "sac", "td3")

DESCRIPTION = (
    "Optimal hovering configurations, planners, Gymnasium envs and RL for underwater vehicle-manipulator "
    "systems. One entry point with subcommands; --json for scripts."
)
EPILOG = "Run 'uvms-gym COMMAND --help' for a command's flags. Long commands show a progress bar (--quiet: none)."


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every flag's default in its help, except where there is none to show (None, a switch's False)
    or the help already says it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if action.default in (None, False, argparse.SUPPRESS) or "default" in text:
            return text
        return super()._get_help_string(action) or text


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)


def _int_at_least(low: int, what: str) -> Callable[[str], int]:
    """An argparse ``type``: an integer >= ``low`` (argparse names the flag in its error)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
        return value

    parse.__name__ = what  # (argparse's fallback message names the type)
    return parse


_positive = _int_at_least(1, "a positive integer")
_non_negative = _int_at_least(0, "a non-negative integer")


@contextlib.contextmanager
def _writing(path: str) -> Iterator[None]:
    """A failed write (a full disk, a quota) as a one-line error naming the path (OSError's does not)."""
    try:
        yield
    except OSError as exc:
        raise CLIError(f"cannot write {path}: {exc.strerror or exc}") from None


def _write_json(path: str, out) -> None:
    """Write a result JSON atomically (uvms_gym.fileio.atomic_write): never a truncated or empty file;
    a failed write leaves the old file and names the path."""
    with _writing(path):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, json.dumps(out, indent=1) + "\n")


def _command_line(args) -> str:
    """The invocation as a user would type it (the arguments ``main`` parsed), recorded in the results."""
    return "uvms-gym " + " ".join(args.argv)


# ---------------------------------------------------------------- the platform and the hovering problem
def _cmd_spec(args) -> int:
    spec = load_spec(args.spec)
    if args.json:
        print(json.dumps(spec.to_dict()))
    else:
        print(spec.summary())
    return 0


def _cmd_build(args) -> int:
    """Compile the optional native pieces now instead of at first use. Every cached library is
    checked first; a damaged one that this builds is rebuilt, any other is removed (it is rebuilt
    when next needed), and each is reported."""
    from . import codegen
    from .optim import HoverProblem, fastverify
    from .planning import kkt_functions

    print(
        f"compiling the C++ verification kernel and the NLP and tracker C functions of {args.spec} "
        "(about a minute; once: they are cached)...",
        flush=True,
    )
    damaged = codegen.damaged_libraries()
    t0 = time.perf_counter()
    status = 0
    try:
        path = fastverify.build()  # rebuilds a damaged kernel; returns a checked one
        if not fastverify.available():
            raise RuntimeError(f"{path.name} was built but does not load")
        print(f"C++ verification: {path} ({time.perf_counter() - t0:.0f} s)")
    except RuntimeError as exc:  # optional: the Python checks stand in
        print(f"C++ verification not built: {exc}", file=sys.stderr)
        status = 1
    t1 = time.perf_counter()
    problem = HoverProblem(load_spec(args.spec), compiled=True)
    nlp = problem.nlp_source()
    kkt = kkt_functions(problem)
    if isinstance(nlp, str) and kkt.chord is not None:
        native = "compiled C"
    else:
        native = "CasADi's virtual machine (no C compiler, or it failed: see the warnings)"
    print(f"NLP and tracker functions of {problem.spec.name}: {native} ({time.perf_counter() - t1:.0f} s)")
    for lib, why in damaged:
        if codegen.check_library(lib) is None:
            print(f"repaired {lib}: {why}; rebuilt")
        else:
            codegen.discard_library(lib)
            print(f"removed {lib}: {why}; rebuilt when next needed")
    return status


def _cmd_case_study(args) -> int:
    from .eval.case_studies import CASES, case_summary_text, run_case_study

    if args.n not in CASES:
        raise CLIError(f"case: expected one of {sorted(CASES)}, got {args.n}")
    result = run_case_study(args.n, args.out, n_steps=args.steps, render=not args.no_render, spec=load_spec(args.spec))
    if args.json:
        print(json.dumps(result["summary"]))
    else:
        print(case_summary_text(result))
        print(f"outputs in {args.out}")
    return 0 if result["summary"]["all_success"] else 1


def _cmd_demo(args) -> int:
    from .eval.demo import run_demo

    try:
        status = run_demo(load_spec(args.spec), Path(args.out))
    except RuntimeError as exc:  # offscreen rendering unavailable: one line, not a C traceback
        raise CLIError(str(exc)) from None
    return status  # 1 when a check failed


def _print_solution(sol, setup_s: float) -> None:
    import numpy as np

    print(f"status: {sol.status} ({sol.message})")
    print(f"  wrench norm {sol.objective:.4f}: lam_f = {sol.lam[0]:.3f} N, lam_mu = {sol.lam[1]:.3f} N m")
    print(f"  eta = {np.round(sol.eta, 4).tolist()}")
    print(f"  q   = {np.round(sol.q, 4).tolist()}")
    if sol.thrust is not None:
        print(f"  thrust = {np.round(sol.thrust, 3).tolist()} N")
    print(f"  joint torque = {np.round(sol.joint_torque, 3).tolist()} N m")
    how = "proven infeasible before any solve" if sol.proven_infeasible else f"{sol.iterations} iterations"
    solver = f"{sol.solver} (route {sol.route})" if sol.route else sol.solver
    print(f"  {solver}: {how}, solve {sol.solve_time_s * 1e3:.1f} ms, max violation {sol.max_violation:.2e}")
    print(f"  set-up {setup_s * 1e3:.0f} ms (building the problem, loading the start, building the solver once)")


def _library_count() -> int:
    """How many compiled libraries the C cache holds (0 when it is missing)."""
    from . import codegen

    with contextlib.suppress(OSError):
        return sum(1 for f in codegen.library_dir().iterdir() if f.suffix == ".so")
    return 0


@contextlib.contextmanager
def _compile_notices() -> Iterator[None]:
    """Compile notices of uvms_gym.codegen (its INFO records) to stderr while a command runs."""
    import logging

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("uvms-gym: %(message)s"))
    handler.addFilter(lambda record: record.levelno == logging.INFO)
    log = logging.getLogger("uvms_gym.codegen")
    level = log.level
    log.addHandler(handler)
    if log.getEffectiveLevel() > logging.INFO:
        log.setLevel(logging.INFO)
    try:
        yield
    finally:
        log.removeHandler(handler)
        log.setLevel(level)


def _cmd_solve(args) -> int:
    """One solve, its set-up timed apart: the problem is built, the named start loaded and the
    pre-check made, then the pose is solved twice; the first solve builds (or compiles, or loads)
    the solver's functions, the second is the solve a built problem costs, and is reported."""
    from . import codegen
    from .optim import HoverProblem

    t0 = time.perf_counter()
    spec = load_spec(args.spec)
    if codegen.compiler() is not None and _library_count() == 0:
        print(
            f"uvms-gym: the C cache ({codegen.cache_dir()}) is empty: compiling the solver's functions "
            "first (up to a minute, once)",
            file=sys.stderr,
            flush=True,
        )
    problem = HoverProblem(
        spec,
        w=args.w,
        norm=args.norm,
        actuators=args.actuators,
        fix_roll_pitch=not args.free_attitude,
        scene=_scene(args),
    )
    _use_policy(problem, args.policy, [args.start])
    if args.start != "cold":
        problem.provider(args.start)  # (loaded now: set-up)
    problem.unreachable_reason(args.pose)  # (the pre-check's tables, made on first use)
    with _compile_notices():
        sol = problem.solve(args.pose, start=args.start, solver=args.solver)
    solves = 1 if sol.proven_infeasible else 2
    if solves == 2:
        sol = problem.solve(args.pose, start=args.start, solver=args.solver)
    setup_s = max(0.0, time.perf_counter() - t0 - solves * sol.solve_time_s)  # (what the first solve cost beyond it)
    if args.json:
        print(json.dumps(sol.to_dict() | {"setup_ms": 1e3 * setup_s, "solve_ms": 1e3 * sol.solve_time_s}))
    else:
        _print_solution(sol, setup_s)
    return 0 if sol.success else 1


def _scene(args):
    """The --scene FILE (validated, errors name the key) or the default scene."""
    from .scene import get_scene

    return get_scene(args.scene) if args.scene else "valve_panel"


def _use_policy(problem, policy: str | None, starts) -> None:
    """Make --policy PATH the policy (and its memory) of ``problem``, refused if trained for another spec."""
    if policy is None:
        return
    from .policies import NearestNeighbourStart, WarmStart

    if "policy" in starts:
        problem.policy = WarmStart.load(policy, spec=problem.spec)
    if "nearest" in starts:
        problem.providers["nearest"] = NearestNeighbourStart.load(policy, spec=problem.spec)


# ---------------------------------------------------------------- task suites and benchmarks
def _cmd_tasks(args) -> int:
    from .tasks import get_distribution, sample_tasks, save_tasks

    spec = load_spec(args.spec)  # checked now: the suite is meant for this platform
    dist = get_distribution(args.distribution)
    tasks = sample_tasks(args.n, seed=args.seed, distribution=dist)
    with _writing(args.out):
        save_tasks(tasks, args.out)  # (atomically)
    print(f"wrote {len(tasks)} tasks of distribution {dist.name!r} (spec {spec.name!r}) to {args.out}")
    return 0


def _cmd_benchmark(args) -> int:
    from tqdm import tqdm

    from .eval.benchmark import run_benchmark
    from .eval.report import floor_line, results_table
    from .tasks import load_tasks

    tasks = load_tasks(args.tasks)  # (a regular file, capped at fileio.MAX_TASKS_BYTES)
    starts = [s for s in args.starts.split(",") if s]
    solvers = [s for s in args.solvers.split(",") if s]

    def checkpoint(partial: dict) -> None:  # the finished tasks, valid JSON at every moment
        partial["meta"]["command"] = _command_line(args)
        _write_json(args.json, partial)

    with (
        _interruptible(args.json, "benchmark") as stop_here,
        tqdm(total=len(tasks), desc="tasks", unit="task", disable=args.quiet, delay=1.0) as bar,
    ):  # (delay: a refusal prints no bar)

        def progress(n: int) -> None:
            bar.update(n)
            stop_here()

        out = run_benchmark(
            tasks,
            starts=starts,
            solvers=solvers,
            spec=args.spec,
            workers=args.workers,
            multistart_k=args.multistart_k,
            seed=args.seed,
            progress=progress,
            compiled=args.compiled,
            repeat=args.repeat,
            policy=args.policy,
            backend=args.backend,
            ray_address=args.ray_address,
            scene=_scene(args),
            floor=args.floor,
            checkpoint=checkpoint,
        )
    out["meta"]["command"] = _command_line(args)
    _write_json(args.json, out)
    print(results_table(out))
    if "floor" in out:
        print(floor_line(out))
    if args.plots:
        from .eval.plots import benchmark_plots

        for path in benchmark_plots(out, args.plots):
            print(f"  plot: {path}")
    print(f"results: {args.json}")
    return 0


@contextlib.contextmanager
def _interruptible(path: str, what: str) -> Iterator[Callable[[], None]]:
    """Ctrl-C and SIGTERM stop the run after the tasks in progress; yields the check to call between
    tasks (it raises KeyboardInterrupt once asked to stop; the library then writes the finished
    tasks). A second Ctrl-C stops at once. An interrupted run says where its results are, exit 130.

    (The solvers' C code swallows a KeyboardInterrupt raised inside a solve as a failed solve: the
    signal is only noted there, and acted on between tasks.)
    """
    asked: list[int] = []

    def note(signum, frame):
        asked.append(signum)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        print(f"\nuvms-gym: stopping {what} after the tasks in progress (Ctrl-C again: now)", file=sys.stderr)

    def check() -> None:
        if asked:
            raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, note) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield check
    except KeyboardInterrupt:
        print(f'uvms-gym: {what} interrupted; the finished tasks are in {path} ("partial": true)', file=sys.stderr)
        raise SystemExit(130) from None
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _cmd_benchmark_paths(args) -> int:
    from tqdm import tqdm

    from .eval.paths import run_path_benchmark
    from .eval.report import paths_table

    total = args.n + (0 if args.no_cases else 2)  # (the case-study paths 1 and 2)
    with tqdm(total=total, desc="paths", unit="path", disable=args.quiet, delay=1.0) as bar:
        out = run_path_benchmark(
            args.n,
            seed=args.seed,
            n_steps=args.steps,
            spec=args.spec,
            include_cases=not args.no_cases,
            with_policy=not args.no_policy,
            progress=bar.update,
            compiled=args.compiled,
            scene=_scene(args),
            distribution=args.distribution or "default",
            policy=args.policy,
        )
    out["meta"]["command"] = _command_line(args)
    if args.json:
        _write_json(args.json, out)
    print(paths_table(out))  # (the README's table)
    return 0


def _cmd_env_speed(args) -> int:
    from .eval.env_speed import measure, speed_table

    res = measure(args.tasks, args.seed)
    print(speed_table(res))
    if args.json:
        _write_json(args.json, res)
    return 0


def _cmd_report(args) -> int:
    from .eval.report import report

    with _writing(args.readme or args.out or "the report"):
        text = report(args.json, out=args.out, readme=args.readme, block=args.block, plots_dir=args.plots)
    print(text, end="")
    return 0


# ---------------------------------------------------------------- expert data and the warm-start policy
def _cmd_dataset(args) -> int:
    from .train.dataset import build_dataset
    from .train.store import load_dataset, warnings_to_stderr

    with warnings_to_stderr("uvms-gym: warning: "):
        path = build_dataset(
            args.n,
            args.seed,
            args.out,
            workers=args.workers,
            multistart_k=args.multistart_k,
            spec=args.spec,
            backend=args.backend,
            progress=not args.quiet,
            with_policy=args.with_policy,
            distribution=args.distribution,
            scene=_scene(args),
            policy=args.policy,
            ray_address=args.ray_address,
        )
        rows = load_dataset(path, successful_only=False)
    ok = sum(r["success"] for r in rows)
    print(f"{path}: {len(rows)} tasks, {ok} with a verified optimum")
    return 0


def _cmd_dataset_relabel(args) -> int:
    from .train.dataset import relabel_dataset
    from .train.store import warnings_to_stderr

    with warnings_to_stderr("uvms-gym: warning: "):
        n, k = relabel_dataset(
            args.input, args.out, policy=args.policy, tol=args.tol, spec=args.spec, progress=not args.quiet
        )
    print(f"{args.out}: {k} of {n} tasks relabelled with the policy's optimum (within {args.tol:g} of the best)")
    return 0


def _cmd_dataset_merge(args) -> int:
    from .train.dataset import merge_datasets
    from .train.store import warnings_to_stderr

    with warnings_to_stderr("uvms-gym: warning: "):
        n, improved = merge_datasets(args.inputs, args.out, spec=args.spec)
    print(f"{args.out}: {n} tasks, {improved} labels improved by more than 1 %")
    return 0


def _cmd_train(args) -> int:
    from .train.policy import train_policy

    card = train_policy(
        args.algo,
        steps=args.steps,
        bc_data=args.bc_data,
        out=args.out,
        seed=args.seed,
        hyperparams=args.hyperparams,
        progress=not args.quiet,
        spec=args.spec,
        distribution=args.distribution,
        scene=args.scene,
    )
    m = card["metrics"]
    print(f"exported {args.out}/warm_start.npz (+ .json card); selected: {m.get('selected')}")
    for name, v in m.get("validation", {}).items():
        print(
            f"  {name}: held-out solve success {100 * v['success_rate']:.1f}%, median iterations {v['median_iterations']:.0f}"
        )
    print(f"  CPU time {card['training']['cpu_time_s']:.0f} s, inference {1e6 * m['inference_s_median']:.1f} us")
    return 0


# ---------------------------------------------------------------- the closed loop (uvms_gym.control)
def _finite(name: str, value, low: float | None = None, high: float | None = None) -> float:
    """``value`` as a finite float in [low, high], or a one-line error naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise CLIError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise CLIError(f"{name}: expected a finite number, got {value!r}")
    if low is not None and v < low:
        raise CLIError(f"{name}: must be >= {low:g}, got {v:g}")
    if high is not None and v > high:
        raise CLIError(f"{name}: must be <= {high:g}, got {v:g}")
    return v


def _check_closed_loop(configuration=None, w=None, valve_friction=None, episodes=None) -> None:
    """Refuse bad closed-loop arguments before any planning: configuration, w in [0, 1], friction >= 0,
    episodes >= 1."""
    if configuration is not None:
        from .control import CONFIGURATIONS

        if configuration not in CONFIGURATIONS:
            raise CLIError(f"configuration: expected one of {', '.join(CONFIGURATIONS)}, got {configuration!r}")
    if w is not None:
        _finite("w", w, 0.0, 1.0)
    if valve_friction is not None:
        _finite("valve-friction", valve_friction, 0.0)
    if episodes is not None and (int(episodes) != episodes or episodes < 1):
        raise CLIError(f"episodes: expected a positive integer, got {episodes!r}")


def _parse_frictions(text: str | None) -> list[float] | None:
    """``"F1,F2,..."`` (N m, each >= 0) or None for the default levels."""
    if text is None:
        return None
    parts = [p.strip() for p in str(text).split(",") if p.strip()]
    if not parts:
        raise CLIError(f"frictions: expected comma-separated numbers (N m), got {text!r}")
    return [_finite("frictions", p, 0.0) for p in parts]


def _platform(args) -> dict:
    """The closed loop's --spec, --scene and --policy, checked before any planning: ``spec``, ``scene``
    and ``policy`` keywords (a bad spec or scene file is a one-line error naming the key)."""
    from .scene import get_scene

    return {"spec": load_spec(args.spec), "scene": get_scene(args.scene or "valve_panel"), "policy": args.policy}


def _cmd_intervene(args) -> int:
    _check_closed_loop(args.configuration, args.w, args.valve_friction, args.episodes)
    platform = _platform(args)
    from tqdm import tqdm

    from .control import run_intervention

    with tqdm(total=args.episodes, desc="episodes", unit="ep", disable=args.quiet, delay=1.0) as bar:
        out = run_intervention(
            **platform,
            episodes=args.episodes,
            seed=args.seed,
            configuration=args.configuration,
            valve_friction=args.valve_friction,
            w=args.w,
            frames_dir=args.frames,
            command=_command_line(args),
            progress=lambda _episode: bar.update(1),
        )
    if args.json:
        _write_json(args.json, out)
    print(json.dumps(out["summary"]))
    return 0


def _cmd_valve_sweep(args) -> int:
    _check_closed_loop(w=args.w, episodes=args.episodes)
    frictions = _parse_frictions(args.frictions)
    platform = _platform(args)
    from tqdm import tqdm

    from .control import CONFIGURATIONS, valve_sweep
    from .control.experiments import DEFAULT_FRICTION_FRACTIONS, sweep_plot

    cells = len(CONFIGURATIONS) * len(frictions or DEFAULT_FRICTION_FRACTIONS)
    with tqdm(total=cells * args.episodes, desc="episodes", unit="ep", disable=args.quiet, delay=1.0) as bar:
        out = valve_sweep(
            **platform,
            episodes=args.episodes,
            seed=args.seed,
            frictions=frictions,
            w=args.w,
            command=_command_line(args),
            progress=lambda row: bar.update(row["episodes"]),
        )
    if args.json:
        _write_json(args.json, out)
    if args.plot:
        sweep_plot(out, args.plot)
    print(json.dumps(out["summary"]))
    return 0


def _cmd_push_test(args) -> int:
    _check_closed_loop(args.configuration, args.w)
    platform = _platform(args)
    from .control import push_test

    out = push_test(**platform, configuration=args.configuration, w=args.w, command=_command_line(args))
    if args.json:
        _write_json(args.json, out)
    keys = ("configuration", "predicted", "measured_margin", "measured_over_predicted")
    print(json.dumps({k: out[k] for k in keys if k in out}))
    return 0


# ---------------------------------------------------------------- RL on ValveTurn (uvms_gym.train)
def _env_kwargs(args) -> dict:
    """ValveTurn's spec, scene and policy keywords from --spec, --scene and --policy: only those given
    (the env's defaults otherwise, so a run without them makes the same env as before); checked now."""
    from .scene import get_scene

    kwargs: dict = {}
    if args.spec is not None:
        load_spec(args.spec)
        kwargs["spec"] = args.spec
    if args.scene is not None:
        get_scene(args.scene)
        kwargs["scene"] = args.scene
    if args.policy is not None:
        kwargs["policy"] = args.policy
    return kwargs


def _cmd_rl_train(args) -> int:
    from .train.rl import train

    env_kwargs = _env_kwargs(args)

    summary = train(
        args.env,
        args.algo,
        args.steps,
        args.seed,
        args.out,
        n_envs=args.n_envs,
        demos=args.demos,
        hyperparams=args.hyperparams,
        env_kwargs=env_kwargs,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        progress_bar=not (args.no_progress or args.quiet),
    )
    print(json.dumps({k: summary[k] for k in ("algo", "seed", "steps", "demos", "wall_time_s", "best")}))
    saved = summary["saved"]
    print(f"saved {saved['model']} (the policy after the last step)")
    if "best_model" in saved:
        print(f"saved {saved['best_model']} (the best evaluation's policy)")
    else:
        print(
            f"no best_model.zip: it is written at evaluations (every --eval-freq {args.eval_freq} env steps), "
            f"and none ran in {args.steps} steps"
        )
    return 0


def _cmd_rl_eval(args) -> int:
    from tqdm import tqdm

    from .train.rl import evaluate

    env_kwargs = _env_kwargs(args)
    with tqdm(total=args.episodes, desc="episodes", unit="ep", disable=args.quiet, delay=1.0) as bar:
        out = evaluate(
            args.agent, args.env, args.episodes, args.seed, env_kwargs=env_kwargs, progress=lambda _row: bar.update(1)
        )
    if args.json:
        _write_json(args.json, out)
    print(json.dumps({k: out[k] for k in ("env", "episodes_n", "success_rate", "mean_return")}))
    return 0


def _cmd_rl_baselines(args) -> int:
    from .train.baselines import baselines, parse_condition

    conditions = [parse_condition(c) for c in args.condition or []]
    res = baselines(
        args.out,
        args.algo,
        args.steps,
        tuple(args.seeds),
        args.demos,
        args.eval_freq,
        args.eval_episodes,
        args.heldout_episodes,
        args.curves_json,
        args.ship,
        args.jobs,
        command=_command_line(args),
        conditions=conditions,
    )
    print(json.dumps({"best": res.get("best"), "wall_time_s": res["meta"]["wall_time_s"]}))
    return 0


# What rl-ship reads from the summary.json that rl-train writes beside its models.
_SUMMARY_FIELDS = {
    "algo": (str, "a string"),
    "env": (str, "a string"),
    "steps": (int, "an integer"),
    "curve": (list, "a list"),
}


def _run_summary(path: Path) -> dict:
    """The summary.json of an rl-train output directory, or a one-line error naming the file and field."""
    summary = read_json_object(path, MAX_RESULTS_BYTES, "summary", CLIError)
    for key, (kind, what) in _SUMMARY_FIELDS.items():
        if not isinstance(summary.get(key), kind):
            raise CLIError(f"summary '{path}': {key}: missing or not {what} (not an rl-train summary?)")
    return summary


def _cmd_rl_ship(args) -> int:
    from .train.baselines import ship_agent

    model = Path(args.model)
    summary = _run_summary(model.parent / "summary.json")
    res = ship_agent(model, summary["algo"], summary, args.heldout_episodes, args.out)
    print(json.dumps({k: v for k, v in res.items() if k != "heldout_failures"}))
    return 0


def _cmd_rl_merge(args) -> int:
    from .train.baselines import merge_curves

    res = merge_curves(args.first, args.second, args.out)
    print(f"{args.out}: {len(res['runs'])} runs")
    return 0


# ---------------------------------------------------------------- the parser
SPEC_HELP = "shipped spec name or TOML path"
_DEMO_HELP = (
    "the first run: the spec's summary, a MuJoCo snapshot at the valve panel, thesis case studies 1 "
    "(re-solve every pose) and 4 (KKT-sensitivity tracker) with their JSON, plots and snapshots, and a "
    "20-task table of cold IPOPT vs the shipped policy's warm start (a few minutes)"
)


def _choices(names) -> str:
    return ",".join(names)


def _add_spec(p, help: str = SPEC_HELP) -> None:
    p.add_argument("--spec", default=DEFAULT_SPEC, help=help)


def _add_quiet(p) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_platform(p, scene: bool = True, distribution: bool = False) -> None:
    """--scene FILE and --distribution FILE (TOML files, see uvms_gym.scene and uvms_gym.tasks)."""
    if scene:
        p.add_argument("--scene", help="scene TOML file ([scene] table of uvms_gym.scene.Scene's fields)")
    if distribution:
        p.add_argument(
            "--distribution", help="task-distribution TOML file ([tasks] table: x..yaw as [low, high], w a list)"
        )


_POLICY_HELP = "warm-start policy (stem or .json) for the start configuration (default: the one shipped for the spec)"


def _add_closed_loop_platform(p) -> None:
    """--spec, --scene and --policy of intervene, valve-sweep and push-test."""
    _add_spec(p)
    _add_platform(p)
    p.add_argument("--policy", help=_POLICY_HELP + " and the plan")


def _add_env_platform(p) -> None:
    """--spec, --scene and --policy of the ValveTurn commands: the env's keywords, only when given."""
    p.add_argument("--spec", help=SPEC_HELP + " (default: the env's, " + DEFAULT_SPEC + ")")
    _add_platform(p)
    p.add_argument("--policy", help=_POLICY_HELP)


def _add_backend(p) -> None:
    p.add_argument("--backend", choices=["process", "ray"], default="process", help="how the workers run")
    p.add_argument("--ray-address", help="Ray cluster address (default: $RAY_ADDRESS, else a local cluster)")


def _add_problem_commands(sub) -> None:
    """spec, solve, build, case-study, demo."""
    p = sub.add_parser("spec", help="print the UVMS spec summary")
    _add_spec(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_spec)

    p = sub.add_parser(
        "solve",
        help="optimal hovering configuration for one EE pose",
        description="Optimal hovering configuration for one EE pose. The set-up (building the problem, "
        "loading the start, building or compiling the solver) is timed apart from the solve.",
    )
    p.add_argument(
        "--pose",
        nargs=6,
        type=float,
        required=True,
        metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
        help="desired EE pose in the inertial frame: position (m) and ZYX Euler angles (rad)",
    )
    p.add_argument("--w", type=float, default=0.9, help="moment weight in [0, 1] (force weight 1 - w)")
    p.add_argument("--norm", choices=NORMS, default="l1", help="norm of the wrench that is maximised")
    p.add_argument("--actuators", choices=ACTUATORS, default="allocation", help="thruster allocation or a wrench box")
    p.add_argument(
        "--solver",
        choices=SOLVERS,
        default=None,
        help="the API's choice when not given: auto for --start policy, ipopt otherwise",
    )
    p.add_argument("--start", choices=STARTS, default="cold", help="the NLP's start")
    p.add_argument("--free-attitude", action="store_true", help="let roll/pitch move within the spec's limits")
    _add_spec(p)
    p.add_argument("--policy", help="trained policy (stem or .json) for --start policy/nearest")
    _add_platform(p)
    p.add_argument("--json", action="store_true", help="print one JSON object (with setup_ms and solve_ms)")
    p.set_defaults(func=_cmd_solve)

    p = sub.add_parser(
        "build", help="compile the C++ verification and the default problem's C code now (about a minute)"
    )
    _add_spec(p)
    p.set_defaults(func=_cmd_build)

    p = sub.add_parser("case-study", help="thesis case study N (1-4): JSON, plots, snapshots")
    p.add_argument("n", type=int, help="case number 1..4")
    p.add_argument("--out", default="out/case-study", help="output directory")
    p.add_argument("--steps", type=int, default=100, help="poses along the path")
    p.add_argument("--no-render", action="store_true", help="skip the MuJoCo snapshots")
    _add_spec(p)
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=_cmd_case_study, outputs={"out": "dir"})

    p = sub.add_parser(
        "demo",
        help="the first run: spec summary, snapshot, case studies 1 and 4, warm-start table (a few minutes)",
        description=_DEMO_HELP[0].upper() + _DEMO_HELP[1:] + ".",
    )
    _add_spec(p)
    p.add_argument("--out", default="out/demo", help="output directory")
    p.set_defaults(func=_cmd_demo, outputs={"out": "dir"})


def _add_benchmark_commands(sub) -> None:
    """tasks, benchmark, benchmark-paths, env-speed, report."""
    p = sub.add_parser("tasks", help="write a seeded task suite (JSON)")
    p.add_argument("--n", type=_non_negative, required=True, help="number of tasks")
    p.add_argument("--seed", type=_non_negative, default=0, help="seed of the sampler")
    p.add_argument("--distribution", default="default", help="'default' or a TOML file ([tasks] table)")
    _add_spec(p, "the platform the suite is meant for (checked)")
    p.add_argument("--out", required=True, help="output JSON file")
    p.set_defaults(func=_cmd_tasks, outputs={"out": "file"})

    p = sub.add_parser(
        "benchmark",
        help="solve a task suite from several starts with several solvers",
        description="Solve a task suite from several starts with several solvers. The --json file holds "
        'the finished tasks as the run goes ("partial": true until it completes), so an interrupted run '
        "(Ctrl-C, SIGTERM) leaves valid results.",
    )
    p.add_argument("--tasks", required=True, help="task file (JSON list of {pose, w}; `uvms-gym tasks`)")
    p.add_argument("--starts", default="cold", help=f"comma-separated, some of: {_choices(BENCHMARK_STARTS)}")
    p.add_argument("--solvers", default="ipopt", help=f"comma-separated, some of: {_choices(SOLVERS)}")
    p.add_argument("--workers", type=_positive, default=1, help="worker processes")
    p.add_argument("--multistart-k", type=_positive, default=8, help="random starts per multistart")
    p.add_argument("--seed", type=_non_negative, default=0, help="seed of the multistart's random starts")
    _add_spec(p)
    p.add_argument("--json", required=True, help="output JSON (written as the run goes)")
    p.add_argument("--plots", help="directory for PNG plots")
    p.add_argument("--compiled", action="store_true", help="IPOPT on the NLP compiled to C (needs a C compiler)")
    p.add_argument("--repeat", type=int, default=1, help="runs per single solve; the fastest is timed")
    _add_quiet(p)
    p.add_argument("--policy", help="trained policy (stem or .json) for the policy/nearest starts")
    p.add_argument(
        "--floor",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="measure the physical floor (one verification + one KKT solve at the optima) after the runs; "
        "default: when --solvers include auto",
    )
    _add_platform(p)
    _add_backend(p)
    p.set_defaults(func=_cmd_benchmark, outputs={"json": "file", "plots": "dir"})

    p = sub.add_parser("benchmark-paths", help="re-solve vs sensitivity tracker along reach-to-grasp paths")
    p.add_argument("--n", type=int, default=50, help="random paths (plus the case-study paths)")
    p.add_argument("--seed", type=_non_negative, default=0, help="seed of the random paths")
    p.add_argument("--steps", type=int, default=50, help="poses per random path")
    p.add_argument("--no-cases", action="store_true", help="skip the case-study paths")
    p.add_argument("--no-policy", action="store_true", help="skip the policy-seeded tracker")
    p.add_argument("--compiled", action="store_true", help="exact solves on the NLP compiled to C")
    _add_spec(p)
    p.add_argument("--policy", help="trained policy (stem or .json) seeding the policy tracker")
    _add_platform(p, distribution=True)
    p.add_argument("--json", help="output JSON")
    _add_quiet(p)
    p.set_defaults(func=_cmd_benchmark_paths, outputs={"json": "file"})

    p = sub.add_parser(
        "env-speed", help="HoverConfig step vs cold solve, ValveTurn step vs raw mj_step, measured side by side"
    )
    p.add_argument("--tasks", type=_positive, default=20, help="tasks of the default distribution")
    p.add_argument("--seed", type=_non_negative, default=0, help="seed of the tasks")
    p.add_argument("--json", metavar="OUT", help="also write the numbers as JSON")
    p.set_defaults(func=_cmd_env_speed, outputs={"json": "file"})

    p = sub.add_parser(
        "report",
        help="Markdown tables from a results JSON: printed, written to --out FILE, or put in one named README block",
    )
    p.add_argument(
        "--json",
        required=True,
        metavar="RESULTS",
        help="the JSON of benchmark, benchmark-paths, intervene, valve-sweep, push-test or rl-merge",
    )
    p.add_argument("--out", metavar="FILE", help="write the Markdown to FILE (default: print it)")
    p.add_argument(
        "--readme", metavar="FILE", help="instead, replace one generated block of this README in place (needs --block)"
    )
    p.add_argument(
        "--block",
        metavar="NAME",
        help="the README block to replace: NAME of its '<!-- NAME:begin ... -->' line (e.g. warm, auto, paths)",
    )
    p.add_argument(
        "--plots",
        metavar="DIR",
        help="also draw the figures into DIR and link them (DIR relative to the README or --out file's folder)",
    )
    p.set_defaults(func=_cmd_report, outputs={"out": "file", "readme": "existing"})


def _add_training_commands(sub) -> None:
    """dataset, dataset-relabel, dataset-merge, train."""
    p = sub.add_parser("dataset", help="expert data: multistart optima of seeded tasks (resumable JSONL)")
    p.add_argument("--n", type=_non_negative, required=True, help="number of tasks")
    p.add_argument("--seed", type=_non_negative, default=1, help="seed of the tasks and the random starts")
    p.add_argument("--out", required=True, help="output JSONL (an existing one is resumed)")
    p.add_argument("--workers", type=_positive, default=2, help="worker processes")
    p.add_argument("--multistart-k", type=_non_negative, default=8, help="random starts per task")
    _add_backend(p)
    p.add_argument("--with-policy", action="store_true", help="also start from the policy (relabelling round)")
    p.add_argument(
        "--policy", default="default", help="--with-policy's policy: 'default' (the spec's shipped) or a path"
    )
    _add_spec(p)
    p.add_argument("--distribution", default="default", help="'default' or a TOML file ([tasks] table)")
    _add_platform(p)
    _add_quiet(p)
    p.set_defaults(func=_cmd_dataset, outputs={"out": "file"})

    p = sub.add_parser(
        "dataset-relabel", help="prefer, per task, the optimum the policy's start reaches when it is nearly as good"
    )
    p.add_argument("input", help="dataset JSONL to relabel")
    p.add_argument("--out", required=True, help="output JSONL")
    p.add_argument("--policy", default="default", help="policy path (stem, .npz or .json) or 'default'")
    p.add_argument("--tol", type=float, default=0.003, help="relative margin a relabelled task may lose")
    _add_spec(p)
    _add_quiet(p)
    p.set_defaults(func=_cmd_dataset_relabel, outputs={"out": "file"})

    p = sub.add_parser(
        "dataset-merge", help="best label per task over datasets of the same tasks (every label verified again)"
    )
    p.add_argument("inputs", nargs="+", help="dataset JSONL files of the same tasks")
    p.add_argument("--out", required=True, help="output JSONL")
    p.add_argument("--spec", help="the spec the datasets were made with (default: the shipped spec they name)")
    p.set_defaults(func=_cmd_dataset_merge, outputs={"out": "file"})

    p = sub.add_parser("train", help="train the warm-start policy (behaviour cloning + SB3 RL on CPU)")
    p.add_argument("--algo", choices=["td3", "sac", "ppo"], default="td3", help="SB3 algorithm of the fine-tuning")
    p.add_argument("--steps", type=int, help="RL fine-tuning steps (default: the hyperparameter file's)")
    p.add_argument("--bc-data", help="expert data (JSONL) for behaviour cloning and validation")
    p.add_argument("--out", default="out/policy", help="output directory (warm_start.npz, .json card, memory)")
    p.add_argument("--seed", type=_non_negative, default=0, help="training seed")
    p.add_argument("--hyperparams", help="YAML in rl-zoo3's layout (default: the package's)")
    _add_quiet(p)
    _add_spec(p, "the platform (must be the one --bc-data was made for)")
    _add_platform(p, distribution=True)
    p.set_defaults(func=_cmd_train, outputs={"out": "dir"})


def _add_closed_loop_commands(sub) -> None:
    """intervene, valve-sweep, push-test: configuration, w and friction are checked before any planning."""
    p = sub.add_parser("intervene", help="plan, approach, grasp and turn the valve in MuJoCo (K seeded episodes)")
    p.add_argument("--episodes", type=int, default=10, help="seeded episodes (seeds SEED .. SEED + K - 1)")
    p.add_argument("--seed", type=_non_negative, default=0, help="first episode's seed")
    p.add_argument("--configuration", default="optimal", help="optimal (the NLP's) or nominal (level, IK)")
    p.add_argument("--valve-friction", type=float, help="valve dry friction, N m (default: the scene's)")
    p.add_argument("--w", type=float, default=1.0, help="moment weight of the plan in [0, 1]")
    _add_closed_loop_platform(p)
    p.add_argument("--json", help="output JSON")
    p.add_argument("--frames", help="directory for PNG frames and an animated GIF of the first episode")
    _add_quiet(p)
    p.set_defaults(func=_cmd_intervene, outputs={"json": "file", "frames": "dir"})

    p = sub.add_parser("valve-sweep", help="success rate against valve friction, optimal vs nominal")
    p.add_argument("--episodes", type=int, default=10, help="episodes per configuration and friction")
    p.add_argument("--seed", type=_non_negative, default=0, help="first episode's seed")
    p.add_argument("--frictions", help="comma-separated N m (default: 0.2x..1.6x the optimal predicted margin)")
    p.add_argument("--w", type=float, default=1.0, help="moment weight of the plan in [0, 1]")
    _add_closed_loop_platform(p)
    p.add_argument("--json", help="output JSON")
    p.add_argument("--plot", help="output PNG")
    _add_quiet(p)
    p.set_defaults(func=_cmd_valve_sweep, outputs={"json": "file", "plot": "file"})

    p = sub.add_parser("push-test", help="ramp an external EE wrench; largest held vs the LP's prediction")
    p.add_argument("--configuration", default="optimal", help="optimal or nominal")
    p.add_argument("--w", type=float, default=1.0, help="moment weight of the plan in [0, 1]")
    _add_closed_loop_platform(p)
    p.add_argument("--json", help="output JSON")
    p.set_defaults(func=_cmd_push_test, outputs={"json": "file"})


def _add_rl_commands(sub) -> None:
    """rl-train, rl-eval, rl-baselines, rl-ship, rl-merge: SB3 with rl-zoo3-style YAML, EvalCallback on is_success."""
    p = sub.add_parser(
        "rl-train",
        help="train PPO/SAC/TD3 on a ValveTurn env (SB3, K workers, eval on is_success)",
        description="Train PPO/SAC/TD3 on a ValveTurn env. OUT/model.zip is the policy after the last step; "
        "OUT/best_model.zip the best evaluation's, written only when an evaluation runs (every --eval-freq "
        "env steps).",
    )
    p.add_argument("--env", default="uvms_gym/ValveTurn-v1", help="Gymnasium env id")
    p.add_argument("--algo", choices=RL_ALGOS, default="ppo", help="SB3 algorithm")
    p.add_argument("--steps", type=int, required=True, help="env steps")
    p.add_argument("--seed", type=_non_negative, default=0, help="training seed (evaluation seeds: 10000 + SEED)")
    p.add_argument("--n-envs", type=int, default=1, help="workers (SubprocVecEnv when > 1)")
    p.add_argument("--demos", type=int, default=0, help="expert episodes: behaviour cloning (+ replay buffer)")
    p.add_argument("--eval-freq", type=int, default=5000, help="env steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=10, help="episodes per evaluation")
    p.add_argument("--hyperparams", help="YAML in rl-zoo3's layout (default: train/hyperparams/valveturn_ALGO.yml)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (as --quiet)")
    _add_quiet(p)
    _add_env_platform(p)
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=_cmd_rl_train, outputs={"out": "dir"})

    p = sub.add_parser("rl-eval", help="success rate and returns of an agent over seeded episodes")
    p.add_argument(
        "--agent",
        default="shipped",
        help="shipped, expert, an agent card (.json) or an SB3 .zip (read without unpickling: its JSON fields "
        "and policy.pth as weights only)",
    )
    p.add_argument("--env", default="uvms_gym/ValveTurn-v1", help="Gymnasium env id")
    p.add_argument("--episodes", type=int, default=100, help="seeded episodes (seeds SEED .. SEED + K - 1)")
    p.add_argument("--seed", type=_non_negative, default=0, help="first episode's seed")
    p.add_argument("--json", help="output JSON: success_rate, mean_return, episodes")
    _add_env_platform(p)
    _add_quiet(p)
    p.set_defaults(func=_cmd_rl_eval, outputs={"json": "file"})

    p = sub.add_parser(
        "rl-baselines", help="from-scratch and with-demos runs per seed; the curves JSON; the best agent exported"
    )
    p.add_argument("--out", required=True, help="output directory (a run directory per condition and seed)")
    p.add_argument("--algo", choices=RL_ALGOS, default="ppo", help="SB3 algorithm")
    p.add_argument("--steps", type=int, default=20_000, help="env steps per run")
    p.add_argument("--seeds", type=_non_negative, nargs="+", default=[0, 1, 2], help="training seeds")
    p.add_argument("--demos", type=int, default=20, help="expert episodes of the with-demos runs")
    p.add_argument("--eval-freq", type=int, default=5000, help="env steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=10, help="episodes per evaluation")
    p.add_argument("--heldout-episodes", type=int, default=100, help="held-out episodes of the best agent")
    p.add_argument("--curves-json", help="output curves JSON")
    p.add_argument("--ship", help="path stem of the exported best agent (.json card + .npz)")
    p.add_argument("--jobs", type=_positive, default=1, help="runs at a time (processes)")
    p.add_argument(
        "--condition",
        action="append",
        metavar="DEMOS[:YAML[:STEPS]]",
        help="a run per seed with DEMOS demos (a hyperparameter YAML, its env steps); repeatable; default: 0, --demos",
    )
    p.set_defaults(func=_cmd_rl_baselines, outputs={"out": "dir", "curves_json": "file", "ship": "file"})

    p = sub.add_parser("rl-ship", help="evaluate an SB3 model on held-out seeds and export it with that card")
    p.add_argument("--model", required=True, help="an SB3 .zip inside an rl-train output directory (its summary.json)")
    p.add_argument("--heldout-episodes", type=int, default=100, help="held-out evaluation episodes")
    p.add_argument("--out", required=True, help="path stem of the agent (.json card + .npz)")
    p.set_defaults(func=_cmd_rl_ship, outputs={"out": "file"})

    p = sub.add_parser("rl-merge", help="one curves JSON from two rl-baselines runs made with different settings")
    p.add_argument("first", help="curves JSON of the first run")
    p.add_argument("second", help="curves JSON of the second run")
    p.add_argument("--out", required=True, help="output curves JSON")
    p.set_defaults(func=_cmd_rl_merge, outputs={"out": "file"})


def build_parser() -> argparse.ArgumentParser:
    """The ``uvms-gym`` parser: every subcommand, each with its handler and its output flags."""
    parser = _Parser(prog="uvms-gym", description=DESCRIPTION, epilog=EPILOG)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    _add_problem_commands(sub)
    _add_benchmark_commands(sub)
    _add_training_commands(sub)
    _add_closed_loop_commands(sub)
    _add_rl_commands(sub)
    return parser


def _commands(parser: argparse.ArgumentParser) -> list[str]:
    """The subcommand names of ``parser``."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return list(action.choices)
    return []


def _check_command(parser: argparse.ArgumentParser, argv: list[str]) -> None:
    """A mistyped subcommand: argparse's error (exit 2) with the nearest name suggested."""
    if not argv or argv[0].startswith("-"):
        return
    names = _commands(parser)
    if argv[0] in names:
        return
    close = difflib.get_close_matches(argv[0], names, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else f" (choose from {', '.join(names)})"
    parser.error(f"unknown command {argv[0]!r}{hint}")


def _check_output(flag: str, path: str, kind: str) -> None:
    """Refuse an output path that cannot be written, before any work is done.

    ``kind``: "file" (created with its parent directories), "dir" (created if missing) or
    "existing" (a file the command edits in place). The directory that will hold the output is
    created now and ``PROBE_BYTES`` are written to a probe file in it and removed: permissions
    alone do not tell (root passes every access check, some file systems refuse writes anyway),
    and an empty file does not find a full disk.
    """
    p = Path(path)
    where = f"--{flag.replace('_', '-')}"
    if kind == "existing" and not p.is_file():
        raise CLIError(f"{where}: {path} is not an existing file")
    if kind != "dir" and p.is_dir():
        raise CLIError(f"{where}: {path} is a directory, expected a file")
    if kind == "dir" and p.exists() and not p.is_dir():
        raise CLIError(f"{where}: {path} exists and is not a directory")
    folder = p if kind == "dir" else p.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder) as probe:  # unnamed where the OS can: gone when closed
            probe.write(b"\0" * PROBE_BYTES)
            probe.flush()
            os.fsync(probe.fileno())  # (a delayed allocation reports a full disk only here)
    except OSError as exc:
        raise CLIError(f"{where}: cannot write {path} ({exc.strerror or exc})") from None
    if p.is_file() and not os.access(p, os.W_OK):
        raise CLIError(f"{where}: {path} is not writable")


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand; its exit status (2: bad input or a path that cannot be used)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    _check_command(parser, argv)
    args = parser.parse_args(argv)
    args.argv = argv
    # Gymnasium warns on every make() of an id with a newer version; here the older versions are
    # chosen on purpose (ValveTurn-v1 is the shipped agent's benchmark), so say nothing.
    warnings.filterwarnings(
        "ignore", message=r".*The environment uvms_gym/\S+ is out of date", category=DeprecationWarning
    )
    try:
        for flag, kind in getattr(args, "outputs", {}).items():
            value = getattr(args, flag, None)
            if isinstance(value, str):  # (--json is a flag on some commands, a path on others)
                _check_output(flag, value, kind)
        return args.func(args)
    except BrokenPipeError:  # the reader went away (`uvms-gym spec | head`): stop quietly, as Unix tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (UserInputError, OSError) as exc:  # anything else is a bug: its traceback stays
        print(f"uvms-gym: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
