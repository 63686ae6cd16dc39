"""Reinforcement learning on ValveTurn-v1: SB3 training (with demonstrations) and seeded evaluation.

:func:`train` runs rl-zoo3-style hyperparameters (behaviour cloning on expert demonstrations
first when asked) with an ``EvalCallback`` learning curve; :func:`evaluate` plays seeded episodes
of any agent: a callable, the scripted expert, the shipped agent, an agent card or an SB3 ``.zip``
(both read without unpickling, :mod:`uvms_gym.policies.agent` and :mod:`uvms_gym.policies.sb3`).
"""

from __future__ import annotations

import io
import json
import resource
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from ..errors import UserInputError
from ..fileio import MAX_RESULTS_BYTES, atomic_open, atomic_write, read_bytes
from ..policies.agent import RL_ALGOS, NumpyAgent, check_env_id
from ..policies.sb3 import load_sb3_agent
from .expert import collect_demos, make_expert
from .policy import behaviour_clone, make_model, read_hyperparams

__all__ = [
    "RL_ALGOS",
    "load_rl_hyperparams",
    "train",
    "evaluate",
    "evaluate_model",
    "make_env",
    "cpu_seconds",
]


# ------------------------------------------------------------------------------ hyperparameters
def load_rl_hyperparams(algo: str, env_id: str, path: str | Path | None = None) -> dict:
    """Settings for ``env_id`` from a YAML file in rl-zoo3's layout (env id -> settings)."""
    if algo not in RL_ALGOS:
        raise UserInputError(f"algo: expected one of {RL_ALGOS}, got {algo!r}")
    return read_hyperparams(path, f"valveturn_{algo}.yml", env_id)


# ------------------------------------------------------------------------------------ train
def _behaviour_clone(model, algo: str, obs, acts, bc: dict, seed: int) -> float:
    """MSE of the deterministic actor to the expert's actions; returns the final epoch's loss."""
    losses = behaviour_clone(
        model,
        algo,
        obs,
        acts,
        int(bc.get("epochs", 50)),
        int(bc.get("batch_size", 256)),
        float(bc.get("learning_rate", 1e-3)),
        seed,
    )
    return losses[-1] if losses else float("nan")


def _fill_replay_buffer(model, demos: dict, n_envs: int) -> int:
    """Expert transitions into an off-policy buffer, n_envs at a time (its layout); returns how many."""
    buf, n = model.replay_buffer, len(demos["obs"]) // n_envs * n_envs
    for i in range(0, n, n_envs):
        sl = slice(i, i + n_envs)
        buf.add(
            demos["obs"][sl],
            demos["next_obs"][sl],
            demos["action"][sl],
            demos["reward"][sl],
            demos["done"][sl],
            [{} for _ in range(n_envs)],
        )
    return n


def make_env(env_id: str, **env_kwargs):
    """``gymnasium.make`` after registering the ids: picklable for SubprocVecEnv workers (forkserver / spawn)."""
    import gymnasium as gym

    import uvms_gym.envs  # noqa: F401

    return gym.make(env_id, **env_kwargs)


def _progress_callback(total: int):
    """A plain tqdm bar (SB3's own needs ``rich``, which the package does not require)."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class _Bar(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, unit="step", mininterval=2.0)

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return _Bar()


def _critic_warmup_callback(steps: int):
    """PPO: the actor (policy net, action net, log std) frozen for the updates of the first ``steps`` env steps.

    A cloned actor with an untrained critic gets noise for advantages; the first updates then undo
    the clone. With the actor frozen, those updates fit only the value function to the clone's returns.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class _FreezeActor(BaseCallback):
        def _set(self, flag: bool) -> None:
            pol = self.model.policy
            for mod in (pol.mlp_extractor.policy_net, pol.action_net):
                for prm in mod.parameters():
                    prm.requires_grad_(flag)
            pol.log_std.requires_grad_(flag)
            self.frozen = not flag

        def _on_training_start(self) -> None:
            self._set(False)

        def _on_rollout_end(self) -> None:  # before the update of this rollout
            if self.frozen and self.num_timesteps >= steps:
                self._set(True)

        def _on_step(self) -> bool:
            return True

        def _on_training_end(self) -> None:
            self._set(True)

    return _FreezeActor()


def evaluate_model(model, env_id: str, episodes: int, seed: int, env_kwargs: dict) -> dict:
    return evaluate(lambda obs: model.predict(obs, deterministic=True)[0], env_id, episodes, seed, env_kwargs)


def cpu_seconds() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def train(
    env_id: str,
    algo: str,
    steps: int,
    seed: int,
    out: str | Path,
    n_envs: int = 1,
    demos: int = 0,
    hyperparams: str | Path | None = None,
    env_kwargs: dict | None = None,
    eval_freq: int = 5000,
    eval_episodes: int = 10,
    checkpoint_freq: int = 50_000,
    progress_bar: bool = True,
) -> dict:
    """Train ``algo`` on ``env_id`` for ``steps`` env steps; writes ``out``/model.zip and summary.json.

    ``model.zip`` is the policy after the last step; ``best_model.zip`` (``EvalCallback``'s) the
    policy at the evaluation with the best mean return so far, written only when an evaluation
    runs (every ``eval_freq`` env steps: none if ``steps`` < ``eval_freq``); ``summary["saved"]``
    lists the model files written. The learning curve (``summary["curve"]``: steps, success_rate, mean_return) starts with an
    evaluation before RL (after behaviour cloning when ``demos`` > 0) and adds one every
    ``eval_freq`` env steps (``EvalCallback``, ``eval_episodes`` held-out seeds from 10_000 + seed).
    """
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    import uvms_gym.envs  # noqa: F401  (registers the ids in this process; workers import it through the entry point)

    for name, value, low in (
        ("seed", seed, 0),
        ("steps", steps, 1),
        ("n_envs", n_envs, 1),
        ("demos", demos, 0),
        ("eval_freq", eval_freq, 1),
    ):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise UserInputError(f"{name}: expected an integer >= {low}, got {value!r}")
    hp = load_rl_hyperparams(algo, env_id, hyperparams)
    env_kwargs = dict(env_kwargs or {})
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0, c0 = time.perf_counter(), cpu_seconds()
    try:
        import tensorboard  # noqa: F401

        log_dir = str(out / "tb")
    except ImportError:
        log_dir = None
    vec_cls = SubprocVecEnv if n_envs > 1 else DummyVecEnv
    venv = make_vec_env(
        partial(make_env, env_id),
        n_envs=n_envs,
        seed=seed,
        env_kwargs=env_kwargs,
        vec_env_cls=vec_cls,
        monitor_kwargs={"info_keywords": ("is_success",)},
    )
    eval_seed = 10_000 + seed
    # The same VecEnv class as training's (EvalCallback warns otherwise); one worker.
    eval_env = make_vec_env(
        partial(make_env, env_id), n_envs=1, seed=eval_seed, env_kwargs=env_kwargs, vec_env_cls=vec_cls
    )
    model = make_model(algo, venv, hp, seed, log_dir)

    bc_loss, n_buffer, demo_success = None, 0, None
    if demos:
        data = collect_demos(env_id, demos, 20_000 + seed, env_kwargs)
        demo_success = float(data["success"].mean())
        bc_loss = _behaviour_clone(model, algo, data["obs"], data["action"], hp.get("bc", {}), seed)
        if algo in ("sac", "td3"):
            n_buffer = _fill_replay_buffer(model, data, n_envs)
        _save_model(model, out / "bc_model.zip")  # the policy before any RL step (curve point 0)
    curve = []
    first = evaluate_model(model, env_id, eval_episodes, eval_seed, env_kwargs)
    curve.append({"steps": 0, "success_rate": first["success_rate"], "mean_return": first["mean_return"]})

    callbacks = [
        EvalCallback(
            eval_env,
            n_eval_episodes=eval_episodes,
            eval_freq=max(1, eval_freq // n_envs),
            best_model_save_path=str(out),
            log_path=str(out),
            deterministic=True,
            verbose=0,
        ),
        CheckpointCallback(
            save_freq=max(1, checkpoint_freq // n_envs), save_path=str(out / "checkpoints"), name_prefix=algo
        ),
    ]
    if algo == "ppo" and demos and int(hp.get("vf_warmup_steps", 0)) > 0:
        callbacks.append(_critic_warmup_callback(int(hp["vf_warmup_steps"])))
    if progress_bar:
        callbacks.append(_progress_callback(steps))
    model.learn(total_timesteps=steps, callback=CallbackList(callbacks))
    _save_model(model, out / "model.zip")
    venv.close()
    eval_env.close()

    evals = out / "evaluations.npz"
    if evals.is_file():
        with np.load(io.BytesIO(read_bytes(evals, MAX_RESULTS_BYTES, "evaluations")), allow_pickle=False) as ev:
            succ = ev["successes"] if "successes" in ev.files and len(ev["successes"]) else None
            for i, (t, res) in enumerate(zip(ev["timesteps"], ev["results"], strict=True)):
                rate = float(np.mean(succ[i])) if succ is not None else None
                curve.append({"steps": int(t), "success_rate": rate, "mean_return": float(np.mean(res))})
    best = max(curve, key=lambda c: (c["success_rate"] or 0.0, c["mean_return"]))
    summary = {
        "env": env_id,
        "env_kwargs": env_kwargs,
        "algo": algo,
        "seed": seed,
        "steps": steps,
        "n_envs": n_envs,
        "from_scratch": demos == 0,
        "demos": demos,
        "demo_success_rate": demo_success,
        "bc_final_mse": bc_loss,
        "demo_transitions_in_buffer": n_buffer,
        "hyperparams": hp,
        "wall_time_s": round(time.perf_counter() - t0, 2),
        "cpu_time_s": round(cpu_seconds() - c0, 2),
        "curve": curve,
        "best": best,
        "saved": {
            name: str(out / f"{name}.zip")
            for name in ("model", "best_model", "bc_model")
            if (out / f"{name}.zip").is_file()
        },
    }
    atomic_write(out / "summary.json", json.dumps(summary, indent=1))
    return summary


def _save_model(model, path: Path) -> None:
    """``model.save`` through an atomic write: a crash leaves the previous file, never half a zip."""
    with atomic_open(path, "wb") as fh:
        model.save(fh)


# ------------------------------------------------------------------------------- evaluation


def evaluate(
    agent,
    env_id: str = "uvms_gym/ValveTurn-v1",
    episodes: int = 100,
    seed: int = 0,
    env_kwargs=None,
    progress: Callable[[dict], None] | None = None,
) -> dict:
    """Seeded episodes (seeds ``seed`` .. ``seed + episodes - 1``, registration TimeLimit): success rate and returns.

    ``agent``: a callable ``obs -> action``; ``"expert"``; ``"shipped"``; a path to an agent card
    (``.json``: numpy weights, validated and hashed) or to an SB3 ``.zip`` (read without
    unpickling by :func:`load_sb3_agent`). An agent whose input or output size differs from the
    env's is refused before the first episode. ``progress(row)`` is called after each episode.

    Raises:
        UserInputError: an unknown ``env``, a negative or non-integer ``seed`` or ``episodes``, or a bad
            agent file (:class:`PolicyLoadError`, naming the file and the field).
    """
    import gymnasium as gym

    import uvms_gym.envs  # noqa: F401

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise UserInputError(f"episodes: expected a positive integer, got {episodes!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise UserInputError(f"seed: expected a non-negative integer, got {seed!r}")
    seed = int(seed)
    check_env_id(env_id)
    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        policy = _resolve_agent(agent, env)
    except BaseException:
        env.close()
        raise
    rows = []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        total, length = 0.0, 0
        while True:
            obs, r, term, trunc, info = env.step(np.asarray(policy(obs), dtype=np.float32))
            total, length = total + float(r), length + 1
            if term or trunc:
                break
        rows.append(
            {
                "seed": seed + i,
                "return": total,
                "length": length,
                "success": bool(info.get("is_success", info.get("success", False))),
                "collision": bool(info["collision"]),
                "out_of_workspace": bool(info["out_of_workspace"]),
            }
        )
        if progress is not None:
            progress(rows[-1])
    env.close()
    return {
        "env": env_id,
        "episodes_n": episodes,
        "seed": seed,
        "success_rate": sum(r["success"] for r in rows) / episodes,
        "mean_return": float(np.mean([r["return"] for r in rows])),
        "episodes": rows,
    }


def _resolve_agent(agent, env):
    if callable(agent):
        return agent
    if agent == "expert":
        return make_expert(env)
    if agent == "shipped":
        return NumpyAgent.load("shipped", env=env)
    if not isinstance(agent, (str, Path)):
        raise UserInputError(
            f"agent: expected 'shipped', 'expert', an agent card (.json) or an SB3 .zip, got {agent!r}"
        )
    path = Path(agent)
    if not path.exists():
        raise UserInputError(
            f"agent: {str(agent)!r} does not exist (expected 'shipped', 'expert', an agent card (.json) "
            "or an SB3 .zip file)"
        )
    if path.suffix == ".json":
        return NumpyAgent.load(path, env=env)
    if path.suffix == ".zip":
        model = load_sb3_agent(path, env)
        return lambda obs: model.predict(obs, deterministic=True)[0]
    raise UserInputError(f"agent: expected 'shipped', 'expert', an agent card (.json) or an SB3 .zip, got {agent!r}")
