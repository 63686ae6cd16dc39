"""The learned warm start: a small MLP, run with numpy, that predicts a near-optimal configuration.

A policy is two files side by side: ``NAME.npz`` (the weights) and ``NAME.json`` (the card:
format, architecture, inputs, outputs, normalisation, training data and commit, metrics, the
SHA-256 of the weights file and ``card_sha256``, the SHA-256 of the card's own canonical JSON).
Loading trusts neither file: every card field is validated (:mod:`uvms_gym.policies.card`), both hashes are checked, and each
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
import time
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import UserInputError
from ..fileio import atomic_write
from ..optim.starts import START_SLACK, ConfigurationDecoder
from ..spec import UVMSSpec, load_spec, spec_hash
from ..tasks import Task, distribution_from_dict
from .card import (
    ACTIVATIONS,
    FORMAT,
    MAX_CARD_BYTES,
    MAX_NPZ_BYTES,
    OUTPUTS,
    PolicyLoadError,
    card_sha256,
    parse_card_json,
    read_bounded,
    read_npz,
    validate_card,
)

__all__ = [
    "WarmStart",
    "START_SLACK",
    "check_spec",
    "decoder_for",
    "mlp_forward",
    "policy_for_spec",
    "policy_paths",
    "spec_record",
    "read_card",
]


def mlp_forward(
    x: np.ndarray, weights: list[tuple[np.ndarray, np.ndarray]], activation: str, output: str
) -> np.ndarray:
    """y = out(W_k act(... act(W_1 x + b_1) ...) + b_k) for a batch (rows) or a single vector."""
    act = ACTIVATIONS[activation]
    h = x
    for W, b in weights[:-1]:
        h = act(h @ W.T + b)
    W, b = weights[-1]
    return OUTPUTS[output](h @ W.T + b)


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
    shipped: dict[str, str] = {}  # name -> the hash of the spec a shipped policy was trained on
    for path in cards:
        try:
            card = read_card(path)
        except PolicyLoadError:
            continue  # (a damaged shipped card is reported when it is loaded by name)
        if "spec" in card:
            if card["spec"]["sha256"] == want["sha256"]:
                return path.with_suffix("")
            shipped.setdefault(card["spec"]["name"], card["spec"]["sha256"])
    how = (
        "train one for it (`make train SPEC=FILE DISTRIBUTION=FILE`, or `uvms-gym dataset --spec FILE ...` then "
        "`uvms-gym train --spec FILE --bc-data DATA --out DIR`) and pass --policy DIR/warm_start "
        "(or problem.policy = WarmStart.load(...))"
    )
    if want["name"] in shipped:
        raise PolicyLoadError(
            f"spec {want['name']!r}: its contents (sha256 {want['sha256'][:12]}) differ from those of the shipped "
            f"spec of that name the policy was trained on (sha256 {shipped[want['name']][:12]}), so the shipped "
            f"policy does not apply: {how}"
        )
    raise PolicyLoadError(
        f"no policy was trained for {_describe(want)} (the shipped ones are for {sorted(shipped)}): {how}"
    )


def policy_paths(path) -> tuple[Path, Path]:
    if str(path) == "default":
        base = Path(str(resources.files("uvms_gym") / "data" / "policies" / "warm_start"))
    else:
        base = Path(path)
        if base.suffix in (".npz", ".json"):
            base = base.with_suffix("")
    return base.with_suffix(".npz"), base.with_suffix(".json")


def read_card(path="default") -> dict:
    """The validated card of a policy (``path`` as in :meth:`WarmStart.load`), its own hash checked.

    Raises:
        PolicyLoadError: the card is missing, too large, not JSON, has a bad field, or its content
            does not match its ``card_sha256``.
    """
    _, card_path = policy_paths(path)
    raw = read_bounded(card_path, MAX_CARD_BYTES, "policy card")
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
        npz, card_path = policy_paths(path)
        card = read_card(path)
        raw = read_bounded(npz, MAX_NPZ_BYTES, "policy weights file")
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
            raise UserInputError(f"cannot save the policy: card {exc}") from None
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
