"""Tasks: a desired EE pose plus objective weight and wrench axes, and task distributions.

The default distribution puts the EE in front of the valve panel:
x in [-1, 0], y in [-1, 1], z in [-0.5, 0.5] m; roll in [-pi/2, pi/2], pitch in [-pi/6, pi/6],
yaw in [-pi/4, pi/4]; w in {0, 0.5, 0.9}; wrench axes along the EE x-axis. It is sized for the
default platform; another platform's reach needs another box, which is a TOML file with a
``[tasks]`` table (:func:`load_distribution`)::

    [tasks]
    x = [-0.6, 0.0]      # m, EE position in {I}: [low, high]
    y = [-0.5, 0.5]
    z = [-0.3, 0.3]
    roll = [-0.5, 0.5]   # rad
    pitch = [-0.3, 0.3]
    yaw = [-0.5, 0.5]
    w = [0.0, 0.5, 0.9]  # weights, drawn uniformly
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import UserInputError
from .fileio import MAX_TASKS_BYTES, atomic_write, read_text
from .validation import check_axis, check_vector, check_weight, read_toml_table

__all__ = [
    "Task",
    "TaskFileError",
    "DistributionError",
    "TaskDistribution",
    "DEFAULT_BOUNDS",
    "DEFAULT_WEIGHTS",
    "DEFAULT_DISTRIBUTION",
    "POSE_KEYS",
    "get_distribution",
    "distribution_names",
    "load_distribution",
    "sample_tasks",
    "load_tasks",
    "save_tasks",
]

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
POSE_KEYS = ("x", "y", "z", "roll", "pitch", "yaw")
MAX_WEIGHTS = 1000


class DistributionError(UserInputError):
    """A task distribution (file or table) is malformed; the message names the key."""


@dataclass(frozen=True, eq=False)
class TaskDistribution:
    """A box of EE poses (``bounds``: 6 rows [low, high] of x, y, z, roll, pitch, yaw in {I}) and
    the weights ``w`` drawn uniformly. Equal content compares equal wherever it was loaded from."""

    name: str
    bounds: np.ndarray
    weights: tuple[float, ...]

    def to_dict(self) -> dict:
        """The ``[tasks]`` table as plain JSON values (what dataset rows and policy cards record)."""
        d: dict = {"name": self.name}
        d |= {k: [float(v) for v in self.bounds[i]] for i, k in enumerate(POSE_KEYS)}
        return d | {"w": [float(w) for w in self.weights]}

    def __eq__(self, other) -> bool:
        return isinstance(other, TaskDistribution) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(json.dumps(self.to_dict(), sort_keys=True))

    @property
    def is_default(self) -> bool:
        return self == DEFAULT_DISTRIBUTION


def distribution_from_dict(data, source: str = "distribution") -> TaskDistribution:
    """A validated distribution from a ``[tasks]`` table (all six pose keys and ``w`` required;
    ``name`` optional, default ``source``'s file stem).

    Raises:
        DistributionError: a missing or unknown key, a range that is not two finite numbers with
            low <= high, an angle range beyond [-pi, pi], or weights outside [0, 1]; the message
            names ``source`` and the key.
    """
    if not isinstance(data, dict):
        raise DistributionError(f"{source}: [tasks] must be a table, got {type(data).__name__}")
    allowed = (*POSE_KEYS, "w", "name")
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise DistributionError(f"{source}: tasks.{unknown[0]}: unknown key (expected some of {list(allowed)})")
    for key in (*POSE_KEYS, "w"):
        if key not in data:
            raise DistributionError(f"{source}: tasks.{key}: missing")
    bounds = np.zeros((6, 2))
    for i, key in enumerate(POSE_KEYS):
        try:
            lo_hi = check_vector(data[key], 2, f"tasks.{key}")
        except ValueError as exc:
            raise DistributionError(f"{source}: {exc} ([low, high])") from None
        if lo_hi[0] > lo_hi[1]:
            raise DistributionError(f"{source}: tasks.{key}: low {lo_hi[0]:g} > high {lo_hi[1]:g}")
        if i >= 3 and (lo_hi[0] < -math.pi or lo_hi[1] > math.pi):
            raise DistributionError(f"{source}: tasks.{key}: an angle range must lie within [-pi, pi] rad")
        bounds[i] = lo_hi
    w = data["w"]
    if not isinstance(w, list) or not 1 <= len(w) <= MAX_WEIGHTS:
        raise DistributionError(f"{source}: tasks.w: expected a list of 1 to {MAX_WEIGHTS} weights, got {w!r:.60}")
    try:
        weights = tuple(check_weight(x, f"tasks.w[{j}]") for j, x in enumerate(w))
    except ValueError as exc:
        raise DistributionError(f"{source}: {exc}") from None
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name.strip():
        raise DistributionError(f"{source}: tasks.name: expected a non-empty string, got {name!r}")
    return TaskDistribution(name=name, bounds=bounds, weights=weights)


def load_distribution(path: str | Path) -> TaskDistribution:
    """Read a task-distribution TOML file (one ``[tasks]`` table; see the module docstring): a regular
    file of at most ``fileio.MAX_CONFIG_BYTES``.

    Raises:
        DistributionError: unreadable file, invalid TOML, no ``[tasks]`` table, other top-level
            keys, or a bad field (named).
    """
    data = {"tasks": read_toml_table(path, "tasks", "distribution", DistributionError)}
    return distribution_from_dict(data["tasks"], str(path))


DEFAULT_DISTRIBUTION = TaskDistribution(name="default", bounds=DEFAULT_BOUNDS.copy(), weights=DEFAULT_WEIGHTS)
DEFAULT_DISTRIBUTION.bounds.setflags(write=False)


def _shipped() -> dict[str, Path]:
    """The distribution files shipped in ``uvms_gym/data/distributions/`` by stem."""
    folder = Path(__file__).with_name("data") / "distributions"
    return {p.stem: p for p in sorted(folder.glob("*.toml"))}


def distribution_names() -> list[str]:
    """Every name :func:`get_distribution` resolves: ``"default"`` and the shipped files' stems."""
    return sorted({"default", *_shipped()})


def get_distribution(distribution: str | Path | dict | TaskDistribution = "default") -> TaskDistribution:
    """Resolve ``"default"``, a shipped distribution's name (:func:`distribution_names`, e.g.
    ``"bluerov2_heavy_alpha5"``), a TOML path, a recorded table (``to_dict()``) or a distribution."""
    if isinstance(distribution, TaskDistribution):
        return distribution
    if isinstance(distribution, dict):
        return distribution_from_dict(distribution, "distribution")
    if isinstance(distribution, str) and distribution == "default":
        return DEFAULT_DISTRIBUTION
    if isinstance(distribution, str) and not distribution.endswith(".toml") and distribution in _shipped():
        return load_distribution(_shipped()[distribution])
    if isinstance(distribution, (str, Path)):
        return load_distribution(distribution)
    raise DistributionError(f"distribution: expected 'default', a TOML path or a table, got {distribution!r:.60}")


def distribution_setting(distribution: TaskDistribution) -> str | dict:
    """What provenance records: ``"default"`` for the default distribution, else its table."""
    return "default" if distribution.is_default else distribution.to_dict()


class TaskFileError(UserInputError):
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


def sample_tasks(n: int, seed: int = 0, distribution: str | Path | dict | TaskDistribution = "default") -> list[Task]:
    """``n`` tasks from a distribution (see :func:`get_distribution`), reproducible from ``seed``."""
    dist = get_distribution(distribution)
    if int(n) != n or n < 0:
        raise UserInputError(f"n: expected a non-negative integer, got {n!r}")
    rng = np.random.default_rng(seed)
    poses = rng.uniform(dist.bounds[:, 0], dist.bounds[:, 1], size=(int(n), 6))
    weights = rng.choice(dist.weights, size=int(n))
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
    """Read and validate a task file (a regular file of at most ``fileio.MAX_TASKS_BYTES``); errors name
    the entry index and the problem."""
    text = read_text(path, MAX_TASKS_BYTES, "task file", TaskFileError)  # regular files only, capped
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as exc:  # also integers beyond 4300 digits, 100k-deep nesting
        raise TaskFileError(f"{path}: not valid JSON: {str(exc)[:120] or type(exc).__name__}") from None
    return parse_tasks(data)


def save_tasks(tasks: list[Task], path: str | Path) -> None:
    """Write a task file atomically (``fileio.atomic_write``): never half a file, never through a symlink."""
    atomic_write(path, json.dumps([t.to_dict() for t in tasks], indent=1) + "\n")
