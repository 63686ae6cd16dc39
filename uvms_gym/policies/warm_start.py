"""The learned warm start: a small MLP, run with numpy, that predicts a near-optimal configuration.

A policy is two files side by side: ``NAME.npz`` (the weights, loaded with
``allow_pickle=False``: loading never executes code) and ``NAME.json`` (the card: format,
architecture, inputs, outputs, normalisation, training data and commit, metrics, and the
SHA-256 of the weights so that a corrupted or swapped file is refused).

Its input is the HoverConfig-v0 observation of a task and its output a HoverConfig-v0 action;
:meth:`WarmStart.start` turns that into a full NLP start vector through the environment's
own decoding (vehicle position closed from the EE position, lam and thrusts from the exact
fixed-configuration LP), so the policy, the env and the solver can never disagree on layout.
"""

from __future__ import annotations

import hashlib
import json
import time
from importlib import resources
from pathlib import Path

import numpy as np

from ..tasks import Task

__all__ = ["PolicyLoadError", "WarmStart", "FORMAT", "START_SLACK", "mlp_forward"]

FORMAT = "uvms_gym.warm_start/1"
# N m: the band the unactuated (roll) allocation row may be off by when a predicted configuration
# is decoded into a start. A prediction is near an optimum, not at it: its leftover roll lever
# caps lam_f well below the thrust limits the optimum reaches, and the band lets the start carry
# about the optimum's wrench. Measured on 110 suite tasks with the shipped policy: IPOPT's median
# iterations 10 (exact LP) -> 9, mean 11.1 -> 10.0. (Before the LP held its roll row to a
# tolerance, the exact decode even gave lam = 0 at most optima: 14 -> 11 then.)
START_SLACK = 2.0
_ACTIVATIONS = {"relu": lambda x: np.maximum(x, 0.0), "tanh": np.tanh}
_OUTPUTS = {"tanh": np.tanh, "clip": lambda x: np.clip(x, -1.0, 1.0)}


class PolicyLoadError(ValueError):
    """A policy file is missing, corrupted, or does not match its card."""


def mlp_forward(
    x: np.ndarray, weights: list[tuple[np.ndarray, np.ndarray]], activation: str, output: str
) -> np.ndarray:
    """y = out(W_k act(... act(W_1 x + b_1) ...) + b_k) for a batch (rows) or a single vector."""
    act = _ACTIVATIONS[activation]
    h = x
    for W, b in weights[:-1]:
        h = act(h @ W.T + b)
    W, b = weights[-1]
    return _OUTPUTS[output](h @ W.T + b)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class WarmStart:
    """A trained warm-start policy (numpy inference; no torch import)."""

    def __init__(self, weights: list[tuple[np.ndarray, np.ndarray]], card: dict):
        self.weights = weights
        self.card = card
        arch = card["architecture"]
        self.activation, self.output = arch["activation"], arch["output"]
        norm = card.get("normalisation", {})
        n_in = weights[0][0].shape[1]
        self.obs_mean = np.asarray(norm.get("obs_mean", np.zeros(n_in)), float)
        self.obs_std = np.asarray(norm.get("obs_std", np.ones(n_in)), float)
        self._env = None

    # ------------------------------------------------------------------------------ files
    @classmethod
    def load(cls, path: str | Path = "default") -> WarmStart:
        """Load ``path`` (``.npz``/``.json`` or the stem) or the shipped ``"default"`` policy.

        Raises:
            PolicyLoadError: a file is missing or unreadable, the weights' hash or shapes do not
                match the card, or the format is unknown.
        """
        if str(path) == "default":
            base = Path(str(resources.files("uvms_gym") / "data" / "policies" / "warm_start"))
        else:
            base = Path(path)
            if base.suffix in (".npz", ".json"):
                base = base.with_suffix("")
        npz, card_path = base.with_suffix(".npz"), base.with_suffix(".json")
        for f in (npz, card_path):
            if not f.is_file():
                raise PolicyLoadError(f"policy file missing: {f}")
        try:
            card = json.loads(card_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise PolicyLoadError(f"{card_path}: unreadable card ({exc})") from None
        if card.get("format") != FORMAT:
            raise PolicyLoadError(f"{card_path}: unknown format {card.get('format')!r} (expected {FORMAT!r})")
        digest = _sha256(npz)
        if card.get("weights_sha256") != digest:
            raise PolicyLoadError(
                f"{npz}: SHA-256 {digest[:12]}... does not match the card: corrupted or mismatched weights"
            )
        try:
            with np.load(npz, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError) as exc:
            raise PolicyLoadError(f"{npz}: unreadable weights ({exc})") from None
        sizes = card["architecture"]["layers"]
        weights = []
        for i in range(len(sizes) - 1):
            W, b = arrays.get(f"W{i}"), arrays.get(f"b{i}")
            if W is None or b is None or W.shape != (sizes[i + 1], sizes[i]) or b.shape != (sizes[i + 1],):
                raise PolicyLoadError(f"{npz}: layer {i} does not match the card's architecture {sizes}")
            if not (np.all(np.isfinite(W)) and np.all(np.isfinite(b))):
                raise PolicyLoadError(f"{npz}: layer {i} has non-finite weights")
            weights.append((W.astype(np.float64), b.astype(np.float64)))
        arch = card["architecture"]
        if arch.get("activation") not in _ACTIVATIONS or arch.get("output") not in _OUTPUTS:
            raise PolicyLoadError(
                f"{card_path}: unknown activation/output {arch.get('activation')}/{arch.get('output')}"
            )
        return cls(weights, card)

    def save(self, path: str | Path) -> Path:
        """Write ``path.npz`` and ``path.json`` (the card gets the weights' SHA-256)."""
        base = Path(path).with_suffix("")
        base.parent.mkdir(parents=True, exist_ok=True)
        arrays = {}
        for i, (W, b) in enumerate(self.weights):
            arrays[f"W{i}"], arrays[f"b{i}"] = W.astype(np.float32), b.astype(np.float32)
        npz = base.with_suffix(".npz")
        np.savez_compressed(npz, **arrays)
        self.card["weights_sha256"] = _sha256(npz)
        self.card["format"] = FORMAT
        base.with_suffix(".json").write_text(json.dumps(self.card, indent=1) + "\n", encoding="utf-8")
        return npz

    # -------------------------------------------------------------------------- inference
    def predict(self, obs) -> np.ndarray:
        """HoverConfig-v0 action(s) for observation(s)."""
        x = (np.asarray(obs, dtype=np.float64) - self.obs_mean) / self.obs_std
        return mlp_forward(x, self.weights, self.activation, self.output)

    def _decoder(self):
        if self._env is None:
            from ..envs.hover_config import HoverConfigEnv

            self._env = HoverConfigEnv(**self.card.get("env_kwargs", {}))
        return self._env

    def configuration(self, task: Task) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(eta, q, lam, thrust) predicted for a task (lam and thrusts from the fixed-configuration
        LP, its roll row relaxed by :data:`START_SLACK`)."""
        env = self._decoder()
        return env.decode(self.predict(env.observe(task)), slack=START_SLACK)

    def start(self, problem, task: Task) -> np.ndarray:
        """A full start vector for ``problem`` (its own layout) at ``task``."""
        eta, q, lam, thrust = self.configuration(task)
        return problem.pack(eta, q, lam, thrust if problem.actuators == "allocation" else None)

    def inference_time(self, n: int = 2000) -> float:
        """Median seconds per single-observation forward pass (measured)."""
        obs = np.zeros(self.weights[0][0].shape[1])
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            self.predict(obs)
            times.append(time.perf_counter() - t0)
        return float(np.median(times))
