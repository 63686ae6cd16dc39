"""The learned warm start: a small MLP, run with numpy, that predicts a near-optimal configuration.

A policy is two files side by side: ``NAME.npz`` (the weights) and ``NAME.json`` (the card:
format, architecture, inputs, outputs, normalisation, training data and commit, metrics, the
SHA-256 of the weights file and ``card_sha256``, the SHA-256 of the card's own canonical JSON).
Loading trusts neither file: every card field is validated, both hashes are checked, and each
stored array's declared dtype, shape and size are checked before it is decompressed; nothing is
unpickled. Any bad file raises :class:`PolicyLoadError` naming the file and the problem.

Its input is the HoverConfig-v0 observation of a task and its output a HoverConfig-v0 action;
:meth:`WarmStart.start` turns that into a full NLP start vector through the environment's
own decoding (vehicle position closed from the EE position, lam and thrusts from the exact
fixed-configuration LP), so the policy, the env and the solver can never disagree on layout.

A policy serves one platform: its card records the spec (name and :func:`~uvms_gym.spec.spec_hash`),
the scene and the task distribution (whose box normalises the observation) it was trained for,
and using it with another spec raises :class:`PolicyLoadError` naming both.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
import time
import zipfile
import zlib
from importlib import resources
from pathlib import Path

import numpy as np

from ..fileio import atomic_write, read_bytes
from ..optim.starts import START_SLACK, ConfigurationDecoder
from ..scene import SceneError, scene_from_dict
from ..spec import UVMSSpec, load_spec, spec_hash
from ..tasks import DistributionError, Task, distribution_from_dict

__all__ = [
    "PolicyLoadError",
    "WarmStart",
    "FORMAT",
    "START_SLACK",
    "card_sha256",
    "check_spec",
    "check_file_name",
    "check_layers",
    "mlp_forward",
    "parse_card_json",
    "policy_for_spec",
    "spec_record",
    "read_card",
    "read_npz",
    "validate_card",
]

FORMAT = "uvms_gym.warm_start/2"
# N m: the band the unactuated (roll) allocation row may be off by when a predicted configuration
# is decoded into a start. A prediction is near an optimum, not at it: its leftover roll lever
# caps lam_f well below the thrust limits the optimum reaches, and the band lets the start carry
# about the optimum's wrench. Measured on 110 suite tasks with the shipped policy: IPOPT's median
# iterations 10 (exact LP) -> 9, mean 11.1 -> 10.0. (Before the LP held its roll row to a
# tolerance, the exact decode even gave lam = 0 at most optima: 14 -> 11 then.)
_ACTIVATIONS = {"relu": lambda x: np.maximum(x, 0.0), "tanh": np.tanh}
_OUTPUTS = {"tanh": np.tanh, "clip": lambda x: np.clip(x, -1.0, 1.0)}


# Bounds checked before anything is read in full: a card is a few KB, the shipped weights 22 KB.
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


# ------------------------------------------------------------------------------ hashing
def card_sha256(card: dict) -> str:
    """SHA-256 (hex) of a card's canonical JSON (sorted keys, compact), without ``card_sha256``.

    The card stores it; with ``weights_sha256`` (the ``.npz`` bytes) it covers both files.
    """
    body = {k: v for k, v in card.items() if k != "card_sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _is_sha256(v) -> bool:
    return isinstance(v, str) and len(v) == 64 and set(v) <= _HEX


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _non_finite(value, where: str) -> str | None:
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
        found = _non_finite(v, f"{where}{k}" if k.startswith("[") else f"{where}.{k}" if where else k)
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
        if not _is_int(size) or not 1 <= size <= MAX_WIDTH:
            raise PolicyLoadError(f"{field}[{i}]: expected an integer in [1, {MAX_WIDTH}], got {size!r}")
    n_params = sum(sizes[i + 1] * (sizes[i] + 1) for i in range(len(sizes) - 1))
    if n_params > MAX_PARAMETERS:
        raise PolicyLoadError(f"{field}: {n_params} parameters, more than the limit {MAX_PARAMETERS}")
    return sizes


def check_activations(arch: dict, field: str = "architecture") -> None:
    """The hidden activation and output squashing are ones :func:`mlp_forward` knows."""
    if arch["activation"] not in _ACTIVATIONS:
        raise PolicyLoadError(f"{field}.activation: expected one of {sorted(_ACTIVATIONS)}, got {arch['activation']!r}")
    if arch["output"] not in _OUTPUTS:
        raise PolicyLoadError(f"{field}.output: expected one of {sorted(_OUTPUTS)}, got {arch['output']!r}")


def decoder_for(spec: UVMSSpec, env_kwargs: dict, numeric=None, card: dict | None = None) -> ConfigurationDecoder:
    """The decoder of the configuration env a policy was trained on (its card's ``env_kwargs``, and
    the box of its card's ``distribution``, which its observations were normalised to)."""
    kwargs = {k: env_kwargs[k] for k in ("norm", "yaw_range") if k in env_kwargs}
    if card is not None and "distribution" in card:
        kwargs["bounds"] = distribution_from_dict(card["distribution"]).bounds
    return ConfigurationDecoder(spec, numeric=numeric, **kwargs)


# ------------------------------------------------------------------------------ the platform
def spec_record(spec: UVMSSpec) -> dict:
    """What a card records of the spec a policy was trained for: its name and :func:`spec_hash`."""
    return {"name": spec.name, "sha256": spec_hash(spec)}


def _describe(record: dict) -> str:
    return f"spec {record['name']!r} (sha256 {record['sha256'][:12]})"


def check_spec(card: dict, spec: UVMSSpec, what: str = "policy") -> None:
    """Refuse a card trained for another spec than ``spec`` (or recording none): a policy decodes
    its output with the spec's joint limits and thrusters, so another platform's would be wrong,
    silently so if the shapes happened to agree.

    Raises:
        PolicyLoadError: naming both specs (name and hash prefix).
    """
    want = spec_record(spec)
    if "spec" not in card:
        raise PolicyLoadError(
            f"{what}: its card records no spec, so it cannot be checked against {_describe(want)}: retrain it "
            "(uvms-gym train --spec FILE ...)"
        )
    have = card["spec"]
    if have["sha256"] != want["sha256"]:
        raise PolicyLoadError(f"{what} was trained for {_describe(have)}, not for {_describe(want)}")


def _shipped_dir() -> Path:
    return Path(str(resources.files("uvms_gym") / "data" / "policies"))


def policy_for_spec(spec: UVMSSpec) -> Path:
    """The stem of the shipped policy trained for ``spec``: ``data/policies/warm_start`` (the default
    spec's) or ``data/policies/<dir>/warm_start`` (another platform's: a ``train`` output directory's
    ``warm_start.npz``, ``warm_start.json`` and ``expert_memory.npz`` copied there).

    Raises:
        PolicyLoadError: no shipped policy matches; the message names the spec and says how to train one.
    """
    want = spec_record(spec)
    default = _shipped_dir() / "warm_start"
    cards = [default.with_suffix(".json"), *sorted(_shipped_dir().glob("*/warm_start.json"))]
    shipped = []
    for path in cards:
        try:
            card = read_card(path)
        except PolicyLoadError:
            continue  # (a damaged shipped card is reported when it is loaded by name)
        if "spec" in card:
            if card["spec"]["sha256"] == want["sha256"]:
                return path.with_suffix("")
            shipped.append(card["spec"]["name"])
    raise PolicyLoadError(
        f"no policy was trained for {_describe(want)} (the shipped ones are for {sorted(set(shipped))}): "
        "train one with `uvms-gym train --spec FILE --distribution FILE --bc-data DATA --out DIR` "
        "and pass --policy DIR/warm_start (or problem.policy = WarmStart.load(...))"
    )


# ------------------------------------------------------------------------------ the card
def _env_parameters() -> set[str]:
    import inspect

    from ..envs.hover_config import HoverConfigEnv

    return {p for p in inspect.signature(HoverConfigEnv.__init__).parameters if p != "self"}


def _check_decoder_kwargs(kwargs: dict) -> None:
    """The env settings the decoder uses, in the ranges the env and decoder accept: checked when the
    card is loaded, not first when a solve decodes a start."""
    from ..statics import NORMS
    from ..validation import check_scalar

    if "norm" in kwargs and kwargs["norm"] not in NORMS:
        raise PolicyLoadError(f"env_kwargs.norm: expected one of {NORMS}, got {kwargs['norm']!r}")
    if "yaw_range" in kwargs:
        v = kwargs["yaw_range"]
        if not (_is_number(v) and 0 < v <= math.pi):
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
        if key in card and not _is_sha256(card[key]):
            raise PolicyLoadError(f"{key}: expected a SHA-256 hex digest, got {card[key]!r}")
    where = _non_finite(card, "")
    if where:
        raise PolicyLoadError(f"{where}: non-finite number (NaN or infinity)")


def validate_card(card) -> None:
    """Check every field of a card (types, sizes, finite values, positive scales).

    Raises:
        PolicyLoadError: the message names the field (``normalisation.obs_std[3]: ...``).
    """
    hints = {"uvms_gym.warm_start/1": " (that format did not hash its card: retrain the policy)"}
    check_card_fields(card, FORMAT, _CARD_REQUIRED, _CARD_OPTIONAL, hints)

    arch = card["architecture"]
    if not isinstance(arch, dict) or set(arch) != {"layers", "activation", "output"}:
        raise PolicyLoadError("architecture: expected an object with exactly 'layers', 'activation', 'output'")
    layers = check_layers(arch["layers"])
    check_activations(arch)

    if "env" in card and not (isinstance(card["env"], str) and _ENV_ID.fullmatch(card["env"])):
        raise PolicyLoadError(f"env: expected a uvms_gym/HoverConfig-v<N> id, got {card['env']!r}")
    if "env_kwargs" in card:
        kwargs = card["env_kwargs"]
        if not isinstance(kwargs, dict):
            raise PolicyLoadError(f"env_kwargs: expected an object, got {type(kwargs).__name__}")
        if kwargs:
            allowed = _env_parameters()
            for k, v in kwargs.items():
                if k not in allowed:
                    raise PolicyLoadError(f"env_kwargs.{k}: not a HoverConfigEnv argument (expected {sorted(allowed)})")
                if not (v is None or isinstance(v, (str, bool)) or _is_number(v)):
                    raise PolicyLoadError(f"env_kwargs.{k}: expected a string, number, boolean or null, got {v!r}")
            _check_decoder_kwargs(kwargs)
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
    if "normalisation" in card:
        norm = card["normalisation"]
        if not isinstance(norm, dict) or not set(norm) <= {"obs_mean", "obs_std"}:
            raise PolicyLoadError("normalisation: expected an object with 'obs_mean' and 'obs_std'")
        for k, v in norm.items():
            if not isinstance(v, list) or len(v) != layers[0]:
                raise PolicyLoadError(f"normalisation.{k}: expected a list of {layers[0]} numbers")
            for i, x in enumerate(v):
                if not _is_number(x):
                    raise PolicyLoadError(f"normalisation.{k}[{i}]: expected a number, got {x!r}")
                if k == "obs_std" and not x >= MIN_OBS_STD:
                    raise PolicyLoadError(f"normalisation.obs_std[{i}]: expected a scale >= {MIN_OBS_STD:g}, got {x!r}")
    for key in ("training", "metrics"):
        if key in card and not isinstance(card[key], dict):
            raise PolicyLoadError(f"{key}: expected an object, got {type(card[key]).__name__}")
    if "spec" in card:
        rec = card["spec"]
        if (
            not isinstance(rec, dict)
            or set(rec) != {"name", "sha256"}
            or not isinstance(rec["name"], str)
            or not _is_sha256(rec["sha256"])
        ):
            raise PolicyLoadError("spec: expected {'name': the spec's name, 'sha256': its spec_hash}")
    try:
        if "scene" in card:
            scene_from_dict(card["scene"], "card")
        if "distribution" in card:
            distribution_from_dict(card["distribution"], "card")
    except (SceneError, DistributionError) as exc:
        raise PolicyLoadError(str(exc).removeprefix("card: ")) from None
    if "expert_memory" in card:
        mem = card["expert_memory"]
        if (
            not isinstance(mem, dict)
            or set(mem) != {"file", "sha256"}
            or not isinstance(mem["file"], str)
            or Path(mem["file"]).name != mem["file"]
            or not _is_sha256(mem["sha256"])
        ):
            raise PolicyLoadError("expert_memory: expected {'file': a file name, 'sha256': a SHA-256 hex digest}")


def _policy_paths(path) -> tuple[Path, Path]:
    if str(path) == "default":
        base = Path(str(resources.files("uvms_gym") / "data" / "policies" / "warm_start"))
    else:
        base = Path(path)
        if base.suffix in (".npz", ".json"):
            base = base.with_suffix("")
    return base.with_suffix(".npz"), base.with_suffix(".json")


def _read_bounded(path: Path, limit: int, what: str) -> bytes:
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


def read_card(path="default") -> dict:
    """The validated card of a policy (``path`` as in :meth:`WarmStart.load`), its own hash checked.

    Raises:
        PolicyLoadError: the card is missing, too large, not JSON, has a bad field, or its content
            does not match its ``card_sha256``.
    """
    _, card_path = _policy_paths(path)
    raw = _read_bounded(card_path, MAX_CARD_BYTES, "policy card")
    card = parse_card_json(raw, card_path)
    try:
        validate_card(card)
    except PolicyLoadError as exc:
        raise PolicyLoadError(f"{card_path}: {exc}") from None
    if card_sha256(card) != card["card_sha256"]:
        raise PolicyLoadError(
            f"{card_path}: the card's content does not match its card_sha256: edited or corrupted card"
        )
    return card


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
        names = [i.filename for i in infos]
        for name in names:
            if names.count(name) > 1:
                raise bad(f"member {name!r} appears twice")
            if not name.endswith(".npy") or name[:-4] not in expected:
                raise bad(f"unexpected member {name!r} (expected {sorted(k + '.npy' for k in expected)})")
        for key in expected:
            if f"{key}.npy" not in names:
                raise bad(f"missing array {key!r}")
        headers = {}
        for info in infos:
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
                raise bad(
                    f"array {key!r} declares shape {shape}, expected {tuple('*' if w is None else w for w in want)}"
                )
            count = math.prod(shape)
            if count > MAX_MEMBER_ELEMENTS:
                raise bad(f"array {key!r} declares {count} values, more than the limit {MAX_MEMBER_ELEMENTS}")
            if info.file_size != header_len + count * dtype.itemsize:
                raise bad(
                    f"member {info.filename!r} is {info.file_size} bytes, expected {header_len + count * dtype.itemsize}"
                    f" for its header and shape {shape}"
                )
            headers[key] = (info, shape, fortran, dtype, count)
        arrays = {}
        for key, (info, shape, fortran, dtype, count) in headers.items():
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
            arrays[key] = arr.astype(np.float64)
    return arrays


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
        self._decoder: ConfigurationDecoder | None = None
        self._checked: UVMSSpec | None = None  # the last spec check_spec passed (checked once per spec)

    # ------------------------------------------------------------------------------ files
    @classmethod
    def load(cls, path: str | Path = "default", spec: UVMSSpec | str | None = None) -> WarmStart:
        """Load ``path`` (``.npz``/``.json`` or the stem) or the shipped ``"default"`` policy.

        With ``spec`` (a :class:`UVMSSpec`, a shipped name or a TOML path) the policy must have been
        trained for it (:func:`check_spec`); ``"default"`` is then the shipped policy for that spec
        (:func:`policy_for_spec`).

        Nothing is trusted before it is checked: the card's size, every field
        (:func:`validate_card`) and its own SHA-256 (:func:`card_sha256`); then the weights' size
        and SHA-256 (recorded in the card), and every array's declared dtype, shape and size
        before it is decompressed (:func:`read_npz`). Nothing is unpickled.

        Raises:
            PolicyLoadError: a file is missing, too large, unreadable or corrupted, a card field
                is wrong, a hash or a shape does not match the card, or the format is unknown;
                the message names the file and the problem.
        """
        if spec is not None:
            spec = spec if isinstance(spec, UVMSSpec) else load_spec(spec)
            if str(path) == "default":
                path = policy_for_spec(spec)
        npz, card_path = _policy_paths(path)
        card = read_card(path)
        raw = _read_bounded(npz, MAX_NPZ_BYTES, "policy weights file")
        digest = hashlib.sha256(raw).hexdigest()
        if card["weights_sha256"] != digest:
            raise PolicyLoadError(
                f"{npz}: SHA-256 {digest[:12]}... does not match the card: corrupted or mismatched weights"
            )
        sizes = card["architecture"]["layers"]
        expected = {}
        for i in range(len(sizes) - 1):
            expected[f"W{i}"], expected[f"b{i}"] = (sizes[i + 1], sizes[i]), (sizes[i + 1],)
        arrays = read_npz(raw, npz, expected, "weights")
        weights = [(arrays[f"W{i}"], arrays[f"b{i}"]) for i in range(len(sizes) - 1)]
        if spec is not None:  # (after the integrity checks: a damaged file is reported as such first)
            check_spec(card, spec, f"policy {card_path}")
        return cls(weights, card)

    def save(self, path: str | Path) -> Path:
        """Write ``path.npz`` and ``path.json``; the card gets the weights' SHA-256 and its own.

        Raises:
            ValueError: the card has a bad field (checked before anything is written).
        """
        base = Path(path).with_suffix("")
        card = dict(self.card, format=FORMAT, weights_sha256="0" * 64, card_sha256="0" * 64)
        try:
            validate_card(card)
        except PolicyLoadError as exc:
            raise ValueError(f"cannot save the policy: card {exc}") from None
        base.parent.mkdir(parents=True, exist_ok=True)
        arrays = {}
        for i, (W, b) in enumerate(self.weights):
            arrays[f"W{i}"], arrays[f"b{i}"] = W.astype(np.float32), b.astype(np.float32)
        npz = base.with_suffix(".npz")
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        atomic_write(npz, buf.getvalue())
        card["weights_sha256"] = hashlib.sha256(buf.getvalue()).hexdigest()
        card["card_sha256"] = card_sha256(card)
        self.card = card
        atomic_write(base.with_suffix(".json"), json.dumps(card, indent=1, allow_nan=False) + "\n")
        return npz

    # -------------------------------------------------------------------------- inference
    def predict(self, obs) -> np.ndarray:
        """HoverConfig-v0 action(s) for observation(s)."""
        x = (np.asarray(obs, dtype=np.float64) - self.obs_mean) / self.obs_std
        return mlp_forward(x, self.weights, self.activation, self.output)

    def decoder(self, spec: UVMSSpec, numeric=None) -> ConfigurationDecoder:
        """The action decoder for ``spec`` with the card's env settings (norm, yaw range, task box),
        kept for reuse. Refuses a spec the policy was not trained for (:func:`check_spec`)."""
        if self._checked is not spec:
            check_spec(self.card, spec)
            self._checked = spec
        if self._decoder is None or self._decoder.spec is not spec:
            self._decoder = decoder_for(spec, self.card.get("env_kwargs", {}), numeric, self.card)
        return self._decoder

    def configuration(self, task: Task, spec: UVMSSpec | None = None):
        """(eta, q, lam, thrust) predicted for a task (lam and thrusts from the fixed-configuration
        LP, its roll row relaxed by :data:`START_SLACK`)."""
        dec = self.decoder(spec if spec is not None else load_spec())  # (refused unless trained for it)
        a = self.predict(dec.observation(task)[0])
        return dec.decode(task, np.clip(a, -1.0, 1.0), slack=START_SLACK)

    def start(self, problem, task: Task) -> np.ndarray:
        """A full start vector for ``problem`` (its own layout) at ``task``."""
        dec = self.decoder(problem.spec, problem.numeric)
        return dec.start(problem, task, self.predict(dec.observe(task)))

    def inference_time(self, n: int = 2000) -> float:
        """Median seconds per single-observation forward pass (measured)."""
        obs = np.zeros(self.weights[0][0].shape[1])
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            self.predict(obs)
            times.append(time.perf_counter() - t0)
        return float(np.median(times))
