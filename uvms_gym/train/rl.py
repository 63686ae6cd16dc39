"""Reinforcement learning on ValveTurn-v1: the scripted expert, SB3 training, evaluation and pickle-free export.

* :class:`SetpointExpert`: the documented expert interface (``expert(obs) -> action`` in the
  env's action space, built from the env's static parameters, reading nothing but the
  observation), implemented for ValveTurn-v1's set-point mode. That a policy of the observation
  alone succeeds is the v1 observation's Markov property in practice.
* Agent files are read without unpickling: an agent card (:class:`NumpyAgent`, the recommended
  format) is validated field by field and hashed; an SB3 ``.zip`` (:func:`load_sb3_agent`) is read
  as JSON and a ``weights_only`` tensor state dict, and its model rebuilt from known settings, so a
  crafted file can at worst be refused, never run code.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import re
import resource
import time
import zipfile
import zlib
from functools import partial
from importlib import resources
from pathlib import Path

import numpy as np

from ..fileio import MAX_CONFIG_BYTES, MAX_RESULTS_BYTES, atomic_open, atomic_write, read_bytes, read_text
from ..policies.warm_start import (
    MAX_LAYERS,
    MAX_NPZ_BYTES,
    MAX_WIDTH,
    PolicyLoadError,
    _is_int,
    _is_number,
    _read_bounded,
    card_sha256,
    check_activations,
    check_card_fields,
    check_file_name,
    check_layers,
    parse_card_json,
    read_npz,
)
from .policy import _make_model, behaviour_clone

__all__ = [
    "RL_ALGOS",
    "SetpointExpert",
    "make_expert",
    "load_rl_hyperparams",
    "collect_demos",
    "train",
    "evaluate",
    "export_agent",
    "load_sb3_agent",
    "validate_agent_card",
    "NumpyAgent",
    "SHIPPED_AGENT",
    "baselines",
    "ship_agent",
    "select_best",
]

RL_ALGOS = ("ppo", "sac", "td3")
CARD_FORMAT = "uvms_gym.rl_agent/1"
SHIPPED_AGENT = "valveturn_v1"  # uvms_gym/data/policies/<name>.json + .npz


class SetpointExpert:
    """Reach, grasp, turn from the ValveTurn-v1 set-point observation alone (layout in ``ValveTurnV1Env``).

    Not grasped: move the position set-point to vehicle + (handle - EE), the EE then lands on the
    handle; grasped: hold the position and lead the last joint's set-point ``turn_margin`` rad
    past the remaining valve-angle error (the gripper's last joint turns the valve, in the
    direction given by its axis against the valve's hinge at the start configuration: +1 on the
    Girona500, -1 on the BlueROV2's Alpha 5). The yaw set-point is pulled back to the current
    yaw. Any n joints.
    """

    def __init__(self, env, turn_margin: float = 0.1):
        u = env.unwrapped
        if getattr(u, "control", None) != "setpoint" or getattr(getattr(u, "task", None), "version", 0) < 1:
            raise ValueError("env: the expert needs ValveTurn-v1 in set-point mode (the set-point offset is observed)")
        n = u.n
        self.n, self.step = n, u.controller.step_size.copy()
        self.q_range = u.task.q_hi - u.task.q_lo
        self.sp_scale = np.array([u.task.SP_POS_SCALE] * 3 + [u.task.SP_YAW_SCALE])
        self.i_he = 15 + 2 * n  # handle minus EE; then valve sin, cos, rate, angle error, grasp flag
        self.i_sp = self.i_he + 8  # set-point offset (4 + n)
        self.turn_margin = float(turn_margin)
        self.turn_sign = _turn_sign(u)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)
        n, i_he, i_sp = self.n, self.i_he, self.i_sp
        a = np.zeros(4 + n)
        off = obs[i_sp : i_sp + 4] * self.sp_scale
        off_q = obs[i_sp + 4 : i_sp + 4 + n] * self.q_range
        if obs[i_he + 7] < 0.5:
            a[:3] = (obs[i_he : i_he + 3] - off[:3]) / self.step[:3]
        else:
            e = obs[i_he + 6] * math.pi
            a[:3] = -off[:3] / self.step[:3]
            lead = self.turn_sign * (e + math.copysign(self.turn_margin, e))
            a[3 + n] = (lead - off_q[-1]) / self.step[3 + n]
        a[3] = -off[3] / self.step[3]
        return np.clip(a, -1.0, 1.0).astype(np.float32)


def _turn_sign(env) -> float:
    """+1 when turning the last joint positively turns the valve positively (axes aligned at the
    task's start configuration), else -1."""
    import mujoco

    sim, task = env.sim, env.task
    m = sim.model
    d = mujoco.MjData(m)  # a scratch copy: the env's own state is not touched
    d.qpos[:] = sim.data.qpos
    d.qpos[sim.qpos_joints] = task.start_q
    yaw = task.start_eta[5]  # level at the start yaw; only the axes' directions matter
    d.qpos[sim.qpos_vehicle + 3 : sim.qpos_vehicle + 7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    mujoco.mj_kinematics(m, d)
    last = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"joint{env.n}")
    valve = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "valve")
    return 1.0 if float(d.xaxis[last] @ d.xaxis[valve]) >= 0.0 else -1.0


def make_expert(env) -> SetpointExpert:
    """The closed-loop expert for ``env`` (raises ValueError naming ``env`` when there is none for it)."""
    return SetpointExpert(env)


# ------------------------------------------------------------------------------ hyperparameters
def load_rl_hyperparams(algo: str, env_id: str, path: str | Path | None = None) -> dict:
    """Settings for ``env_id`` from a YAML file in rl-zoo3's layout (env id -> settings)."""
    import yaml

    if algo not in RL_ALGOS:
        raise ValueError(f"algo: expected one of {RL_ALGOS}, got {algo!r}")
    if path:
        text = read_text(path, MAX_CONFIG_BYTES, "hyperparameters")
    else:
        text = (resources.files("uvms_gym") / "train" / "hyperparams" / f"valveturn_{algo}.yml").read_text("utf-8")
    data = yaml.safe_load(text)
    if not isinstance(data, dict) or env_id not in data:
        raise ValueError(f"hyperparameters: no entry for env '{env_id}' (have {sorted(data or {})})")
    return dict(data[env_id])


# ---------------------------------------------------------------------------------- demos
def collect_demos(env_id: str, episodes: int, seed: int, env_kwargs: dict | None = None) -> dict[str, np.ndarray]:
    """``episodes`` expert episodes (seeds ``seed``, ``seed + 1``, ...): transitions and per-episode success."""
    import gymnasium as gym

    env = gym.make(env_id, **(env_kwargs or {}))
    expert = make_expert(env)
    cols: dict[str, list] = {k: [] for k in ("obs", "action", "reward", "next_obs", "done")}
    successes = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        while True:
            a = expert(obs)
            nxt, r, term, trunc, info = env.step(a)
            for k, v in zip(cols, (obs, a, r, nxt, term), strict=True):
                cols[k].append(v)
            obs = nxt
            if term or trunc:
                successes.append(bool(info["is_success"]))
                break
    env.close()
    out = {k: np.asarray(v, dtype=np.float32) for k, v in cols.items()}
    out["success"] = np.asarray(successes)
    return out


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


def _make_env(env_id: str, **env_kwargs):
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


def _evaluate_model(model, env_id: str, episodes: int, seed: int, env_kwargs: dict) -> dict:
    return evaluate(lambda obs: model.predict(obs, deterministic=True)[0], env_id, episodes, seed, env_kwargs)


def _cpu_seconds() -> float:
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
    """Train ``algo`` on ``env_id`` for ``steps`` env steps; writes ``out``/model.zip, best_model.zip, agent card, summary.json.

    The learning curve (``summary["curve"]``: steps, success_rate, mean_return) starts with an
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
            raise ValueError(f"{name}: expected an integer >= {low}, got {value!r}")
    hp = load_rl_hyperparams(algo, env_id, hyperparams)
    env_kwargs = dict(env_kwargs or {})
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0, c0 = time.perf_counter(), _cpu_seconds()
    try:
        import tensorboard  # noqa: F401

        log_dir = str(out / "tb")
    except ImportError:
        log_dir = None
    vec_cls = SubprocVecEnv if n_envs > 1 else DummyVecEnv
    venv = make_vec_env(
        partial(_make_env, env_id),
        n_envs=n_envs,
        seed=seed,
        env_kwargs=env_kwargs,
        vec_env_cls=vec_cls,
        monitor_kwargs={"info_keywords": ("is_success",)},
    )
    eval_seed = 10_000 + seed
    eval_env = make_vec_env(partial(_make_env, env_id), n_envs=1, seed=eval_seed, env_kwargs=env_kwargs)
    model = _make_model(algo, venv, hp, seed, log_dir)

    bc_loss, n_buffer, demo_success = None, 0, None
    if demos:
        data = collect_demos(env_id, demos, 20_000 + seed, env_kwargs)
        demo_success = float(data["success"].mean())
        bc_loss = _behaviour_clone(model, algo, data["obs"], data["action"], hp.get("bc", {}), seed)
        if algo in ("sac", "td3"):
            n_buffer = _fill_replay_buffer(model, data, n_envs)
        _save_model(model, out / "bc_model.zip")  # the policy before any RL step (curve point 0)
    curve = []
    first = _evaluate_model(model, env_id, eval_episodes, eval_seed, env_kwargs)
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
        "cpu_time_s": round(_cpu_seconds() - c0, 2),
        "curve": curve,
        "best": best,
    }
    atomic_write(out / "summary.json", json.dumps(summary, indent=1))
    return summary


def _save_model(model, path: Path) -> None:
    """``model.save`` through an atomic write: a crash leaves the previous file, never half a zip."""
    with atomic_open(path, "wb") as fh:
        model.save(fh)


# ------------------------------------------------------------------------------- evaluation
def _check_env_id(env_id) -> None:
    """A registered Gymnasium id, or one ValueError naming ``env`` (not gymnasium's traceback)."""
    import gymnasium as gym

    import uvms_gym.envs  # noqa: F401

    if not isinstance(env_id, str):
        raise ValueError(f"env: expected a registered environment id, got {env_id!r}")
    try:
        gym.spec(env_id)
    except gym.error.Error as exc:
        raise ValueError(f"env: unknown environment id {env_id!r} ({exc})") from None


def evaluate(agent, env_id: str = "uvms_gym/ValveTurn-v1", episodes: int = 100, seed: int = 0, env_kwargs=None) -> dict:
    """Seeded episodes (seeds ``seed`` .. ``seed + episodes - 1``, registration TimeLimit): success rate and returns.

    ``agent``: a callable ``obs -> action``; ``"expert"``; ``"shipped"``; a path to an agent card
    (``.json``: numpy weights, validated and hashed) or to an SB3 ``.zip`` (read without
    unpickling by :func:`load_sb3_agent`). An agent whose input or output size differs from the
    env's is refused before the first episode.

    Raises:
        ValueError: an unknown ``env``, a negative or non-integer ``seed`` or ``episodes``, or a bad
            agent file (:class:`PolicyLoadError`, naming the file and the field).
    """
    import gymnasium as gym

    import uvms_gym.envs  # noqa: F401

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes: expected a positive integer, got {episodes!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    seed = int(seed)
    _check_env_id(env_id)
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
        raise ValueError(f"agent: expected 'shipped', 'expert', an agent card (.json) or an SB3 .zip, got {agent!r}")
    path = Path(agent)
    if path.suffix == ".json":
        return NumpyAgent.load(path, env=env)
    if path.suffix == ".zip":
        model = load_sb3_agent(path, env)
        return lambda obs: model.predict(obs, deterministic=True)[0]
    raise ValueError(f"agent: expected 'shipped', 'expert', an agent card (.json) or an SB3 .zip, got {agent!r}")


def _box_size(space, what: str, env) -> int:
    shape = getattr(space, "shape", None)
    if not shape or len(shape) != 1:
        raise ValueError(f"env: {_env_name(env)} has a {what} space of shape {shape}, an agent needs a flat Box")
    return int(shape[0])


def _env_name(env) -> str:
    spec = getattr(env, "spec", None)
    return repr(spec.id) if spec is not None else type(env.unwrapped).__name__


def _check_sizes(path, n_in: int, n_out: int, env, field: str) -> None:
    """Refuse an agent whose input / output widths are not the env's observation / action sizes."""
    want_in = _box_size(env.observation_space, "observation", env)
    want_out = _box_size(env.action_space, "action", env)
    if n_in != want_in:
        raise PolicyLoadError(
            f"agent: {path}: {field}: the agent takes {n_in} inputs, env {_env_name(env)} gives {want_in} observations"
        )
    if n_out != want_out:
        raise PolicyLoadError(
            f"agent: {path}: {field}: the agent gives {n_out} actions, env {_env_name(env)} takes {want_out}"
        )


# ------------------------------------------------------------------------- SB3 zips, pickle-free
MAX_SB3_ZIP_BYTES = 64 << 20  # the archive (a 64x64 PPO model is ~0.1 MB)
MAX_SB3_MEMBERS = 64
MAX_SB3_DATA_BYTES = MAX_CONFIG_BYTES  # the ``data`` JSON, uncompressed
MAX_SB3_POLICY_BYTES = MAX_NPZ_BYTES  # ``policy.pth``, uncompressed
MAX_SB3_TENSORS = 256
# SB3 writes a non-JSON value as {":type:", ":serialized:" (base64 cloudpickle), readable fields};
# only the readable ``str()`` of an activation class is read, against this list.
_SB3_ACTIVATIONS = {
    "<class 'torch.nn.modules.activation.ReLU'>": "ReLU",
    "<class 'torch.nn.modules.activation.Tanh'>": "Tanh",
    "<class 'torch.nn.modules.activation.ELU'>": "ELU",
    "<class 'torch.nn.modules.activation.LeakyReLU'>": "LeakyReLU",
}
_SB3_DEFAULT_ACTIVATION = {"ppo": "Tanh", "sac": "ReLU", "td3": "ReLU"}  # SB3's defaults per algorithm
# policy_kwargs the rebuilt MlpPolicy honours (anything else cannot be reproduced without unpickling).
_SB3_POLICY_KWARGS = {
    "net_arch",  # (taken from the weights' shapes)
    "activation_fn",
    "log_std_init",  # (the weights hold log_std)
    "ortho_init",  # (initialisation only)
    "share_features_extractor",
    "normalize_images",
    "n_critics",  # (taken from the weights)
    "use_sde",
    "squash_output",
    "optimizer_class",  # (training only)
    "optimizer_kwargs",
    "features_extractor_class",
    "features_extractor_kwargs",
}
_FLATTEN = "<class 'stable_baselines3.common.torch_layers.FlattenExtractor'>"


def _sb3_members(path: Path) -> dict[str, bytes]:
    """``data`` and ``policy.pth`` of an SB3 zip, each size-capped before it is decompressed."""

    def bad(msg: str) -> PolicyLoadError:
        return PolicyLoadError(f"agent: {path}: {msg}")

    raw = read_bytes(path, MAX_SB3_ZIP_BYTES, "agent", PolicyLoadError)
    caps = {"data": MAX_SB3_DATA_BYTES, "policy.pth": MAX_SB3_POLICY_BYTES}
    try:
        archive = zipfile.ZipFile(io.BytesIO(raw))
    except (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, EOFError, OSError, ValueError) as exc:
        raise bad(f"not an SB3 model (zip) archive ({exc})") from None
    out = {}
    with archive:
        infos = archive.infolist()
        names = [i.filename for i in infos]
        if len(infos) > MAX_SB3_MEMBERS:
            raise bad(f"{len(infos)} archive members, more than the {MAX_SB3_MEMBERS} an SB3 model has")
        for name in caps:
            if names.count(name) != 1:
                raise bad(f"expected one {name!r} member (an SB3 model's), found {names.count(name)}")
        for info in infos:
            if info.filename not in caps:
                continue
            if info.flag_bits & 0x1:
                raise bad(f"member {info.filename!r} is encrypted")
            if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
                raise bad(f"member {info.filename!r} uses an unsupported compression ({info.compress_type})")
            cap = caps[info.filename]
            if info.file_size > cap:
                raise bad(f"member {info.filename!r} declares {info.file_size} bytes, more than the limit {cap}")
            try:
                with archive.open(info) as fh:
                    data = fh.read(cap + 1)  # never more than the cap, whatever the header claims
            except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError) as exc:
                raise bad(f"member {info.filename!r}: corrupted data ({exc})") from None
            if len(data) > cap:
                raise bad(f"member {info.filename!r} inflates to more than the limit {cap}")
            out[info.filename] = data
    return out


def _sb3_state_dict(raw: bytes, path: Path) -> dict:
    """``policy.pth`` as tensors, through ``torch.load(weights_only=True)`` (no arbitrary unpickling)."""
    import torch

    try:
        state = torch.load(io.BytesIO(raw), weights_only=True, map_location="cpu")
    except Exception as exc:  # noqa: BLE001  (untrusted bytes: any failure is a refusal)
        msg = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise PolicyLoadError(f"agent: {path}: policy.pth: not a plain tensor state dict ({msg})") from None
    if not isinstance(state, dict) or not 1 <= len(state) <= MAX_SB3_TENSORS:
        raise PolicyLoadError(f"agent: {path}: policy.pth: expected a state dict of 1 to {MAX_SB3_TENSORS} tensors")
    for key, t in state.items():
        if not isinstance(key, str) or not isinstance(t, torch.Tensor):
            raise PolicyLoadError(f"agent: {path}: policy.pth: entry {key!r} is not a named tensor")
        if t.dtype not in (torch.float32, torch.float64):
            raise PolicyLoadError(f"agent: {path}: policy.pth[{key!r}]: dtype {t.dtype}, expected float32 or float64")
        if t.dim() > 2:
            raise PolicyLoadError(f"agent: {path}: policy.pth[{key!r}]: {t.dim()} dimensions, expected at most 2")
        if not bool(torch.isfinite(t).all()):
            raise PolicyLoadError(f"agent: {path}: policy.pth[{key!r}]: non-finite values")
    return state


def _sb3_mlp(state: dict, prefix: str, path: Path) -> list[tuple[int, int]]:
    """The (out, in) shapes of the Linear layers ``prefix.<i>.weight`` (in index order)."""
    pat = re.compile(re.escape(prefix) + r"\.(\d+)\.weight")
    idx = sorted(int(m.group(1)) for k in state if (m := pat.fullmatch(k)))
    shapes = []
    for i in idx:
        w, b = state[f"{prefix}.{i}.weight"], state.get(f"{prefix}.{i}.bias")
        if w.dim() != 2 or b is None or tuple(b.shape) != (w.shape[0],):
            raise PolicyLoadError(f"agent: {path}: policy.pth: {prefix}.{i} is not a Linear layer")
        shapes.append((int(w.shape[0]), int(w.shape[1])))
    if len(shapes) > MAX_LAYERS:
        raise PolicyLoadError(f"agent: {path}: policy.pth: {prefix} has {len(shapes)} layers, more than {MAX_LAYERS}")
    for (_, n_in), (n_out, _) in zip(shapes[1:], shapes[:-1], strict=True):
        if n_in != n_out:
            raise PolicyLoadError(f"agent: {path}: policy.pth: {prefix}'s layer sizes do not chain")
    return shapes


def _sb3_architecture(state: dict, path: Path) -> tuple[str, int, int, dict, int]:
    """(algo, obs size, action size, net_arch, n_critics) from the state dict's keys and shapes."""

    def linear(key: str) -> tuple[int, int]:
        w, b = state.get(f"{key}.weight"), state.get(f"{key}.bias")
        if w is None or w.dim() != 2 or b is None or tuple(b.shape) != (w.shape[0],):
            raise PolicyLoadError(f"agent: {path}: policy.pth: {key} is not a Linear layer")
        return int(w.shape[0]), int(w.shape[1])

    def critics(n_obs: int, n_act: int) -> tuple[list[int], int]:
        n = 0
        while f"critic.qf{n}.0.weight" in state:
            n += 1
        if not 1 <= n <= 8:
            raise PolicyLoadError(f"agent: {path}: policy.pth: expected 1 to 8 critics (critic.qf<i>), found {n}")
        qf = _sb3_mlp(state, "critic.qf0", path)
        if len(qf) < 1 or qf[0][1] != n_obs + n_act or qf[-1][0] != 1:
            raise PolicyLoadError(f"agent: {path}: policy.pth: critic.qf0 does not map obs + action to one value")
        return [o for o, _ in qf[:-1]], n

    if "action_net.weight" in state:
        n_act, last = linear("action_net")
        pi = _sb3_mlp(state, "mlp_extractor.policy_net", path)
        vf = _sb3_mlp(state, "mlp_extractor.value_net", path)
        n_obs = pi[0][1] if pi else last
        if (pi[-1][0] if pi else n_obs) != last:
            raise PolicyLoadError(f"agent: {path}: policy.pth: action_net does not follow the policy network")
        log_std = state.get("log_std")
        if log_std is None or tuple(log_std.shape) != (n_act,):
            raise PolicyLoadError(f"agent: {path}: policy.pth: log_std: expected shape ({n_act},) (no gSDE)")
        return "ppo", n_obs, n_act, {"pi": [o for o, _ in pi], "vf": [o for o, _ in vf]}, 0
    if "actor.latent_pi.0.weight" in state or "actor.log_std.weight" in state:
        pi = _sb3_mlp(state, "actor.latent_pi", path)
        n_act, last = linear("actor.mu")
        n_obs = pi[0][1] if pi else last
        if (pi[-1][0] if pi else n_obs) != last:
            raise PolicyLoadError(f"agent: {path}: policy.pth: actor.mu does not follow actor.latent_pi")
        qf, n = critics(n_obs, n_act)
        return "sac", n_obs, n_act, {"pi": [o for o, _ in pi], "qf": qf}, n
    if "actor.mu.0.weight" in state:
        mu = _sb3_mlp(state, "actor.mu", path)
        n_obs, n_act = mu[0][1], mu[-1][0]
        qf, n = critics(n_obs, n_act)
        return "td3", n_obs, n_act, {"pi": [o for o, _ in mu[:-1]], "qf": qf}, n
    raise PolicyLoadError(f"agent: {path}: policy.pth holds no PPO, SAC or TD3 MlpPolicy (keys {sorted(state)[:6]}...)")


def _sb3_policy_kwargs(data: dict, algo: str, path: Path) -> dict:
    """The policy settings the rebuilt model needs, from ``data``'s readable fields only."""
    import torch.nn as nn

    pk = data.get("policy_kwargs", {})
    if pk is None:
        pk = {}
    if not isinstance(pk, dict):
        raise PolicyLoadError(f"agent: {path}: data.policy_kwargs: expected an object")
    pk = {k: v for k, v in pk.items() if not k.startswith(":")}  # (":serialized:" is never decoded)
    for k in pk:
        if k not in _SB3_POLICY_KWARGS:
            raise PolicyLoadError(
                f"agent: {path}: data.policy_kwargs.{k}: not reproducible without unpickling "
                f"(supported: {sorted(_SB3_POLICY_KWARGS)})"
            )
    act = pk.get("activation_fn")
    if act is None:
        name = _SB3_DEFAULT_ACTIVATION[algo]
    elif act in _SB3_ACTIVATIONS:
        name = _SB3_ACTIVATIONS[act]
    else:
        raise PolicyLoadError(
            f"agent: {path}: data.policy_kwargs.activation_fn: expected one of {sorted(_SB3_ACTIVATIONS)}, got {act!r}"
        )
    out: dict = {"activation_fn": getattr(nn, name)}
    for k in ("use_sde", "squash_output"):
        if pk.get(k, False) is not False or (k == "use_sde" and data.get("use_sde", False) is not False):
            raise PolicyLoadError(f"agent: {path}: data.policy_kwargs.{k}: only False is supported (no gSDE)")
    for k in ("share_features_extractor", "normalize_images"):
        if k in pk:
            if not isinstance(pk[k], bool):
                raise PolicyLoadError(f"agent: {path}: data.policy_kwargs.{k}: expected true or false")
            out[k] = pk[k]
    fe = pk.get("features_extractor_class")
    if fe is not None and fe != _FLATTEN:
        raise PolicyLoadError(f"agent: {path}: data.policy_kwargs.features_extractor_class: only FlattenExtractor")
    if pk.get("features_extractor_kwargs") not in (None, {}):
        raise PolicyLoadError(f"agent: {path}: data.policy_kwargs.features_extractor_kwargs: expected none")
    return out


def _spaces_env(env):
    """A stand-in env with ``env``'s spaces: the model is rebuilt without touching the evaluation env."""
    import gymnasium as gym

    class _SpacesEnv(gym.Env):
        observation_space, action_space = env.observation_space, env.action_space

        def reset(self, *, seed=None, options=None):
            raise RuntimeError("a spaces-only env")

        def step(self, action):
            raise RuntimeError("a spaces-only env")

    return _SpacesEnv()


def load_sb3_agent(path: str | Path, env, algo: str | None = None):
    """An SB3 PPO / SAC / TD3 ``MlpPolicy`` model from its ``.zip``, read without unpickling anything.

    SB3's own ``load`` unpickles the zip's ``data`` entry (and so runs any code a crafted file
    carries). Here the archive's members are size-capped; ``data`` is read as plain JSON and only
    its readable fields are used (the activation's class name against an allowlist; its
    ``:serialized:`` pickles are never decoded); ``policy.pth`` goes through
    ``torch.load(weights_only=True)``. The algorithm and layer sizes are inferred from the state
    dict's keys and shapes and checked against ``env``'s observation and action sizes; a fresh
    model is then built with those settings and the weights loaded strictly, so ``predict`` is
    SB3's own, bit for bit. ``algo``, when given, must be the one found.

    Raises:
        PolicyLoadError: (a ValueError) naming the file and what is wrong with it.
    """
    from stable_baselines3 import PPO, SAC, TD3

    path = Path(path)
    members = _sb3_members(path)
    try:
        data = parse_card_json(members["data"], f"agent: {path}: data", "SB3 data entry")
    except PolicyLoadError as exc:
        raise PolicyLoadError(str(exc)) from None
    state = _sb3_state_dict(members["policy.pth"], path)
    found, n_obs, n_act, net_arch, n_critics = _sb3_architecture(state, path)
    if algo is not None and algo != found:
        raise PolicyLoadError(f"agent: {path}: a {found.upper()} model, expected {algo.upper()}")
    _check_sizes(path, n_obs, n_act, env, "policy.pth")
    policy_kwargs = dict(_sb3_policy_kwargs(data, found, path), net_arch=net_arch)
    extra: dict = {}
    if found in ("sac", "td3"):
        policy_kwargs["n_critics"] = n_critics
        extra["buffer_size"] = 1  # (no replay memory for a model that only predicts)
    cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[found]
    model = cls("MlpPolicy", _spaces_env(env), policy_kwargs=policy_kwargs, device="cpu", verbose=0, **extra)
    try:
        model.policy.load_state_dict(state, strict=True)
    except (RuntimeError, KeyError, ValueError) as exc:
        first = str(exc).strip().splitlines()
        raise PolicyLoadError(
            f"agent: {path}: policy.pth does not fit a {found.upper()} MlpPolicy ({first[-1].strip()[:200] if first else exc})"
        ) from None
    model.policy.set_training_mode(False)
    return model


# ----------------------------------------------------------------------------------- export
AGENT_REQUIRED = ("format", "algo", "architecture", "weights_file", "weights_sha256", "card_sha256")
AGENT_OPTIONAL = ("env", "env_kwargs", "training", "metrics")
_AGENT_OUTPUT = {"ppo": "clip", "sac": "tanh", "td3": "tanh"}  # what export_actor writes per algorithm


def _env_parameters(env_id: str) -> set[str] | None:
    """The keyword parameters of a registered env's class (None when it takes ``**kwargs``)."""
    import inspect

    import gymnasium as gym

    entry = gym.spec(env_id).entry_point
    if isinstance(entry, str):
        from gymnasium.envs.registration import load_env_creator

        entry = load_env_creator(entry)
    params = inspect.signature(entry).parameters
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return None
    return {k for k in params if k != "self"}


def _json_value_ok(v, depth: int = 0) -> bool:
    if v is None or isinstance(v, (str, bool)) or _is_number(v):
        return True
    return isinstance(v, list) and depth < 3 and all(_json_value_ok(x, depth + 1) for x in v)


def validate_agent_card(card) -> list[int]:
    """Check every field of an agent card (as :func:`~uvms_gym.policies.warm_start.validate_card`
    checks a warm-start card); returns the layer widths (input, hidden..., output).

    Raises:
        PolicyLoadError: the message names the field (``architecture.layers[1]: ...``).
    """
    check_card_fields(card, CARD_FORMAT, AGENT_REQUIRED, AGENT_OPTIONAL)
    algo = card["algo"]
    if algo not in RL_ALGOS:
        raise PolicyLoadError(f"algo: expected one of {RL_ALGOS}, got {algo!r}")
    check_file_name(card["weights_file"], "weights_file")
    if not card["weights_file"].endswith(".npz"):
        raise PolicyLoadError(f"weights_file: expected an .npz file name, got {card['weights_file']!r}")

    arch = card["architecture"]
    if not isinstance(arch, dict) or set(arch) != {"layers", "activation", "output"}:
        raise PolicyLoadError("architecture: expected an object with exactly 'layers', 'activation', 'output'")
    layers = arch["layers"]
    if not isinstance(layers, list) or not 1 <= len(layers) <= MAX_LAYERS:
        raise PolicyLoadError(f"architecture.layers: expected a list of 1 to {MAX_LAYERS} [out, in] shapes")
    for i, shape in enumerate(layers):
        if not (isinstance(shape, list) and len(shape) == 2 and all(_is_int(n) for n in shape)):
            raise PolicyLoadError(f"architecture.layers[{i}]: expected an [out, in] pair of integers, got {shape!r}")
        if not all(1 <= n <= MAX_WIDTH for n in shape):
            raise PolicyLoadError(
                f"architecture.layers[{i}]: sizes must be integers in [1, {MAX_WIDTH}], got {shape!r}"
            )
        if i and shape[1] != layers[i - 1][0]:
            raise PolicyLoadError(
                f"architecture.layers[{i}]: takes {shape[1]} inputs, the layer before gives {layers[i - 1][0]}"
            )
    sizes = check_layers([layers[0][1]] + [shape[0] for shape in layers])
    check_activations(arch)
    if arch["output"] != _AGENT_OUTPUT[algo]:
        raise PolicyLoadError(
            f"architecture.output: a {algo} actor's is {_AGENT_OUTPUT[algo]!r}, got {arch['output']!r}"
        )

    for key in ("training", "metrics"):
        if key in card and not isinstance(card[key], dict):
            raise PolicyLoadError(f"{key}: expected an object, got {type(card[key]).__name__}")
    if "env" in card:
        try:
            _check_env_id(card["env"])
        except ValueError as exc:
            raise PolicyLoadError(str(exc)) from None
    if "env_kwargs" in card:
        kwargs = card["env_kwargs"]
        if not isinstance(kwargs, dict):
            raise PolicyLoadError(f"env_kwargs: expected an object, got {type(kwargs).__name__}")
        if kwargs and "env" not in card:
            raise PolicyLoadError("env_kwargs: given without the env they are for ('env')")
        allowed = _env_parameters(card["env"]) if kwargs else None
        for k, v in kwargs.items():
            if allowed is not None and k not in allowed:
                raise PolicyLoadError(f"env_kwargs.{k}: not an argument of {card['env']} (expected {sorted(allowed)})")
            if k == "render_mode" and v is not None:
                raise PolicyLoadError(f"env_kwargs.render_mode: a card may not ask for rendering, got {v!r}")
            if not _json_value_ok(v):
                raise PolicyLoadError(f"env_kwargs.{k}: expected a string, number, boolean, null or list, got {v!r}")
    return sizes


def _check_env_kwargs(card: dict, path: Path) -> None:
    """Out-of-range settings are refused now, naming ``env_kwargs``: the env's own checks run on them."""
    import gymnasium as gym

    kwargs = card.get("env_kwargs") or {}
    if not kwargs:
        return
    try:
        gym.make(card["env"], **kwargs).close()
    except (ValueError, TypeError, KeyError, OSError) as exc:
        msg = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:300]
        field = next((k for k in kwargs if msg.startswith(f"{k}:")), None)
        where = "env_kwargs." if field else "env_kwargs: "
        raise PolicyLoadError(f"agent: {path}: {where}{msg}") from None


def export_agent(model, algo: str, path: str | Path, card_extra: dict | None = None) -> Path:
    """Write ``path``.npz (layer weights W0, b0, W1, ...) and ``path``.json (card with both SHA-256); returns the card path.

    The card is validated (:func:`validate_agent_card`) before anything is written, and both files
    are written atomically, so what is written is what :meth:`NumpyAgent.load` accepts.
    """
    from .policy import export_actor

    weights, act, out_fn = export_actor(model, algo)
    path = Path(path).with_suffix("")
    arrays = {}
    for i, (W, b) in enumerate(weights):
        arrays[f"W{i}"], arrays[f"b{i}"] = W, b
    npz = path.with_suffix(".npz")
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    raw = buf.getvalue()
    card = {
        "format": CARD_FORMAT,
        "algo": algo,
        "architecture": {"layers": [list(W.shape) for W, _ in weights], "activation": act, "output": out_fn},
        "weights_file": npz.name,
        "weights_sha256": hashlib.sha256(raw).hexdigest(),
        **(card_extra or {}),
    }
    card["card_sha256"] = card_sha256(card)
    try:
        validate_agent_card(card)
    except PolicyLoadError as exc:
        raise ValueError(f"cannot export the agent: card {exc}") from None
    npz.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(npz, raw)
    card_path = path.with_suffix(".json")
    atomic_write(card_path, json.dumps(card, indent=1, sort_keys=True))
    return card_path


class NumpyAgent:
    """An exported actor: ``agent(obs) -> action`` with numpy only; the files are checked against the card's hashes."""

    def __init__(self, weights: list[tuple[np.ndarray, np.ndarray]], card: dict):
        self.weights, self.card = weights, card

    @classmethod
    def load(cls, path: str | Path = "shipped", env=None) -> NumpyAgent:
        """Load an agent card (``.json``) and its weights, or the ``"shipped"`` one.

        Nothing is trusted before it is checked: the card's size and nesting, every field
        (:func:`validate_agent_card`), its own SHA-256; the weights file's size and SHA-256, and
        each array's declared dtype (float32 / float64 only) and shape before it is read
        (:func:`~uvms_gym.policies.warm_start.read_npz`); the card's ``env_kwargs`` through the
        env's own range checks. With ``env``, the input and output widths must be its
        observation and action sizes. Nothing is unpickled.

        Raises:
            PolicyLoadError: (a ValueError) naming the file and the field or problem.
        """
        if str(path) == "shipped":
            path = Path(str(resources.files("uvms_gym") / "data" / "policies" / f"{SHIPPED_AGENT}.json"))
        path = Path(path)
        raw = _read_bounded(path, MAX_CONFIG_BYTES, "agent card")
        card = parse_card_json(raw, f"agent: {path}", "agent card")
        try:
            sizes = validate_agent_card(card)
        except PolicyLoadError as exc:
            raise PolicyLoadError(f"agent: {path}: {exc}") from None
        if card_sha256(card) != card["card_sha256"]:
            raise PolicyLoadError(f"agent: {path}: the card does not match its card_sha256 (edited or corrupted)")
        npz = path.with_name(card["weights_file"])
        raw = _read_bounded(npz, MAX_NPZ_BYTES, "agent weights file")
        if hashlib.sha256(raw).hexdigest() != card["weights_sha256"]:
            raise PolicyLoadError(f"agent: {npz}: the weights do not match the card's weights_sha256")
        expected = {}
        for i in range(len(sizes) - 1):
            expected[f"W{i}"], expected[f"b{i}"] = (sizes[i + 1], sizes[i]), (sizes[i + 1],)
        arrays = read_npz(raw, npz, expected, "agent weights")
        weights = [(arrays[f"W{i}"], arrays[f"b{i}"]) for i in range(len(sizes) - 1)]
        _check_env_kwargs(card, path)
        if env is not None:
            _check_sizes(path, sizes[0], sizes[-1], env, "architecture.layers")
        return cls(weights, card)

    def __call__(self, obs) -> np.ndarray:
        from ..policies.warm_start import mlp_forward

        arch = self.card["architecture"]
        return mlp_forward(np.asarray(obs, dtype=float), self.weights, arch["activation"], arch["output"]).astype(
            np.float32
        )


# -------------------------------------------------------------------------------- baselines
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


def merge_curves(first: str | Path, second: str | Path, out: str | Path) -> dict:
    """One curves JSON from two :func:`baselines` runs made with different settings (e.g. 1M-step
    runs from scratch and short runs with demonstrations): the runs of both, each with its own
    eval settings; ``second``'s selection and shipped agent; ``first``'s best under
    ``"best_of_first"``; both commands in ``meta.made_by``."""
    a, b = (json.loads(read_text(p, MAX_RESULTS_BYTES, "curves JSON")) for p in (first, second))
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


def select_best(candidates: list[tuple[dict, Path]], algo: str, validation_episodes: int = 100):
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
        v = _evaluate_model(model, s["env"], validation_episodes, VALIDATION_SEEDS_FROM, s.get("env_kwargs", {}))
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
    env = _make_env(summary["env"], **summary.get("env_kwargs", {}))
    try:
        return load_sb3_agent(model_file, env, algo)
    finally:
        env.close()


def ship_agent(model_file: str | Path, algo: str, summary: dict, heldout_episodes: int = 100, ship=None) -> dict:
    """Evaluate an SB3 model on ``heldout_episodes`` seeds from 100_000; with ``ship``, export it with that card."""
    env_id = summary["env"]
    model_file = Path(model_file)
    model = _load_run_model(model_file, summary, algo)
    c0 = _cpu_seconds()
    held = _evaluate_model(model, env_id, heldout_episodes, 100_000, summary.get("env_kwargs", {}))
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
            "eval_cpu_time_s": round(_cpu_seconds() - c0, 2),
            "failed_seeds": out["heldout_failures"],
        }
        export_agent(model, algo, ship, {"env": env_id, "env_kwargs": {}, "training": training, "metrics": metrics})
        out["shipped"] = str(Path(ship).with_suffix(".json"))
    return out


def _condition(text: str) -> tuple[int, str | None, int | None]:
    parts = text.split(":")
    if not 1 <= len(parts) <= 3 or not parts[0].isdigit() or (len(parts) == 3 and not parts[2].isdigit()):
        raise SystemExit(f"--condition: expected DEMOS[:YAML[:STEPS]], got {text!r}")
    return int(parts[0]), (parts[1] or None) if len(parts) > 1 else None, int(parts[2]) if len(parts) == 3 else None


def _main(argv: list[str] | None = None) -> int:
    """``python -m uvms_gym.train.rl baselines|ship``: the curves JSON and the shipped agent from the command line."""
    import argparse
    import sys

    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(prog="python -m uvms_gym.train.rl")
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("baselines", help=baselines.__doc__.split("\n")[0])
    b.add_argument("--out", required=True)
    b.add_argument("--algo", choices=RL_ALGOS, default="ppo")
    b.add_argument("--steps", type=int, default=20_000)
    b.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    b.add_argument("--demos", type=int, default=20)
    b.add_argument("--eval-freq", type=int, default=5000)
    b.add_argument("--eval-episodes", type=int, default=10)
    b.add_argument("--heldout-episodes", type=int, default=100)
    b.add_argument("--curves-json")
    b.add_argument("--ship", help="path stem of the exported best agent (.json card + .npz)")
    b.add_argument("--jobs", type=int, default=1)
    b.add_argument(
        "--condition",
        action="append",
        metavar="DEMOS[:YAML[:STEPS]]",
        help="a run per seed with DEMOS demos (a hyperparameter YAML, its env steps); repeatable; default: 0, --demos",
    )
    s = sub.add_parser("ship", help=ship_agent.__doc__.split("\n")[0])
    s.add_argument("--model", required=True, help="an SB3 .zip inside an rl-train output directory (its summary.json)")
    s.add_argument("--heldout-episodes", type=int, default=100)
    s.add_argument("--out", required=True, help="path stem of the agent (.json card + .npz)")
    mg = sub.add_parser("merge", help=merge_curves.__doc__.split("\n")[0])
    mg.add_argument("first")
    mg.add_argument("second")
    mg.add_argument("--out", required=True)
    a = p.parse_args(argv)
    if a.command == "merge":
        res = merge_curves(a.first, a.second, a.out)
        print(f"{a.out}: {len(res['runs'])} runs")
        return 0
    if a.command == "ship":
        model = Path(a.model)
        summary = json.loads(read_text(model.parent / "summary.json", MAX_RESULTS_BYTES, "summary"))
        res = ship_agent(model, summary["algo"], summary, a.heldout_episodes, a.out)
        print(json.dumps({k: v for k, v in res.items() if k != "heldout_failures"}))
        return 0
    res = baselines(
        a.out,
        a.algo,
        a.steps,
        tuple(a.seeds),
        a.demos,
        a.eval_freq,
        a.eval_episodes,
        a.heldout_episodes,
        a.curves_json,
        a.ship,
        a.jobs,
        command="python -m uvms_gym.train.rl " + " ".join(argv),
        conditions=[_condition(c) for c in a.condition or []],
    )
    print(json.dumps({"best": res.get("best"), "wall_time_s": res["meta"]["wall_time_s"]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
