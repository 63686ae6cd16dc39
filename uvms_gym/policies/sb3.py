"""Reading Stable-Baselines3 ``.zip`` models without unpickling anything.

SB3's own ``load`` unpickles the zip's ``data`` entry (and so runs any code a crafted file
carries). :func:`load_sb3_agent` reads the archive's members size-capped, ``data`` as plain JSON
(readable fields only) and ``policy.pth`` as a ``weights_only`` tensor state dict, then rebuilds
the model from known settings, so a crafted file can at worst be refused, never run code.
"""

from __future__ import annotations

import io
import re
import zipfile
import zlib
from pathlib import Path
from typing import TYPE_CHECKING

from ..fileio import MAX_CONFIG_BYTES, read_bytes
from .agent import check_sizes
from .card import MAX_LAYERS, MAX_NPZ_BYTES, PolicyLoadError, parse_card_json

if TYPE_CHECKING:
    import gymnasium as gym
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = ["load_sb3_agent"]

MAX_SB3_ZIP_BYTES = 64 << 20  # the archive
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


def load_sb3_agent(path: str | Path, env: gym.Env, algo: str | None = None) -> BaseAlgorithm:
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
    check_sizes(path, n_obs, n_act, env, "policy.pth")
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
