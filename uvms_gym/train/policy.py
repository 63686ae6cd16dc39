"""Train the warm-start policy: behaviour cloning on expert optima, then SB3 RL on HoverConfig-v1.

The actor is an SB3 policy (TD3, SAC or PPO) on CPU. Behaviour cloning fits its deterministic
action to the expert optima's actions; RL fine-tuning then maximises the env's reward (the exact
wrench margin minus penalties), starting with the expert transitions in the replay buffer so the
critic does not lead a good actor astray. Both the cloned and the fine-tuned actors are checked by
solving held-out tasks from their starts, and the better one is exported (numpy ``.npz`` + card).
"""

from __future__ import annotations

import hashlib
import math
import platform
import time
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import UserInputError
from ..fileio import MAX_CONFIG_BYTES, MAX_DATASET_BYTES, atomic_open, read_bytes, read_text
from ..policies.agent import export_actor
from ..policies.nearest import NearestNeighbourStart
from ..policies.warm_start import WarmStart, spec_record
from ..provenance import package_commit
from ..scene import VALVE_PANEL, Scene, get_scene, scene_from_dict
from ..spec import DEFAULT_SPEC, UVMSSpec, load_spec, spec_hash
from ..tasks import TaskDistribution, get_distribution, parse_tasks
from .store import DatasetError, load_dataset

__all__ = ["ALGOS", "load_hyperparams", "expert_arrays", "train_policy", "behaviour_clone", "make_model"]

ALGOS = ("td3", "sac", "ppo")
ENV_ID = "uvms_gym/HoverConfig-v1"


def read_hyperparams(path: str | Path | None, shipped: str, env_id: str) -> dict:
    """The settings of ``env_id`` in a YAML file in rl-zoo3's layout (env id -> settings): ``path``,
    or the package's ``train/hyperparams/<shipped>`` when ``path`` is None.

    Raises:
        UserInputError: the file is not YAML (``yaml.safe_load``: no tags that build objects), or
            has no mapping of settings for ``env_id``.
    """
    import yaml

    if path:
        text, source = read_text(path, MAX_CONFIG_BYTES, "hyperparameters"), f"hyperparameters '{path}'"
    else:
        text = (resources.files("uvms_gym") / "train" / "hyperparams" / shipped).read_text(encoding="utf-8")
        source = f"hyperparameters '{shipped}'"
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise UserInputError(f"{source}: not valid YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(data, dict) or env_id not in data:
        have = sorted(map(str, data)) if isinstance(data, dict) else []
        raise UserInputError(f"{source}: no entry for env '{env_id}' (have {have})")
    if not isinstance(data[env_id], dict):
        raise UserInputError(f"{source}: {env_id}: expected a mapping of settings")
    return dict(data[env_id])


def load_hyperparams(algo: str, path: str | Path | None = None) -> dict:
    """Hyperparameters for ``algo`` from a YAML file in rl-zoo3's layout (env id -> settings)."""
    if algo not in ALGOS:
        raise UserInputError(f"algo: expected one of {ALGOS}, got {algo!r}")
    return read_hyperparams(path, f"{algo}.yml", ENV_ID)


def expert_arrays(rows: list[dict], env) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(observations, actions, rewards) of the expert optima, through the env's own encoding."""
    tasks = parse_tasks([r["task"] for r in rows])
    obs, acts, rewards = [], [], []
    for row, task in zip(rows, tasks, strict=True):
        o, _ = env.reset(options={"task": task})
        a = env.action_from_configuration(row["eta"], row["q"])
        r, _ = env.evaluate(a)
        obs.append(o)
        acts.append(a)
        rewards.append(r)
    return np.array(obs, np.float32), np.array(acts, np.float32), np.array(rewards, np.float32)


def _deterministic(model, algo: str, obs_t):
    if algo == "td3":
        return model.actor(obs_t)
    if algo == "sac":
        return model.actor(obs_t, deterministic=True)
    latent = model.policy.mlp_extractor.forward_actor(
        model.policy.extract_features(obs_t, model.policy.pi_features_extractor)
    )
    return model.policy.action_net(latent).clamp(-1.0, 1.0)


def bc_epochs(n_rows: int, epochs: int, batch_size: int, min_updates: int) -> int:
    """Epochs of behaviour cloning: ``epochs``, or more where a small dataset would give the actor
    fewer than ``min_updates`` Adam steps (200 rows in one 256-row batch: 300 epochs are 300 steps,
    too few to fit the actor; the same budget in updates serves any dataset size)."""
    batches = max(1, math.ceil(n_rows / max(1, batch_size)))
    return max(epochs, math.ceil(min_updates / batches))


def behaviour_clone(model, algo, obs, acts, epochs, batch_size, lr, seed) -> list[float]:
    """Fit the SB3 actor's deterministic action to ``acts`` (MSE, Adam); the per-epoch losses."""
    import torch

    params = model.actor.parameters() if algo in ("td3", "sac") else model.policy.parameters()
    opt = torch.optim.Adam(params, lr=lr)
    gen = torch.Generator().manual_seed(seed)
    X, Y = torch.as_tensor(obs), torch.as_tensor(acts)
    losses = []
    for _ in range(epochs):
        perm = torch.randperm(len(X), generator=gen)
        total = 0.0
        for i in range(0, len(X), batch_size):
            idx = perm[i : i + batch_size]
            loss = torch.mean((_deterministic(model, algo, X[idx]) - Y[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        losses.append(total / len(X))
    if algo == "td3":
        model.actor_target.load_state_dict(model.actor.state_dict())
    return losses


def make_model(algo: str, env, hp: dict, seed: int, log_dir: str | None):
    """An SB3 model from rl-zoo3-style hyperparameters (``bc``, ``noise_*`` and ``vf_warmup_steps`` are ours)."""
    import torch.nn as nn
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.noise import NormalActionNoise

    extensions = ("n_timesteps", "policy", "bc", "noise_type", "noise_std", "vf_warmup_steps")
    kwargs = {k: v for k, v in hp.items() if k not in extensions}
    if algo == "td3":
        n = env.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n), float(hp.get("noise_std", 0.1)) * np.ones(n))
    # ReLU everywhere (SB3's default for TD3/SAC): the exported numpy actor (export_actor) assumes it.
    kwargs["policy_kwargs"] = dict(kwargs.get("policy_kwargs", {}), activation_fn=nn.ReLU)
    cls = {"td3": TD3, "sac": SAC, "ppo": PPO}[algo]
    return cls(
        hp.get("policy", "MlpPolicy"), env, seed=seed, device="cpu", tensorboard_log=log_dir, verbose=0, **kwargs
    )


def _validate(policy: WarmStart, rows: list[dict], problem) -> dict:
    """Solve held-out tasks from the policy's starts: verified success and iterations."""
    tasks = parse_tasks([r["task"] for r in rows])
    ok, its, gaps = [], [], []
    for row, task in zip(rows, tasks, strict=True):
        sol = problem.solve(
            task.pose,
            start=policy.start(problem, task),
            w=task.w,
            force_axis=task.force_axis,
            moment_axis=task.moment_axis,
        )
        ok.append(sol.success)
        its.append(sol.iterations)
        if sol.success:
            best = row.get("best_objective", row["objective"])  # relabelled rows keep the best known
            gaps.append((best - sol.objective) / max(best, 1e-9))
    return {
        "tasks": len(rows),
        "success_rate": float(np.mean(ok)),
        "median_iterations": float(np.median(its)),
        "within_1pct_of_expert": float(np.mean([g <= 0.01 for g in gaps]) * np.mean(ok)) if gaps else 0.0,
    }


def train_policy(
    algo: str = "td3",
    steps: int | None = None,
    bc_data: str | Path | None = None,
    out: str | Path = "out/policy",
    seed: int = 0,
    hyperparams: str | Path | None = None,
    validation_fraction: float = 0.1,
    progress: bool = True,
    spec: str | Path | UVMSSpec = DEFAULT_SPEC,
    distribution: str | Path | TaskDistribution | None = None,
    scene: str | Path | Scene | None = None,
) -> dict:
    """Train, validate, export. Returns the card of the exported policy (also written to ``out``).

    The env is HoverConfig-v1 on ``spec``, ``scene`` and ``distribution`` (observations normalised to
    its box); the card records all three, so the policy is only ever used for that spec. Unset
    ``distribution`` / ``scene`` default to the ones ``bc_data`` was made with (else the defaults).
    ``steps=0``: behaviour cloning only.

    Raises:
        DatasetError: ``bc_data`` was made for another spec, distribution or scene than given.
        UserInputError: a bad argument (named).
    """
    import gymnasium as gym
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.monitor import Monitor

    import uvms_gym  # noqa: F401  (registers the env)

    t_cpu, t_wall = time.process_time(), time.perf_counter()
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    hp = load_hyperparams(algo, hyperparams)
    steps = hp.get("n_timesteps", 20000) if steps is None else steps
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise UserInputError(f"steps: expected a non-negative integer (0: behaviour cloning only), got {steps!r}")
    spec_obj = spec if isinstance(spec, UVMSSpec) else load_spec(spec)
    rows = load_dataset(bc_data) if bc_data else []
    made = rows[0]["settings"] if rows else {}
    dist, scene_obj = _platform(spec_obj, distribution, scene, made, bc_data)
    env_kwargs = {"spec": spec_obj, "scene": scene_obj, "distribution": dist}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = Monitor(gym.make(ENV_ID, **env_kwargs))
    base_env = env.unwrapped
    try:
        import tensorboard  # noqa: F401

        log_dir = str(out / "tb")
    except ImportError:
        log_dir = None
    model = make_model(algo, env, hp, seed, log_dir)

    card: dict = {
        "env": ENV_ID,
        "env_kwargs": {},
        "spec": spec_record(spec_obj),
        "scene": scene_obj.to_dict(),
        "distribution": dist.to_dict(),
        "inputs": {
            "name": "HoverConfig-v0 observation",
            "size": int(env.observation_space.shape[0]),
            "layout": "EE position normalised by the distribution's box (3), R_d columns 1-2 (6), w (1), force axis (3), moment axis (3)",
        },
        "outputs": {
            "name": "HoverConfig-v0 action",
            "size": int(env.action_space.shape[0]),
            "layout": "vehicle yaw - EE yaw over pi (1), joint angles scaled to their limits (n); all in [-1, 1]",
        },
        "normalisation": {
            "obs_mean": [0.0] * env.observation_space.shape[0],
            "obs_std": [1.0] * env.observation_space.shape[0],
        },
        "training": {"algo": algo, "rl_steps": steps, "seed": seed, "hyperparams": hp, "commit": package_commit()},
        "metrics": {},
    }
    val_rows: list[dict] = []
    memory = None
    if bc_data:
        n_val = max(1, int(validation_fraction * len(rows)))
        train_rows, val_rows = rows[:-n_val], rows[-n_val:]
        obs, acts, rewards = expert_arrays(train_rows, base_env)
        bc = hp.get("bc", {})
        losses = behaviour_clone(
            model,
            algo,
            obs,
            acts,
            bc_epochs(
                len(obs), int(bc.get("epochs", 300)), int(bc.get("batch_size", 256)), int(bc.get("min_updates", 3000))
            ),
            int(bc.get("batch_size", 256)),
            float(bc.get("learning_rate", 1e-3)),
            seed,
        )
        vobs, vacts, _ = expert_arrays(val_rows, base_env)
        with torch.no_grad():
            val_mse = float(
                torch.mean((_deterministic(model, algo, torch.as_tensor(vobs)) - torch.as_tensor(vacts)) ** 2)
            )
        data_path = Path(bc_data)
        card["training"]["bc_data"] = {
            "file": data_path.name,
            "sha256": hashlib.sha256(read_bytes(data_path, MAX_DATASET_BYTES, "dataset")).hexdigest(),
            "tasks_train": len(train_rows),
            "tasks_validation": len(val_rows),
            "settings": rows[0]["settings"] if rows else None,  # what produced the data (spec hash, seed, n, ...)
        }
        card["metrics"]["bc_train_mse"] = losses[-1]
        card["metrics"]["bc_validation_mse"] = val_mse
        if hasattr(model, "replay_buffer"):  # expert transitions first: the critic starts from good data
            for o, a, r in zip(obs, acts, rewards, strict=True):
                model.replay_buffer.add(o[None], o[None], a[None], np.array([r]), np.array([True]), [{}])
        memory = NearestNeighbourStart(obs, acts, card=card)

    weights_bc, act, outfn = export_actor(model, algo)
    candidates = {
        "bc" if bc_data else "init": WarmStart(weights_bc, dict(card, architecture=_arch(weights_bc, act, outfn)))
    }

    if steps > 0:
        from tqdm import tqdm

        class _Bar(BaseCallback):
            def _on_training_start(self):
                self.bar = tqdm(total=steps, unit="step", disable=not progress, desc=f"{algo} fine-tuning")

            def _on_step(self):
                self.bar.update(1)
                return True

            def _on_training_end(self):
                self.bar.close()

        eval_env = Monitor(gym.make(ENV_ID, **env_kwargs))
        callbacks = CallbackList(
            [
                _Bar(),
                EvalCallback(
                    eval_env, n_eval_episodes=50, eval_freq=max(1, steps // 5), log_path=str(out / "eval"), verbose=0
                ),
                CheckpointCallback(save_freq=max(1, steps // 2), save_path=str(out / "checkpoints"), name_prefix=algo),
            ]
        )
        model.learn(total_timesteps=steps, callback=callbacks)
        weights_rl, act, outfn = export_actor(model, algo)
        candidates["bc+rl" if bc_data else "rl"] = WarmStart(
            weights_rl, dict(card, architecture=_arch(weights_rl, act, outfn))
        )
        with atomic_open(out / f"{algo}_sb3.zip", "wb") as fh:  # (SB3's own name for the path without .zip)
            model.save(fh)

    scores = {}
    if val_rows:
        problem = base_env.problem
        for name, pol in candidates.items():
            scores[name] = _validate(pol, val_rows, problem)
        chosen = max(
            candidates,
            key=lambda k: (
                scores[k]["success_rate"],
                scores[k]["within_1pct_of_expert"],
                -scores[k]["median_iterations"],
            ),
        )
    else:
        chosen = list(candidates)[-1]
    policy = candidates[chosen]
    policy.card["metrics"] |= {"validation": scores, "selected": chosen, "inference_s_median": policy.inference_time()}
    policy.card["training"] |= {
        "cpu_time_s": time.process_time() - t_cpu,
        "wall_time_s": time.perf_counter() - t_wall,
        "machine": f"{platform.machine()}, torch {torch.__version__}, torch threads 1",
    }
    if memory is not None:
        memory.save(out / "expert_memory.npz")
        policy.card["expert_memory"] = {
            "file": "expert_memory.npz",
            "sha256": hashlib.sha256(read_bytes(out / "expert_memory.npz", MAX_DATASET_BYTES, "memory")).hexdigest(),
        }
        policy.card["metrics"]["memory_bytes"] = {
            "policy": int(sum(W.size + b.size for W, b in policy.weights) * 4),
            "nearest": memory.nbytes,
        }
    policy.save(out / "warm_start")  # the card records the weights' SHA-256 and its own (card_sha256)
    return policy.card


def _platform(spec: UVMSSpec, distribution, scene, made: dict, bc_data) -> tuple[TaskDistribution, Scene]:
    """The distribution and scene to train on, checked against what ``bc_data`` was made with
    (``made``: its settings): labels of another platform, box or scene would teach the wrong map."""
    if made and made.get("spec_hash") != spec_hash(spec):
        raise DatasetError(
            f"train: {bc_data} was made for spec {made.get('spec')!r} (spec_hash {str(made.get('spec_hash'))[:12]}), "
            f"not for spec {spec.name!r} ({spec_hash(spec)[:12]}): pass the spec it was made with (--spec)"
        )
    made_dist = get_distribution(made["distribution"]) if made else None
    dist = get_distribution(distribution) if distribution is not None else made_dist or get_distribution("default")
    if made_dist is not None and dist != made_dist:
        raise DatasetError(
            f"train: {bc_data} was made with distribution {made_dist.name!r}, not {dist.name!r} "
            f"(another task box or weights): pass the distribution it was made with (--distribution)"
        )
    made_scene = (scene_from_dict(made["scene"]) if "scene" in made else VALVE_PANEL) if made else None
    scene_obj = get_scene(scene) if scene is not None else made_scene or VALVE_PANEL
    if scene_obj is None:
        raise UserInputError("scene: expected a scene name, a TOML file or a Scene, got None")
    if made_scene is not None and scene_obj != made_scene:
        raise DatasetError(
            f"train: {bc_data} was made in scene {made_scene.name!r}, not {scene_obj.name!r} "
            "(other fields): pass the scene it was made with (--scene)"
        )
    return dist, scene_obj


def _arch(weights, act, out) -> dict:
    sizes = [weights[0][0].shape[1]] + [W.shape[0] for W, _ in weights]
    return {"layers": sizes, "activation": act, "output": out}
