"""Speed of the Gymnasium environments, measured side by side in one run.

* :func:`hover_config_speed`: the ratio of one exact cold :meth:`HoverProblem.solve` to one
  ``HoverConfig-v1`` step, medians over tasks of the default distribution, interleaved task by
  task so both see the same machine load. The one-step env is the warm-start learning problem;
  it is only useful if an env step is far cheaper than a solve (target ratio >= 100).
* :func:`valve_turn_speed`: ``ValveTurn-v0`` env steps per second against raw ``mj_step`` calls
  of the same compiled model from the same state, as the time per physics step (target
  overhead <= 2x: hydrostatics, damping, current, control, reward and observation included).

``uvms-gym env-speed [--tasks 20] [--json OUT]`` prints :func:`speed_table` of :func:`measure`.
"""

from __future__ import annotations

import copy
import statistics
import time

import mujoco
import numpy as np

from ..spec import DEFAULT_SPEC

__all__ = ["hover_config_speed", "valve_turn_speed", "measure", "speed_table"]


def _action_size(env) -> int:
    shape = env.action_space.shape
    assert shape is not None  # (a Box)
    return int(shape[0])


def hover_config_speed(n_tasks: int = 20, steps_per_task: int = 50, seed: int = 0, spec: str = DEFAULT_SPEC) -> dict:
    """Median cold-solve time vs median HoverConfig step time over ``n_tasks`` default tasks.

    Per task: one cold IPOPT solve (wall time around :meth:`HoverProblem.solve`, the same
    ``HoverProblem`` the env uses) and ``steps_per_task`` env steps with random actions, each
    timed; the task's step time is the median of its steps. Both through the raw env and through
    ``gymnasium.make`` (with Gymnasium's wrappers).
    """
    import gymnasium as gym

    from ..envs import register_envs
    from ..envs.hover_config import HoverConfigEnv
    from ..tasks import sample_tasks

    register_envs()
    tasks = sample_tasks(n_tasks, seed=seed)
    env = HoverConfigEnv(spec=spec)
    wrapped = gym.make("uvms_gym/HoverConfig-v1", spec=spec)
    problem = env.problem
    rng = np.random.default_rng(seed)
    # Warm-up (IPOPT plugin loading, first-call caches) outside the timings.
    problem.solve(tasks[0].pose, w=tasks[0].w)
    env.reset(options={"task": tasks[0]})
    wrapped.reset(options={"task": tasks[0]})
    for _ in range(5):
        env.step(env.action_space.sample())
        wrapped.step(env.action_space.sample())

    solve_s: list[float] = []
    step_s: list[float] = []
    wrapped_step_s: list[float] = []
    successes = 0
    n_act = _action_size(env)
    for task in tasks:
        t0 = time.perf_counter()
        sol = problem.solve(task.pose, start="cold", w=task.w)
        solve_s.append(time.perf_counter() - t0)
        successes += bool(sol.success)
        actions = rng.uniform(-1.0, 1.0, size=(steps_per_task, n_act)).astype(np.float32)
        for target, out in ((env, step_s), (wrapped, wrapped_step_s)):
            target.reset(options={"task": task})
            times = []
            for a in actions:
                t0 = time.perf_counter()
                target.step(a)
                times.append(time.perf_counter() - t0)
            out.append(statistics.median(times))
    wrapped.close()
    env.close()
    solve, step, wstep = statistics.median(solve_s), statistics.median(step_s), statistics.median(wrapped_step_s)
    return {
        "n_tasks": n_tasks,
        "cold_solve_success_rate": successes / n_tasks,
        "median_cold_solve_s": solve,
        "median_env_step_s": step,
        "median_make_env_step_s": wstep,
        "solve_to_step_ratio": solve / step,
        "solve_to_make_step_ratio": solve / wstep,
    }


def valve_turn_speed(
    control: str = "setpoint", n_env_steps: int = 25, blocks: int = 20, seed: int = 0, frame_skip: int = 20
) -> dict:
    """ValveTurn env time per physics step vs raw ``mj_step`` of the same model, interleaved in blocks.

    Each block runs ``n_env_steps`` env steps (hover: zero set-point change, or in torque mode the
    normalised hover command of the built-in controller) and then ``n_env_steps * frame_skip`` raw
    ``mj_step`` calls on a copy of the env's ``MjData`` taken at the block's start (same state,
    contacts, applied buoyancy). Short alternating blocks see the same machine load; the overhead
    is reported as the ratio of the block medians and, less sensitive to other processes (noise
    only adds time), of the block minima.
    """
    from ..envs.valve_turn import ValveTurnEnv

    env = ValveTurnEnv(control=control, frame_skip=frame_skip)
    obs, _ = env.reset(seed=seed)
    m = env.sim.model
    if control == "torque":
        hover = ValveTurnEnv(control="setpoint", frame_skip=frame_skip)
        hover.reset(seed=seed)
        ctrl = hover.controller.control(np.zeros(hover.controller.size))
        hover.close()
        action = np.where(ctrl >= 0, ctrl / env.sim.ctrl_hi, ctrl / -env.sim.ctrl_lo).astype(np.float32)
    else:
        action = np.zeros(_action_size(env), dtype=np.float32)
    env_per_phys, raw_per_phys, resets = [], [], 0
    for block in range(blocks + 1):  # block 0 warms up
        raw = copy.copy(env.sim.data)
        t0 = time.perf_counter()
        for _ in range(n_env_steps):
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset(seed=seed + block)
                resets += 1
        t_env = time.perf_counter() - t0
        n_phys = n_env_steps * env.frame_skip
        t0 = time.perf_counter()
        for _ in range(n_phys):
            mujoco.mj_step(m, raw)
        t_raw = time.perf_counter() - t0
        if block:
            env_per_phys.append(t_env / n_phys)
            raw_per_phys.append(t_raw / n_phys)
    env.close()
    e, r = statistics.median(env_per_phys), statistics.median(raw_per_phys)
    return {
        "control": control,
        "frame_skip": env.frame_skip,
        "env_steps_per_s": 1.0 / (e * env.frame_skip),
        "env_physics_steps_per_s": 1.0 / e,
        "raw_mj_steps_per_s": 1.0 / r,
        "overhead_per_physics_step": e / r,
        "overhead_per_physics_step_best": min(env_per_phys) / min(raw_per_phys),
        "resets_during_timing": resets,
    }


def measure(n_tasks: int = 20, seed: int = 0) -> dict:
    """Both measurements in one run."""
    return {
        "hover_config": hover_config_speed(n_tasks=n_tasks, seed=seed),
        "valve_turn_setpoint": valve_turn_speed("setpoint", seed=seed),
        "valve_turn_torque": valve_turn_speed("torque", seed=seed),
    }


def speed_table(res: dict) -> str:
    """The small table ``uvms-gym env-speed`` prints from :func:`measure`'s result."""
    h = res["hover_config"]
    lines = [
        "HoverConfig-v1 (medians over tasks)",
        f"  cold HoverProblem.solve     {h['median_cold_solve_s'] * 1e3:9.2f} ms  (success {h['cold_solve_success_rate']:.0%})",
        f"  env step (raw env)          {h['median_env_step_s'] * 1e6:9.1f} us  ratio {h['solve_to_step_ratio']:7.1f}",
        f"  env step (gymnasium.make)   {h['median_make_env_step_s'] * 1e6:9.1f} us  ratio {h['solve_to_make_step_ratio']:7.1f}",
        "ValveTurn-v0 (per physics step, medians over blocks)",
        f"  {'control':10s} {'env steps/s':>12s} {'phys steps/s':>13s} {'raw mj_step/s':>14s}"
        f" {'overhead':>9s} {'(best)':>7s}",
    ]
    for key in ("valve_turn_setpoint", "valve_turn_torque"):
        v = res[key]
        lines.append(
            f"  {v['control']:10s} {v['env_steps_per_s']:12.0f} {v['env_physics_steps_per_s']:13.0f}"
            f" {v['raw_mj_steps_per_s']:14.0f} {v['overhead_per_physics_step']:8.2f}x"
            f" {v['overhead_per_physics_step_best']:6.2f}x"
        )
    return "\n".join(lines)
