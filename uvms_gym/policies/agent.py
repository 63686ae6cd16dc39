"""The pickle-free RL agent format: an exported actor's numpy weights and its validated, hashed card.

An agent is two files side by side: ``NAME.npz`` (the actor's layers W0, b0, W1, ...) and
``NAME.json`` (its card: format, algorithm, architecture, the weights file and both SHA-256
digests, the env and its settings, training record and metrics). :func:`export_agent` writes
one from an SB3 model; :class:`NumpyAgent` loads one, checking every card field
(:func:`validate_agent_card`), both hashes and each array's dtype and shape before it is read,
and runs it with numpy alone. Nothing is unpickled, so a crafted file can at worst be refused.
"""

from __future__ import annotations

import hashlib
import io
import json
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import UserInputError
from ..fileio import MAX_CONFIG_BYTES, atomic_write
from ..validation import is_int
from .card import (
    MAX_LAYERS,
    MAX_NPZ_BYTES,
    MAX_WIDTH,
    PolicyLoadError,
    card_sha256,
    check_activations,
    check_architecture,
    check_card_fields,
    check_file_name,
    check_layers,
    check_objects,
    is_number,
    parse_card_json,
    read_bounded,
    read_npz,
)
from .warm_start import mlp_forward

if TYPE_CHECKING:
    import gymnasium as gym
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = [
    "RL_ALGOS",
    "CARD_FORMAT",
    "SHIPPED_AGENT",
    "AGENT_REQUIRED",
    "AGENT_OPTIONAL",
    "NumpyAgent",
    "check_env_id",
    "check_sizes",
    "export_actor",
    "export_agent",
    "validate_agent_card",
]

RL_ALGOS = ("ppo", "sac", "td3")
CARD_FORMAT = "uvms_gym.rl_agent/1"
SHIPPED_AGENT = "valveturn_v1"  # uvms_gym/data/policies/<name>.json + .npz


def check_env_id(env_id: object) -> None:
    """A registered Gymnasium id, or one UserInputError naming ``env`` (not gymnasium's traceback)."""
    import gymnasium as gym

    import uvms_gym.envs  # noqa: F401

    if not isinstance(env_id, str):
        raise UserInputError(f"env: expected a registered environment id, got {env_id!r}")
    try:
        gym.spec(env_id)
    except gym.error.Error as exc:
        raise UserInputError(f"env: unknown environment id {env_id!r} ({exc})") from None


def _box_size(space, what: str, env) -> int:
    shape = getattr(space, "shape", None)
    if not shape or len(shape) != 1:
        raise UserInputError(f"env: {_env_name(env)} has a {what} space of shape {shape}, an agent needs a flat Box")
    return int(shape[0])


def _env_name(env) -> str:
    spec = getattr(env, "spec", None)
    return repr(spec.id) if spec is not None else type(env.unwrapped).__name__


def check_sizes(path: str | Path, n_in: int, n_out: int, env: gym.Env, field: str) -> None:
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


def _linear_layers(model, algo: str):
    import torch.nn as nn

    if algo == "td3":
        modules, act, out = list(model.actor.mu), "relu", "tanh"
    elif algo == "sac":
        modules, act, out = [*model.actor.latent_pi, model.actor.mu], "relu", "tanh"
    else:
        modules, act, out = [*model.policy.mlp_extractor.policy_net, model.policy.action_net], "relu", "clip"
    return [m for m in modules if isinstance(m, nn.Linear)], act, out


def export_actor(model: BaseAlgorithm, algo: str) -> tuple[list[tuple[np.ndarray, np.ndarray]], str, str]:
    """The actor's deterministic map as numpy (W, b) layers, hidden activation and output squashing."""
    layers, act, out = _linear_layers(model, algo)
    weights = [
        (m.weight.detach().cpu().numpy().astype(np.float64), m.bias.detach().cpu().numpy().astype(np.float64))
        for m in layers
    ]
    return weights, act, out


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
    if v is None or isinstance(v, (str, bool)) or is_number(v):
        return True
    return isinstance(v, list) and depth < 3 and all(_json_value_ok(x, depth + 1) for x in v)


def _check_agent_layers(arch: dict, algo: str) -> list[int]:
    """``architecture``: chained [out, in] layer shapes within the limits, and the algorithm's output squashing;
    returns the layer widths (input, hidden..., output)."""
    layers = arch["layers"]
    if not isinstance(layers, list) or not 1 <= len(layers) <= MAX_LAYERS:
        raise PolicyLoadError(f"architecture.layers: expected a list of 1 to {MAX_LAYERS} [out, in] shapes")
    for i, shape in enumerate(layers):
        if not (isinstance(shape, list) and len(shape) == 2 and all(is_int(n) for n in shape)):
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
    return sizes


def _check_agent_env(card: dict) -> None:
    """``env`` a registered id; ``env_kwargs`` its arguments, plain JSON values, no rendering."""
    if "env" in card:
        try:
            check_env_id(card["env"])
        except ValueError as exc:
            raise PolicyLoadError(str(exc)) from None
    if "env_kwargs" not in card:
        return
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


def validate_agent_card(card) -> list[int]:
    """Check every field of an agent card (as :func:`~uvms_gym.policies.card.validate_card`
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
    sizes = _check_agent_layers(check_architecture(card), algo)
    check_objects(card)
    _check_agent_env(card)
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


def export_agent(model: BaseAlgorithm, algo: str, path: str | Path, card_extra: dict | None = None) -> Path:
    """Write ``path``.npz (layer weights W0, b0, W1, ...) and ``path``.json (card with both SHA-256); returns the card path.

    The card is validated (:func:`validate_agent_card`) before anything is written, and both files
    are written atomically, so what is written is what :meth:`NumpyAgent.load` accepts.
    """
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
        raise UserInputError(f"cannot export the agent: card {exc}") from None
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
    def load(cls, path: str | Path = "shipped", env: gym.Env | None = None) -> NumpyAgent:
        """Load an agent card (``.json``) and its weights, or the ``"shipped"`` one.

        Nothing is trusted before it is checked: the card's size and nesting, every field
        (:func:`validate_agent_card`), its own SHA-256; the weights file's size and SHA-256, and
        each array's declared dtype (float32 / float64 only) and shape before it is read
        (:func:`~uvms_gym.policies.card.read_npz`); the card's ``env_kwargs`` through the
        env's own range checks. With ``env``, the input and output widths must be its
        observation and action sizes. Nothing is unpickled.

        Raises:
            PolicyLoadError: (a ValueError) naming the file and the field or problem.
        """
        if str(path) == "shipped":
            path = Path(str(resources.files("uvms_gym") / "data" / "policies" / f"{SHIPPED_AGENT}.json"))
        path = Path(path)
        raw = read_bounded(path, MAX_CONFIG_BYTES, "agent card")
        card = parse_card_json(raw, f"agent: {path}", "agent card")
        try:
            sizes = validate_agent_card(card)
        except PolicyLoadError as exc:
            raise PolicyLoadError(f"agent: {path}: {exc}") from None
        if card_sha256(card) != card["card_sha256"]:
            raise PolicyLoadError(f"agent: {path}: the card does not match its card_sha256 (edited or corrupted)")
        npz = path.with_name(card["weights_file"])
        raw = read_bounded(npz, MAX_NPZ_BYTES, "agent weights file")
        if hashlib.sha256(raw).hexdigest() != card["weights_sha256"]:
            raise PolicyLoadError(f"agent: {npz}: the weights do not match the card's weights_sha256")
        expected = {}
        for i in range(len(sizes) - 1):
            expected[f"W{i}"], expected[f"b{i}"] = (sizes[i + 1], sizes[i]), (sizes[i + 1],)
        arrays = read_npz(raw, npz, expected, "agent weights")
        weights = [(arrays[f"W{i}"], arrays[f"b{i}"]) for i in range(len(sizes) - 1)]
        _check_env_kwargs(card, path)
        if env is not None:
            check_sizes(path, sizes[0], sizes[-1], env, "architecture.layers")
        return cls(weights, card)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        arch = self.card["architecture"]
        return mlp_forward(np.asarray(obs, dtype=float), self.weights, arch["activation"], arch["output"]).astype(
            np.float32
        )
