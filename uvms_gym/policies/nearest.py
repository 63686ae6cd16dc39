"""The 'memory of motion' baseline: start from the optimum of the closest task in the expert data.

The memory holds, for every expert task, its HoverConfig-v0 observation and the action of its
best verified optimum. A query takes the nearest observation (Euclidean; the observation is
already normalised and wrap-free) and decodes that action for the new task, exactly as the
policy's output is decoded. Stored as ``.npz``; loading checks the archive before reading it and
unpickles nothing (see :meth:`NearestNeighbourStart.load`).
"""

from __future__ import annotations

import hashlib
from importlib import resources
from pathlib import Path

import numpy as np

from ..tasks import Task
from .warm_start import MAX_NPZ_BYTES, PolicyLoadError, _read_bounded, decoder_for, read_card, read_npz

__all__ = ["NearestNeighbourStart"]


class NearestNeighbourStart:
    def __init__(self, obs: np.ndarray, actions: np.ndarray, env_kwargs: dict | None = None):
        if obs.ndim != 2 or actions.ndim != 2 or len(obs) != len(actions) or len(obs) == 0:
            raise PolicyLoadError(f"nearest-neighbour memory: bad shapes obs {obs.shape}, actions {actions.shape}")
        self.obs, self.actions = obs.astype(np.float64), actions.astype(np.float64)
        self.env_kwargs = env_kwargs or {}
        self._decoder = None

    @classmethod
    def load(cls, path: str | Path = "default", sha256: str | None = None) -> NearestNeighbourStart:
        """Load ``path`` or the shipped ``"default"`` memory.

        The shipped memory must match the SHA-256 its policy card records (``expert_memory``), and
        its widths the card's input and output sizes; another file is checked against ``sha256``
        when given. Either way the archive's members, dtypes and declared sizes are checked before
        anything is decompressed (:func:`~uvms_gym.policies.warm_start.read_npz`), and the values
        must be finite with actions in [-1, 1].

        Raises:
            PolicyLoadError: the file is missing, too large, corrupted, of the wrong layout, or does
                not match its hash; the message names the file and the problem.
        """
        n_obs = n_act = None
        if str(path) == "default":
            card = read_card("default")
            if "expert_memory" not in card:
                raise PolicyLoadError("the shipped policy card records no expert_memory hash")
            path = Path(str(resources.files("uvms_gym") / "data" / "policies" / card["expert_memory"]["file"]))
            sha256 = card["expert_memory"]["sha256"]
            n_obs, n_act = card.get("inputs", {}).get("size"), card.get("outputs", {}).get("size")
        path = Path(path)
        raw = _read_bounded(path, MAX_NPZ_BYTES, "nearest-neighbour memory")
        if sha256 is not None and hashlib.sha256(raw).hexdigest() != sha256:
            raise PolicyLoadError(
                f"{path}: SHA-256 does not match the one recorded for it: corrupted or swapped memory"
            )
        arrays = read_npz(raw, path, {"obs": (None, n_obs), "actions": (None, n_act)}, "memory")
        obs, actions = arrays["obs"], arrays["actions"]
        if np.any(np.abs(actions) > 1.0):
            raise PolicyLoadError(f"{path}: unreadable memory: actions outside [-1, 1]")
        return cls(obs, actions)

    def save(self, path: str | Path) -> None:
        np.savez_compressed(path, obs=self.obs.astype(np.float32), actions=self.actions.astype(np.float32))

    @property
    def nbytes(self) -> int:
        return int(self.obs.astype(np.float32).nbytes + self.actions.astype(np.float32).nbytes)

    def action(self, obs) -> np.ndarray:
        d = np.sum((self.obs - np.asarray(obs, float)) ** 2, axis=1)
        return self.actions[int(np.argmin(d))]

    def start(self, problem, task: Task) -> np.ndarray:
        """The decoded start of the nearest stored task's expert action."""
        if self._decoder is None or self._decoder.spec is not problem.spec:
            self._decoder = decoder_for(problem.spec, self.env_kwargs, problem.numeric)
        dec = self._decoder
        return dec.start(problem, task, self.action(dec.observation(task)[0]))
