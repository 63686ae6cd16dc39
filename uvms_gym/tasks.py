"""Tasks: a desired EE pose plus objective weight and wrench axes, and the default distribution.

The default distribution puts the EE in front of the valve panel:
x in [-1, 0], y in [-1, 1], z in [-0.5, 0.5] m; roll in [-pi/2, pi/2], pitch in [-pi/6, pi/6],
yaw in [-pi/4, pi/4]; w in {0, 0.5, 0.9}; wrench axes along the EE x-axis.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .validation import check_axis, check_vector, check_weight

__all__ = ["Task", "TaskFileError", "DEFAULT_BOUNDS", "DEFAULT_WEIGHTS", "sample_tasks", "load_tasks", "save_tasks"]

DEFAULT_BOUNDS = np.array(
    [
        [-1.0, 0.0],
        [-1.0, 1.0],
        [-0.5, 0.5],
        [-math.pi / 2, math.pi / 2],
        [-math.pi / 6, math.pi / 6],
        [-math.pi / 4, math.pi / 4],
    ]
)
DEFAULT_WEIGHTS = (0.0, 0.5, 0.9)


class TaskFileError(ValueError):
    """A task file entry is malformed; the message names the entry index and the field."""


@dataclass(frozen=True)
class Task:
    pose: np.ndarray  # [x, y, z, roll, pitch, yaw] of the EE in {I}
    w: float = 0.9
    force_axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    moment_axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))

    def to_dict(self) -> dict:
        return {
            "pose": [float(v) for v in self.pose],
            "w": float(self.w),
            "force_axis": [float(v) for v in self.force_axis],
            "moment_axis": [float(v) for v in self.moment_axis],
        }


def sample_tasks(n: int, seed: int = 0, distribution: str = "default") -> list[Task]:
    """``n`` tasks from a named distribution, reproducible from ``seed``."""
    if distribution != "default":
        raise ValueError(f"distribution: expected 'default', got {distribution!r}")
    if int(n) != n or n < 0:
        raise ValueError(f"n: expected a non-negative integer, got {n!r}")
    rng = np.random.default_rng(seed)
    poses = rng.uniform(DEFAULT_BOUNDS[:, 0], DEFAULT_BOUNDS[:, 1], size=(int(n), 6))
    weights = rng.choice(DEFAULT_WEIGHTS, size=int(n))
    return [Task(pose=p, w=float(w)) for p, w in zip(poses, weights, strict=True)]


def _field(entry: dict, key: str, length: int, index: int, default=None) -> np.ndarray:
    if key not in entry:
        if default is not None:
            return np.asarray(default, float)
        raise TaskFileError(f"task {index}: missing field '{key}'")
    try:
        return check_vector(entry[key], length, key)
    except ValueError as exc:
        raise TaskFileError(f"task {index}: {exc}") from None


def parse_tasks(data) -> list[Task]:
    """Validate a parsed task list (JSON list of {"pose": [6], "w": x, ...})."""
    if not isinstance(data, list):
        raise TaskFileError(f"a task file holds a JSON list of tasks, got {type(data).__name__}")
    tasks = []
    for i, entry in enumerate(data):
        if not isinstance(entry, dict):
            raise TaskFileError(f"task {i}: expected an object, got {entry!r:.60}")
        unknown = set(entry) - {"pose", "w", "force_axis", "moment_axis"}
        if unknown:
            raise TaskFileError(f"task {i}: unknown field(s) {sorted(unknown)}")
        pose = _field(entry, "pose", 6, i)
        if "w" not in entry:
            raise TaskFileError(f"task {i}: missing field 'w'")
        try:
            w = check_weight(entry["w"])
            axes = [
                check_axis(_field(entry, k, 3, i, default=[1.0, 0.0, 0.0]), k) for k in ("force_axis", "moment_axis")
            ]
        except ValueError as exc:
            raise TaskFileError(f"task {i}: {exc}") from None
        tasks.append(Task(pose=pose, w=w, force_axis=axes[0], moment_axis=axes[1]))
    return tasks


def load_tasks(path: str | Path) -> list[Task]:
    """Read and validate a task file; errors name the entry index and the problem."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise TaskFileError(f"cannot read task file '{path}': {exc.strerror}") from None
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as exc:  # also integers beyond 4300 digits, 100k-deep nesting
        raise TaskFileError(f"{path}: not valid JSON: {str(exc)[:120] or type(exc).__name__}") from None
    return parse_tasks(data)


def save_tasks(tasks: list[Task], path: str | Path) -> None:
    Path(path).write_text(json.dumps([t.to_dict() for t in tasks], indent=1) + "\n", encoding="utf-8")
