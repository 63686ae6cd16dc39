"""The 'memory of motion' baseline: start from the optimum of the closest task in the expert data.

The memory holds, for every expert task, its HoverConfig-v0 observation and the action of its
best verified optimum. A query takes the nearest observation (Euclidean; the observation is
already normalised and wrap-free) and decodes that action for the new task, exactly as the
policy's output is decoded. Stored as ``.npz``; loading checks the archive before reading it and
unpickles nothing (see :meth:`NearestNeighbourStart.load`).
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np

from ..fileio import atomic_write
from ..spec import UVMSSpec, load_spec
from ..tasks import Task
from .card import MAX_NPZ_BYTES, PolicyLoadError, read_bounded, read_npz
from .warm_start import check_spec, decoder_for, policy_for_spec, policy_paths, read_card

__all__ = ["NearestNeighbourStart"]


class NearestNeighbourStart:
    def __init__(self, obs: np.ndarray, actions: np.ndarray, env_kwargs: dict | None = None, card: dict | None = None):
        """``card``: the policy card the memory belongs to (its spec, env settings and task box)."""
        if obs.ndim != 2 or actions.ndim != 2 or len(obs) != len(actions) or len(obs) == 0:
            raise PolicyLoadError(f"nearest-neighbour memory: bad shapes obs {obs.shape}, actions {actions.shape}")
        self.obs, self.actions = obs.astype(np.float64), actions.astype(np.float64)
        self.card = card
        self.env_kwargs = env_kwargs if env_kwargs is not None else (card or {}).get("env_kwargs", {})
        self._decoder = None
        self._checked: UVMSSpec | None = None

    @classmethod
    def load(
        cls, path: str | Path = "default", sha256: str | None = None, spec: UVMSSpec | str | None = None
    ) -> NearestNeighbourStart:
        """Load the memory of a policy (``"default"``, or a policy's stem or ``.json`` card) or a bare ``.npz``.

        A policy's memory must match the SHA-256 its card records (``expert_memory``, a file beside
        the card), and its widths the card's input and output sizes; it records the card's spec,
        env settings and task box. A bare ``.npz`` is checked against ``sha256`` when given; it
        records no spec, so it is refused when ``spec`` is given. With ``spec``, ``"default"`` is the
        memory of the shipped policy for it, and a policy trained for another spec is refused. Either way the archive's members, dtypes and declared sizes are checked before
        anything is decompressed (:func:`~uvms_gym.policies.card.read_npz`), and the values
        must be finite with actions in [-1, 1].

        Raises:
            PolicyLoadError: the file is missing, too large, corrupted, of the wrong layout, or does
                not match its hash; the message names the file and the problem.
        """
        n_obs = n_act = card = None
        if spec is not None:
            spec = spec if isinstance(spec, UVMSSpec) else load_spec(spec)
            if str(path) == "default":
                path = policy_for_spec(spec)
        if str(path) == "default" or Path(path).suffix != ".npz":
            card_path = policy_paths(path)[1]
            card = read_card(path)
            if "expert_memory" not in card:
                raise PolicyLoadError(f"{card_path}: the policy card records no expert_memory hash")
            path = card_path.parent / card["expert_memory"]["file"]
            sha256 = card["expert_memory"]["sha256"]
            n_obs, n_act = card.get("inputs", {}).get("size"), card.get("outputs", {}).get("size")
        elif spec is not None:
            raise PolicyLoadError(
                f"{path}: a bare memory records no spec, so it cannot be checked against spec {spec.name!r}: "
                "load it through its policy card (the stem or .json)"
            )
        path = Path(path)
        raw = read_bounded(path, MAX_NPZ_BYTES, "nearest-neighbour memory")
        if sha256 is not None and hashlib.sha256(raw).hexdigest() != sha256:
            raise PolicyLoadError(
                f"{path}: SHA-256 does not match the one recorded for it: corrupted or swapped memory"
            )
        arrays = read_npz(raw, path, {"obs": (None, n_obs), "actions": (None, n_act)}, "memory")
        obs, actions = arrays["obs"], arrays["actions"]
        if np.any(np.abs(actions) > 1.0):
            raise PolicyLoadError(f"{path}: unreadable memory: actions outside [-1, 1]")
        if spec is not None and card is not None:  # (after the integrity checks)
            check_spec(card, spec, f"nearest-neighbour memory of {card_path}")
        return cls(obs, actions, card=card)

    def save(self, path: str | Path) -> None:
        """Write the memory as a compressed ``.npz`` (float32), atomically (``.npz`` added as numpy does)."""
        buf = io.BytesIO()
        np.savez_compressed(buf, obs=self.obs.astype(np.float32), actions=self.actions.astype(np.float32))
        path = Path(path)
        atomic_write(path if path.suffix == ".npz" else path.with_name(path.name + ".npz"), buf.getvalue())

    @property
    def nbytes(self) -> int:
        return int(self.obs.astype(np.float32).nbytes + self.actions.astype(np.float32).nbytes)

    def action(self, obs) -> np.ndarray:
        d = np.sum((self.obs - np.asarray(obs, float)) ** 2, axis=1)
        return self.actions[int(np.argmin(d))]

    def start(self, problem, task: Task) -> np.ndarray:
        """The decoded start of the nearest stored task's expert action."""
        if self.card is not None and self._checked is not problem.spec:
            check_spec(self.card, problem.spec, "nearest-neighbour memory")
            self._checked = problem.spec
        if self._decoder is None or self._decoder.spec is not problem.spec:
            self._decoder = decoder_for(problem.spec, self.env_kwargs, problem.numeric, self.card)
        dec = self._decoder
        return dec.start(problem, task, self.action(dec.observation(task)[0]))
