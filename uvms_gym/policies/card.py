"""Policy card and weights-file validation, shared by the warm-start policy card and the RL agent card.

A card is a policy's JSON description (format, architecture, both files' SHA-256 digests, what it
was trained on); its weights are an ``.npz``. Nothing is trusted before it is checked: a card's
size, nesting and every field (:func:`check_card_fields`, :func:`validate_card`), its own hash
(:func:`card_sha256`), and each stored array's declared dtype, shape and size before it is
decompressed (:func:`read_npz`); nothing is unpickled. Any bad file raises
:class:`PolicyLoadError` naming the file and the problem.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
import zipfile
import zlib
from pathlib import Path

import numpy as np

from ..errors import UserInputError
from ..fileio import read_bytes
from ..scene import SceneError, scene_from_dict
from ..tasks import DistributionError, distribution_from_dict
from ..validation import is_int

__all__ = [
    "ACTIVATIONS",
    "FORMAT",
    "MAX_CARD_BYTES",
    "MAX_JSON_DEPTH",
    "MAX_LAYERS",
    "MAX_MEMBER_ELEMENTS",
    "MAX_NPZ_BYTES",
    "MAX_PARAMETERS",
    "MAX_WIDTH",
    "MIN_OBS_STD",
    "OUTPUTS",
    "PolicyLoadError",
    "card_sha256",
    "check_activations",
    "check_architecture",
    "check_card_fields",
    "check_file_name",
    "check_layers",
    "check_objects",
    "is_number",
    "is_sha256",
    "non_finite",
    "parse_card_json",
    "read_bounded",
    "read_npz",
    "validate_card",
]

FORMAT = "uvms_gym.warm_start/2"
# The hidden activations and output squashings a card may name (numpy; run by ``mlp_forward``).
ACTIVATIONS = {"relu": lambda x: np.maximum(x, 0.0), "tanh": np.tanh}
OUTPUTS = {"tanh": np.tanh, "clip": lambda x: np.clip(x, -1.0, 1.0)}


# Bounds checked before anything is read in full.
MAX_CARD_BYTES = 1 << 20
MAX_NPZ_BYTES = 64 << 20
MAX_LAYERS = 16
MAX_WIDTH = 4096
MAX_PARAMETERS = 1 << 22  # floats over all layers
MAX_MEMBER_ELEMENTS = 1 << 24  # floats in one stored array (the memory: rows x columns)
MIN_OBS_STD = 1e-8
MAX_JSON_DEPTH = 32  # a card is 4 levels deep; deeper nesting is refused before anything walks it
_DTYPES = (np.dtype("<f4"), np.dtype("<f8"))
_CARD_REQUIRED = ("format", "architecture", "weights_sha256", "card_sha256")
_CARD_OPTIONAL = (
    "env",
    "env_kwargs",
    "spec",
    "scene",
    "distribution",
    "inputs",
    "outputs",
    "normalisation",
    "training",
    "metrics",
    "expert_memory",
)
_ENV_ID = re.compile(r"uvms_gym/HoverConfig-v[0-9]+")  # every version decodes through HoverConfigEnv
_HEX = frozenset("0123456789abcdef")


class PolicyLoadError(UserInputError):
    """A policy file is missing, corrupted, or does not match its card."""


# ------------------------------------------------------------------------------ hashing
def card_sha256(card: dict) -> str:
    """SHA-256 (hex) of a card's canonical JSON (sorted keys, compact), without ``card_sha256``.

    The card stores it; with ``weights_sha256`` (the ``.npz`` bytes) it covers both files.
    """
    body = {k: v for k, v in card.items() if k != "card_sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def is_sha256(v) -> bool:
    return isinstance(v, str) and len(v) == 64 and set(v) <= _HEX


def is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def non_finite(value, where: str) -> str | None:
    """The path of the first non-finite number in a parsed JSON value (None if there is none)."""
    if isinstance(value, float) and not math.isfinite(value):
        return where
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, list):
        items = ((f"[{i}]", v) for i, v in enumerate(value))
    else:
        return None
    for k, v in items:
        found = non_finite(v, f"{where}{k}" if k.startswith("[") else f"{where}.{k}" if where else k)
        if found:
            return found
    return None


def _parse_json_object(raw: bytes) -> dict:
    def no_duplicates(pairs):
        out = {}
        for k, v in pairs:
            if k in out:
                raise ValueError(f"duplicate key {k!r}")
            out[k] = v
        return out

    data = json.loads(raw.decode("utf-8"), object_pairs_hook=no_duplicates)
    if not isinstance(data, dict):
        raise ValueError(f"expected a JSON object, got {type(data).__name__}")
    return data


def _too_deep(value, limit: int) -> bool:
    """Whether a parsed JSON value nests more than ``limit`` containers (walked without recursion)."""
    stack = [(value, 1)]
    while stack:
        v, depth = stack.pop()
        if isinstance(v, (dict, list)):
            if depth > limit:
                return True
            stack.extend((x, depth + 1) for x in (v.values() if isinstance(v, dict) else v))
    return False


def parse_card_json(raw: bytes, path, what: str = "card") -> dict:
    """A card's bytes as a JSON object: UTF-8, no duplicate keys, at most :data:`MAX_JSON_DEPTH` levels.

    Shared by every card reader (warm-start policies, RL agents), so a deep or malformed card gives
    the same one-line :class:`PolicyLoadError` (never ``RecursionError``) whichever file it is.
    """
    try:
        card = _parse_json_object(raw)
    except RecursionError:
        raise PolicyLoadError(f"{path}: unreadable {what} (nested deeper than {MAX_JSON_DEPTH} levels)") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise PolicyLoadError(f"{path}: unreadable {what} ({exc})") from None
    if _too_deep(card, MAX_JSON_DEPTH):
        raise PolicyLoadError(f"{path}: unreadable {what} (nested deeper than {MAX_JSON_DEPTH} levels)")
    return card


def check_file_name(value, field: str) -> str:
    """A plain file name beside the card (no directory part, no ``..``, no NUL), or PolicyLoadError naming ``field``."""
    if (
        not isinstance(value, str)
        or not value
        or value in (".", "..")
        or "\x00" in value
        or "/" in value
        or "\\" in value
        or Path(value).name != value
        or len(value) > 255
    ):
        raise PolicyLoadError(f"{field}: expected a file name beside the card, got {value!r}")
    return value


def check_layers(sizes, field: str = "architecture.layers") -> list[int]:
    """Layer widths (input, hidden..., output) within :data:`MAX_LAYERS`, :data:`MAX_WIDTH` and
    :data:`MAX_PARAMETERS`, or PolicyLoadError naming ``field`` (and the index)."""
    if not isinstance(sizes, list) or not 2 <= len(sizes) <= MAX_LAYERS + 1:
        raise PolicyLoadError(f"{field}: expected a list of 2 to {MAX_LAYERS + 1} sizes, got {sizes!r}")
    for i, size in enumerate(sizes):
        if not is_int(size) or not 1 <= size <= MAX_WIDTH:
            raise PolicyLoadError(f"{field}[{i}]: expected an integer in [1, {MAX_WIDTH}], got {size!r}")
    n_params = sum(sizes[i + 1] * (sizes[i] + 1) for i in range(len(sizes) - 1))
    if n_params > MAX_PARAMETERS:
        raise PolicyLoadError(f"{field}: {n_params} parameters, more than the limit {MAX_PARAMETERS}")
    return sizes


def check_activations(arch: dict, field: str = "architecture") -> None:
    """The hidden activation and output squashing are ones :func:`mlp_forward` knows."""
    if arch["activation"] not in ACTIVATIONS:
        raise PolicyLoadError(f"{field}.activation: expected one of {sorted(ACTIVATIONS)}, got {arch['activation']!r}")
    if arch["output"] not in OUTPUTS:
        raise PolicyLoadError(f"{field}.output: expected one of {sorted(OUTPUTS)}, got {arch['output']!r}")


# ------------------------------------------------------------------------------ the card
def _env_parameters() -> set[str]:
    import inspect

    from ..envs.hover_config import HoverConfigEnv

    return {p for p in inspect.signature(HoverConfigEnv).parameters if p != "self"}


def _check_decoder_kwargs(kwargs: dict) -> None:
    """The env settings the decoder uses, in the ranges the env and decoder accept: checked when the
    card is loaded, not first when a solve decodes a start."""
    from ..statics import NORMS
    from ..validation import check_scalar

    if "norm" in kwargs and kwargs["norm"] not in NORMS:
        raise PolicyLoadError(f"env_kwargs.norm: expected one of {NORMS}, got {kwargs['norm']!r}")
    if "yaw_range" in kwargs:
        v = kwargs["yaw_range"]
        if not (is_number(v) and 0 < v <= math.pi):
            raise PolicyLoadError(f"env_kwargs.yaw_range: expected a number in (0, pi], got {v!r}")
        try:
            check_scalar(v, "env_kwargs.yaw_range", 1e-9, math.pi)
        except ValueError as exc:
            raise PolicyLoadError(str(exc)) from None


def check_card_fields(card, fmt: str, required, optional, hints: dict[str, str] | None = None) -> None:
    """The checks every card shares: a JSON object of format ``fmt``, only known fields, all required
    ones, SHA-256 digests where named, and no non-finite number; ``hints`` add advice per old format.

    Raises:
        PolicyLoadError: naming the field.
    """
    if not isinstance(card, dict):
        raise PolicyLoadError(f"the card must be a JSON object, got {type(card).__name__}")
    got = card.get("format")
    if got != fmt:
        hint = (hints or {}).get(got, "") if isinstance(got, str) else ""
        raise PolicyLoadError(f"format: unknown {got!r}, expected {fmt!r}{hint}")
    for key in card:
        if key not in required and key not in optional:
            raise PolicyLoadError(f"unknown card field {key!r} (expected {sorted([*required, *optional])})")
    for key in required:
        if key not in card:
            raise PolicyLoadError(f"missing card field {key!r}")
    for key in ("weights_sha256", "card_sha256"):
        if key in card and not is_sha256(card[key]):
            raise PolicyLoadError(f"{key}: expected a SHA-256 hex digest, got {card[key]!r}")
    where = non_finite(card, "")
    if where:
        raise PolicyLoadError(f"{where}: non-finite number (NaN or infinity)")


def check_architecture(card: dict) -> dict:
    """The card's ``architecture`` object, with exactly ``layers``, ``activation`` and ``output``."""
    arch = card["architecture"]
    if not isinstance(arch, dict) or set(arch) != {"layers", "activation", "output"}:
        raise PolicyLoadError("architecture: expected an object with exactly 'layers', 'activation', 'output'")
    return arch


def check_objects(card: dict, keys=("training", "metrics")) -> None:
    """Each of ``keys`` the card has is a JSON object (free-form records: training, metrics)."""
    for key in keys:
        if key in card and not isinstance(card[key], dict):
            raise PolicyLoadError(f"{key}: expected an object, got {type(card[key]).__name__}")


def _check_hover_env(card: dict) -> None:
    """``env`` a HoverConfig id; ``env_kwargs`` HoverConfigEnv arguments of plain values the decoder accepts."""
    if "env" in card and not (isinstance(card["env"], str) and _ENV_ID.fullmatch(card["env"])):
        raise PolicyLoadError(f"env: expected a uvms_gym/HoverConfig-v<N> id, got {card['env']!r}")
    if "env_kwargs" not in card:
        return
    kwargs = card["env_kwargs"]
    if not isinstance(kwargs, dict):
        raise PolicyLoadError(f"env_kwargs: expected an object, got {type(kwargs).__name__}")
    if kwargs:
        allowed = _env_parameters()
        for k, v in kwargs.items():
            if k not in allowed:
                raise PolicyLoadError(f"env_kwargs.{k}: not a HoverConfigEnv argument (expected {sorted(allowed)})")
            if not (v is None or isinstance(v, (str, bool)) or is_number(v)):
                raise PolicyLoadError(f"env_kwargs.{k}: expected a string, number, boolean or null, got {v!r}")
        _check_decoder_kwargs(kwargs)


def _check_io(card: dict, layers: list[int]) -> None:
    """``inputs`` / ``outputs``: name, size (the architecture's) and layout."""
    for key, size in (("inputs", layers[0]), ("outputs", layers[-1])):
        if key not in card:
            continue
        io = card[key]
        if not isinstance(io, dict) or not set(io) <= {"name", "size", "layout"}:
            raise PolicyLoadError(f"{key}: expected an object with 'name', 'size', 'layout'")
        for k in ("name", "layout"):
            if k in io and not isinstance(io[k], str):
                raise PolicyLoadError(f"{key}.{k}: expected a string, got {io[k]!r}")
        if "size" in io and io["size"] != size:
            raise PolicyLoadError(f"{key}.size: {io['size']!r} does not match the architecture's {size}")


def _check_normalisation(card: dict, n_in: int) -> None:
    """``normalisation``: ``n_in`` numbers each of ``obs_mean`` and ``obs_std`` (positive scales)."""
    if "normalisation" not in card:
        return
    norm = card["normalisation"]
    if not isinstance(norm, dict) or not set(norm) <= {"obs_mean", "obs_std"}:
        raise PolicyLoadError("normalisation: expected an object with 'obs_mean' and 'obs_std'")
    for k, v in norm.items():
        if not isinstance(v, list) or len(v) != n_in:
            raise PolicyLoadError(f"normalisation.{k}: expected a list of {n_in} numbers")
        for i, x in enumerate(v):
            if not is_number(x):
                raise PolicyLoadError(f"normalisation.{k}[{i}]: expected a number, got {x!r}")
            if k == "obs_std" and not x >= MIN_OBS_STD:
                raise PolicyLoadError(f"normalisation.obs_std[{i}]: expected a scale >= {MIN_OBS_STD:g}, got {x!r}")


def _check_platform(card: dict) -> None:
    """``spec`` (name and hash), ``scene`` and ``distribution`` (their own validators)."""
    if "spec" in card and not _is_record(card["spec"], name=lambda v: isinstance(v, str), sha256=is_sha256):
        raise PolicyLoadError("spec: expected {'name': the spec's name, 'sha256': its spec_hash}")
    try:
        if "scene" in card:
            scene_from_dict(card["scene"], "card")
        if "distribution" in card:
            distribution_from_dict(card["distribution"], "card")
    except (SceneError, DistributionError) as exc:
        raise PolicyLoadError(str(exc).removeprefix("card: ")) from None


def _is_file_name(v) -> bool:
    return isinstance(v, str) and Path(v).name == v


def _is_record(value, **fields) -> bool:
    """Whether ``value`` is an object with exactly ``fields``, each passing its check."""
    return isinstance(value, dict) and set(value) == set(fields) and all(ok(value[k]) for k, ok in fields.items())


def _check_expert_memory(card: dict) -> None:
    """``expert_memory``: a file name beside the card and its SHA-256."""
    if "expert_memory" in card and not _is_record(card["expert_memory"], file=_is_file_name, sha256=is_sha256):
        raise PolicyLoadError("expert_memory: expected {'file': a file name, 'sha256': a SHA-256 hex digest}")


def validate_card(card) -> None:
    """Check every field of a warm-start card (types, sizes, finite values, positive scales).

    Raises:
        PolicyLoadError: the message names the field (``normalisation.obs_std[3]: ...``).
    """
    hints = {"uvms_gym.warm_start/1": " (that format did not hash its card: retrain the policy)"}
    check_card_fields(card, FORMAT, _CARD_REQUIRED, _CARD_OPTIONAL, hints)
    arch = check_architecture(card)
    layers = check_layers(arch["layers"])
    check_activations(arch)
    _check_hover_env(card)
    _check_io(card, layers)
    _check_normalisation(card, layers[0])
    check_objects(card)
    _check_platform(card)
    _check_expert_memory(card)


def read_bounded(path: Path, limit: int, what: str) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (a FIFO or device is refused unread)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise PolicyLoadError(f"{what} missing: {path}") from None
    except OSError as exc:
        raise PolicyLoadError(f"{path}: unreadable {what} ({exc.strerror or exc})") from None
    if st.st_size > limit:
        raise PolicyLoadError(f"{path}: {st.st_size} bytes, more than the {limit} a {what} may have")
    return read_bytes(path, limit, what, PolicyLoadError)


# ------------------------------------------------------------------------------ arrays
_ZIP_ERRORS = (
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    zlib.error,
    EOFError,
    OSError,
    ValueError,
    KeyError,
    NotImplementedError,
    RuntimeError,
    OverflowError,
)


_CORRUPT = (zipfile.BadZipFile, zlib.error, EOFError, OSError)


def _npy_header(fh) -> tuple[tuple, bool, np.dtype]:
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(fh, max_header_size=4096)
    if version == (2, 0):
        return np.lib.format.read_array_header_2_0(fh, max_header_size=4096)
    raise ValueError(f"unsupported .npy format version {version}")


def _check_member_names(names: list[str], expected: dict, bad) -> None:
    """Exactly one ``<name>.npy`` member per expected array."""
    for name in names:
        if names.count(name) > 1:
            raise bad(f"member {name!r} appears twice")
        if not name.endswith(".npy") or name[:-4] not in expected:
            raise bad(f"unexpected member {name!r} (expected {sorted(k + '.npy' for k in expected)})")
    for key in expected:
        if f"{key}.npy" not in names:
            raise bad(f"missing array {key!r}")


def _member_header(archive: zipfile.ZipFile, info: zipfile.ZipInfo, expected: dict, bad) -> tuple:
    """(info, shape, fortran, dtype, count) of a member whose ``.npy`` header was checked: plain or
    deflated, float dtype, the expected shape, bounded size, and a declared size of header plus data."""
    key = info.filename[:-4]
    if info.flag_bits & 0x1:
        raise bad(f"member {info.filename!r} is encrypted")
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise bad(f"member {info.filename!r} uses an unsupported compression ({info.compress_type})")
    try:
        with archive.open(info) as fh:
            shape, fortran, dtype = _npy_header(fh)
            header_len = fh.tell()
    except _CORRUPT as exc:  # (a stored member's CRC is checked as soon as it is buffered)
        raise bad(f"member {info.filename!r}: corrupted data ({exc})") from None
    except _ZIP_ERRORS as exc:
        raise bad(f"member {info.filename!r}: bad .npy header ({exc})") from None
    if dtype not in _DTYPES:
        raise bad(f"array {key!r} has dtype {dtype}, expected float32 or float64 (pickled objects are refused)")
    want = expected[key]
    if len(shape) != len(want) or any(w is not None and s != w for s, w in zip(shape, want, strict=False)):
        raise bad(f"array {key!r} declares shape {shape}, expected {tuple('*' if w is None else w for w in want)}")
    count = math.prod(shape)
    if count > MAX_MEMBER_ELEMENTS:
        raise bad(f"array {key!r} declares {count} values, more than the limit {MAX_MEMBER_ELEMENTS}")
    if info.file_size != header_len + count * dtype.itemsize:
        raise bad(
            f"member {info.filename!r} is {info.file_size} bytes, expected {header_len + count * dtype.itemsize}"
            f" for its header and shape {shape}"
        )
    return info, shape, fortran, dtype, count


def _member_array(archive: zipfile.ZipFile, key: str, header: tuple, bad) -> np.ndarray:
    """A checked member's data: exactly the declared size, CRC checked, finite, as float64."""
    info, shape, fortran, dtype, count = header
    try:
        with archive.open(info) as fh:
            _npy_header(fh)
            data = fh.read(count * dtype.itemsize)
            rest = fh.read(1)  # reaching the end checks the member's CRC
    except _ZIP_ERRORS as exc:
        raise bad(f"member {info.filename!r}: corrupted data ({exc})") from None
    if len(data) != count * dtype.itemsize or rest:
        raise bad(f"member {info.filename!r}: truncated or padded data")
    arr = np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")
    if not np.all(np.isfinite(arr)):
        raise bad(f"array {key!r} has non-finite values")
    return arr.astype(np.float64)


def read_npz(raw: bytes, path: Path, expected: dict, what: str) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` (its bytes ``raw``), each checked before its data is read.

    ``expected`` maps each array name to its shape, with ``None`` for a free dimension. Members
    must be exactly those names; every member's ``.npy`` header must declare float32 or float64
    (no object arrays: nothing is unpickled), the expected shape and at most
    :data:`MAX_MEMBER_ELEMENTS` values, and the archive's declared size must be exactly that
    header plus data; only then is the member decompressed.

    Raises:
        PolicyLoadError: naming the member and the problem.
    """

    def bad(msg: str) -> PolicyLoadError:
        return PolicyLoadError(f"{path}: unreadable {what}: {msg}")

    try:
        archive = zipfile.ZipFile(io.BytesIO(raw))
    except _ZIP_ERRORS as exc:
        raise bad(f"not an npz (zip) archive ({exc})") from None
    with archive:
        infos = archive.infolist()
        _check_member_names([i.filename for i in infos], expected, bad)
        headers = {info.filename[:-4]: _member_header(archive, info, expected, bad) for info in infos}
        return {key: _member_array(archive, key, header, bad) for key, header in headers.items()}
