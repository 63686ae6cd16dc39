"""The 'memory of motion' baseline: start from the optimum of the closest task in the expert data.

The memory holds, for every expert task, its HoverConfig-v0 observation and the action of its
best verified optimum. A query takes the nearest observation (Euclidean; the observation is
already normalised and wrap-free) and decodes that action for the new task, exactly as the
policy's output is decoded. Stored as ``.npz`` (no pickle).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from ..tasks import Task
from .warm_start import START_SLACK, PolicyLoadError

__all__ = ["NearestNeighbourStart"]


class NearestNeighbourStart:
    def __init__(self, obs: np.ndarray, actions: np.ndarray, env_kwargs: dict | None = None):
        if obs.ndim != 2 or actions.ndim != 2 or len(obs) != len(actions) or len(obs) == 0:
            raise PolicyLoadError(f"nearest-neighbour memory: bad shapes obs {obs.shape}, actions {actions.shape}")
        self.obs, self.actions = obs.astype(np.float64), actions.astype(np.float64)
        self.env_kwargs = env_kwargs or {}
        self._env = None

    @classmethod
    def load(cls, path: str | Path = "default") -> NearestNeighbourStart:
        if str(path) == "default":
            path = Path(str(resources.files("uvms_gym") / "data" / "policies" / "expert_memory.npz"))
        path = Path(path)
        if not path.is_file():
            raise PolicyLoadError(f"nearest-neighbour memory missing: {path}")
        try:
            with np.load(path, allow_pickle=False) as data:
                return cls(data["obs"], data["actions"])
        except (OSError, ValueError, KeyError) as exc:
            raise PolicyLoadError(f"{path}: unreadable memory ({exc})") from None

    def save(self, path: str | Path) -> None:
        np.savez_compressed(path, obs=self.obs.astype(np.float32), actions=self.actions.astype(np.float32))

    @property
    def nbytes(self) -> int:
        return int(self.obs.astype(np.float32).nbytes + self.actions.astype(np.float32).nbytes)

    def _decoder(self):
        if self._env is None:
            from ..envs.hover_config import HoverConfigEnv

            self._env = HoverConfigEnv(**self.env_kwargs)
        return self._env

    def action(self, obs) -> np.ndarray:
        d = np.sum((self.obs - np.asarray(obs, float)) ** 2, axis=1)
        return self.actions[int(np.argmin(d))]

    def start(self, problem, task: Task) -> np.ndarray:
        env = self._decoder()
        eta, q, lam, thrust = env.decode(self.action(env.observe(task)), slack=START_SLACK)
        return problem.pack(eta, q, lam, thrust if problem.actuators == "allocation" else None)
