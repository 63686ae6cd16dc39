"""Input validation, the package's bottom layer: one place for the checks every layer applies.

User input (spec files, task files, CLI arguments, env options, API arguments) is turned into
float arrays here, or refused with a :class:`~uvms_gym.errors.UserInputError` (a ``ValueError``)
whose message starts with the name of the bad field, so that nothing malformed reaches CasADi, Pinocchio or MuJoCo. Booleans and strings are
not numbers (``True`` or ``"148.5"`` are refused, although numpy would convert them), integers
too large for a float are refused rather than overflowing, and so are non-finite values.
Input files are read through :mod:`uvms_gym.fileio` (regular files only, size-capped).
"""

from __future__ import annotations

import math
import numbers as _numbers
import sys

import numpy as np

from .errors import UserInputError
from .fileio import MAX_CONFIG_BYTES, read_text

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "TOLERANCE",
    "UserInputError",
    "is_int",
    "MAX_MAGNITUDE",
    "as_numbers",
    "check_vector",
    "check_configuration",
    "check_scalar",
    "check_axis",
    "check_weight",
    "wrap_angle",
    "floats",
    "check_inertia",
    "parse_toml",
    "read_toml_table",
]


# The violation (SI units: m, rad, N, N m) below which a constraint counts as met: what every
# reported success is verified to, and what the fast statics hold their equality rows to.
TOLERANCE = 1e-6
# No physical quantity of a UVMS (m, kg, N, N m, kg m^2, ...) comes near this; larger is a typo. Spec
# TOML numbers and URDF numbers alike are held to it.
MAX_MAGNITUDE = 1e6
# Relative slack of the triangle inequality A + B >= C on principal moments: rounding, not physics
# (a thin rod or a flat plate sits on the boundary and must not fall off it by an ulp).
_TRIANGLE_SLACK = 1e-9
_MAX_TOML_DEPTH = 32  # as as_numbers' nesting bound


def is_int(v) -> bool:
    """A Python integer that is not a bool (JSON and TOML integers: counts, indices, seeds)."""
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(x) -> bool:
    return isinstance(x, _numbers.Real) and not isinstance(x, (bool, np.bool_))


def as_numbers(value, name: str, expected: str = "numbers") -> np.ndarray:
    """``value`` (a number, a nested list/tuple of numbers, or a numeric array) as a float array.

    Raises ValueError naming ``name`` for booleans, strings, None, ragged or non-numeric
    containers and integers beyond the float range; non-finite values pass (see check_vector).
    """
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            raise UserInputError(f"{name}: expected {expected}, got an array of {value.dtype}")
        with np.errstate(over="raise"):
            try:
                return value.astype(float)
            except FloatingPointError:
                raise UserInputError(f"{name}: value beyond the float range") from None
    stack = [(value, 0)]
    while stack:  # iterative, so 100k-deep nesting cannot exhaust the recursion limit
        x, depth = stack.pop()
        if isinstance(x, (list, tuple)):
            if depth >= 32:
                raise UserInputError(f"{name}: expected {expected}, got lists nested more than 32 deep")
            stack.extend((y, depth + 1) for y in x)
        elif not _is_number(x):
            raise UserInputError(f"{name}: expected {expected}, got {_short(x)}")
    try:
        arr = np.asarray(value, dtype=float)
    except OverflowError:
        raise UserInputError(f"{name}: value beyond the float range") from None
    except (TypeError, ValueError, RecursionError):
        raise UserInputError(f"{name}: expected {expected}, got a ragged {_short(value)}") from None
    return arr


def _short(x, limit: int = 60) -> str:
    try:
        text = repr(x)
    except RecursionError:  # a container nested beyond the recursion limit
        return f"a {type(x).__name__} nested too deeply"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def check_vector(value, length: int, name: str) -> np.ndarray:
    """``value`` as a finite float vector of ``length``, or a ValueError naming ``name``.

    What the solvers pass (a float64 array of the right shape) takes a fast path returning the
    array itself, as ``np.asarray`` would: a float sum is finite only if every term is, so NaN and
    infinity never pass it (an overflowing sum just takes the full check).
    """
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (length,):
        if math.isfinite(sum(value.tolist())):
            return value
    arr = as_numbers(value, name, f"{length} numbers")
    if arr.shape != (length,):
        raise UserInputError(f"{name}: expected shape ({length},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise UserInputError(f"{name}: non-finite value in {arr.tolist()}")
    return arr


def check_configuration(eta, q, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Validated vehicle pose ``eta`` (6,) and joint vector ``q`` (n,)."""
    return check_vector(eta, 6, "eta"), check_vector(q, n, "q")


def check_scalar(value, name: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    """A finite real number within [lo, hi] (bool and numeric strings refused), as a float."""
    if not _is_number(value):
        raise UserInputError(f"{name}: expected a number, got {_short(value)}")
    try:
        x = float(value)
    except OverflowError:
        raise UserInputError(f"{name}: value beyond the float range") from None
    if not math.isfinite(x):
        raise UserInputError(f"{name}: expected a finite number, got {x}")
    if not lo <= x <= hi:
        raise UserInputError(f"{name}: expected a number in [{lo:g}, {hi:g}], got {x:g}")
    return x


def check_axis(axis, name: str) -> np.ndarray:
    """A non-zero 3-vector, normalised."""
    a = check_vector(axis, 3, name)
    norm = float(np.linalg.norm(a))
    if norm < 1e-9:
        raise UserInputError(f"{name}: must be non-zero")
    return a / norm


def check_weight(w, name: str = "w") -> float:
    """The force/moment weight w of the objective (thesis eqs. 3.7-3.9), in [0, 1]."""
    return check_scalar(w, name, 0.0, 1.0)


def wrap_angle(a: float) -> float:
    """An angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def floats(values) -> list[float] | None:
    """A numpy array (or None) as a JSON-ready list of Python floats (or None)."""
    return None if values is None else np.asarray(values, dtype=float).ravel().tolist()


def check_inertia(
    inertia, name: str, floor: float = 0.0, floor_note: str = "", error: type[ValueError] = UserInputError
) -> np.ndarray:
    """The ascending principal moments of a 3x3 inertia about a centre of mass, or ``error`` naming ``name``.

    Every rigid body's inertia is positive semi-definite and its principal moments satisfy the
    triangle inequality A + B >= C (equality is a flat plate or a thin rod); MuJoCo refuses a body
    that breaks it. ``floor`` > 0 (a moving body) also asks every moment to reach ``floor``: a zero
    or singular inertia there leaves a joint with no inertia, a singular mass matrix. ``floor_note``
    says where the floor comes from.
    """
    matrix = np.asarray(inertia, dtype=float)
    moments = np.linalg.eigvalsh(0.5 * (matrix + matrix.T))
    if moments[0] < -1e-12:
        raise error(f"{name}: not positive semi-definite (principal moments {_g(moments)})")
    a, b, c = moments
    if a + b < c * (1.0 - _TRIANGLE_SLACK):
        raise error(
            f"{name}: principal moments {_g(moments)} break the triangle inequality A + B >= C"
            " (no rigid body has this inertia)"
        )
    if floor > 0 and a < floor:
        kind = "singular" if a <= 0 else "nearly singular"
        note = f" ({floor_note})" if floor_note else ""
        raise error(f"{name}: {kind}, smallest principal moment {a:.3g} kg m^2 is below {floor:.3g}{note}")
    return moments


def _g(values) -> str:
    return "[" + ", ".join(f"{float(v):.4g}" for v in values) + "]"


def parse_toml(text: str, source: str, error: type[ValueError] = UserInputError) -> dict:
    """``tomllib.loads(text)``, or one-line ``error`` naming ``source`` for anything it refuses.

    Beyond malformed TOML that is arrays or inline tables nested deeper than tomllib's recursion
    can go (RecursionError), integers beyond Python's 4300 digits (a plain ValueError), and tables
    or arrays nested more than 32 deep (no config file nests more than 4; deeper is an attack).
    """
    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise error(f"{source}: not valid TOML: arrays or inline tables nested too deeply") from None
    except ValueError as exc:  # tomllib.TOMLDecodeError is one
        message = " ".join(str(exc).split()) or type(exc).__name__
        raise error(f"{source}: not valid TOML: {message[:200]}") from None
    stack = [(data, 0)]
    while stack:  # dotted keys (a.a.a... = 1) nest tables without recursion: 3000 deep breaks repr()
        value, depth = stack.pop()
        if isinstance(value, (dict, list)):
            if depth >= _MAX_TOML_DEPTH:
                raise error(f"{source}: tables or arrays nested more than {_MAX_TOML_DEPTH} deep")
            stack.extend((v, depth + 1) for v in (value.values() if isinstance(value, dict) else value))
    return data


def read_toml_table(path, table: str, what: str, error: type[ValueError] = UserInputError) -> dict:
    """The one ``[table]`` of a TOML file (a scene, a task distribution), or ``error`` naming the problem.

    ``what`` names the file's kind in the messages ("scene", "distribution"). The file must be a
    regular file of at most ``fileio.MAX_CONFIG_BYTES`` (a FIFO or ``/dev/zero`` is refused at once).
    """
    text = read_text(path, MAX_CONFIG_BYTES, f"{what} file", error)
    data = parse_toml(text, str(path), error)
    if table not in data:
        raise error(f"{path}: {table}: missing [{table}] table")
    extra = sorted(set(data) - {table})
    if extra:
        raise error(f"{path}: {extra[0]}: unknown top-level key (a {what} file holds one [{table}] table)")
    return data[table]
