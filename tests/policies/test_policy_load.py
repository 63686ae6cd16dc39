"""Loading a policy trusts neither file: the card is hashed and validated, the npz is hashed and each
member's declared dtype, shape and size are checked before it is read; every bad file raises
PolicyLoadError naming the problem (never BadZipFile, EOFError, KeyError or a bare ValueError).

The tests compute the card hash themselves from its documented definition (SHA-256 of the card's
JSON without ``card_sha256``, sorted keys, compact separators), so a tampered card here has
consistent hashes: only validation can catch it.
"""

import hashlib
import io
import json
import tracemalloc
import zipfile
from importlib import resources

import numpy as np
import pytest

from uvms_gym.policies import NearestNeighbourStart, PolicyLoadError, WarmStart

LAYERS = [16, 8, 5]


def _card_hash(card: dict) -> str:
    body = {k: v for k, v in card.items() if k != "card_sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    out = {}
    for i in range(len(LAYERS) - 1):
        out[f"W{i}"] = rng.normal(size=(LAYERS[i + 1], LAYERS[i])).astype(np.float32)
        out[f"b{i}"] = rng.normal(size=LAYERS[i + 1]).astype(np.float32)
    return out


@pytest.fixture
def policy(tmp_path):
    """A small saved policy with a full card; returns its stem."""
    a = _arrays()
    weights = [(a[f"W{i}"].astype(float), a[f"b{i}"].astype(float)) for i in range(len(LAYERS) - 1)]
    card = {
        "env": "uvms_gym/HoverConfig-v0",
        "env_kwargs": {},
        "inputs": {"name": "obs", "size": 16, "layout": "..."},
        "outputs": {"name": "action", "size": 5, "layout": "..."},
        "normalisation": {"obs_mean": [0.0] * 16, "obs_std": [1.0] * 16},
        "training": {"algo": "td3", "seed": 0},
        "metrics": {"bc_validation_mse": 0.01},
        "architecture": {"layers": LAYERS, "activation": "relu", "output": "tanh"},
    }
    WarmStart(weights, card).save(tmp_path / "p")
    return tmp_path / "p"


def _deep(n: int):
    v: list = []
    for _ in range(n):
        v = [v]
    return v


def _edit_card(stem, edit, rehash=True):
    path = stem.with_suffix(".json")
    card = json.loads(path.read_text())
    edit(card)
    if rehash:
        card["card_sha256"] = _card_hash(card)
    path.write_text(json.dumps(card, indent=1))


def _replace_npz(stem, raw: bytes):
    """Write new weights bytes and make both hashes match them (a consistent but bad policy)."""
    stem.with_suffix(".npz").write_bytes(raw)
    _edit_card(stem, lambda c: c.__setitem__("weights_sha256", hashlib.sha256(raw).hexdigest()))


def _npz(arrays: dict, compress=True) -> bytes:
    buf = io.BytesIO()
    (np.savez_compressed if compress else np.savez)(buf, **arrays)
    return buf.getvalue()


def _npy_header(shape, descr="<f4") -> bytes:
    """A version-1.0 .npy header declaring ``shape`` (the data that follows may be much shorter)."""
    header = repr({"descr": descr, "fortran_order": False, "shape": tuple(shape)}).encode("latin1")
    pad = 64 - (10 + len(header) + 1) % 64
    header += b" " * pad + b"\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header


def _npz_with(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buf.getvalue()


def _npy(arr) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def test_a_saved_policy_records_both_hashes_and_loads(policy):
    card = json.loads(policy.with_suffix(".json").read_text())
    assert card["format"] == "uvms_gym.warm_start/2"
    assert card["card_sha256"] == _card_hash(card)
    assert card["weights_sha256"] == hashlib.sha256(policy.with_suffix(".npz").read_bytes()).hexdigest()
    loaded = WarmStart.load(policy)
    assert loaded.predict(np.zeros(16)).shape == (5,)


def test_the_shipped_files_match_their_card():
    base = resources.files("uvms_gym") / "data" / "policies"
    card = json.loads((base / "warm_start.json").read_text(encoding="utf-8"))
    assert card["card_sha256"] == _card_hash(card)
    assert card["weights_sha256"] == hashlib.sha256((base / "warm_start.npz").read_bytes()).hexdigest()
    assert card["expert_memory"]["sha256"] == hashlib.sha256((base / "expert_memory.npz").read_bytes()).hexdigest()
    assert WarmStart.load("default").card["metrics"]["selected"] == "bc"
    memory = NearestNeighbourStart.load("default")
    assert memory.obs.shape == (1713, 16) and memory.actions.shape == (1713, 5)


# ------------------------------------------------------------------------------ the card
@pytest.mark.parametrize(
    ("edit", "named"),
    [
        (lambda c: c["normalisation"]["obs_std"].__setitem__(3, 0.0), r"normalisation\.obs_std\[3\]: expected a scale"),
        (lambda c: c["normalisation"]["obs_std"].__setitem__(3, -1.0), r"normalisation\.obs_std\[3\]"),
        (
            lambda c: c["normalisation"]["obs_std"].__setitem__(3, float("nan")),
            r"normalisation\.obs_std\[3\]: non-finite",
        ),
        (
            lambda c: c["normalisation"]["obs_mean"].__setitem__(0, float("inf")),
            r"normalisation\.obs_mean\[0\]: non-finite",
        ),
        (lambda c: c["normalisation"]["obs_mean"].pop(), r"normalisation\.obs_mean: expected a list of 16"),
        (
            lambda c: c["normalisation"]["obs_std"].__setitem__(1, "1"),
            r"normalisation\.obs_std\[1\]: expected a number",
        ),
        (lambda c: c.__setitem__("normalization", c.pop("normalisation")), "unknown card field 'normalization'"),
        (lambda c: c.pop("architecture"), "missing card field 'architecture'"),
        (lambda c: c["architecture"].__setitem__("activation", "gelu"), "architecture.activation"),
        (lambda c: c["architecture"].__setitem__("layers", [16, True, 5]), r"architecture\.layers\[1\]"),
        (lambda c: c["architecture"].__setitem__("layers", [16, 10**9, 5]), r"architecture\.layers\[1\]"),
        (lambda c: c["inputs"].__setitem__("size", 17), "inputs.size: 17 does not match"),
        (lambda c: c["env_kwargs"].__setitem__("nrom", "l1"), "env_kwargs.nrom: not a HoverConfigEnv argument"),
        # out-of-range settings the decoder uses: refused at load, not first at solve time
        (lambda c: c["env_kwargs"].__setitem__("yaw_range", 10.0), r"env_kwargs\.yaw_range: expected a number in"),
        (lambda c: c["env_kwargs"].__setitem__("yaw_range", 0.0), r"env_kwargs\.yaw_range: expected a number in"),
        (lambda c: c["env_kwargs"].__setitem__("norm", "l7"), r"env_kwargs\.norm: expected one of"),
        (lambda c: c["metrics"].__setitem__("deep", _deep(200)), "nested deeper than 32 levels"),
        (lambda c: c.__setitem__("env", "CartPole-v1"), "env: expected a uvms_gym/HoverConfig"),
        (lambda c: c.__setitem__("training", [1]), "training: expected an object"),
        (
            lambda c: c["metrics"].__setitem__("bc_validation_mse", float("nan")),
            r"metrics\.bc_validation_mse: non-finite",
        ),
        (lambda c: c.__setitem__("weights_sha256", "abc"), "weights_sha256: expected a SHA-256"),
        (lambda c: c.__setitem__("format", "uvms_gym.warm_start/1"), "did not hash its card"),
    ],
)
def test_a_bad_card_field_is_named(policy, edit, named):
    _edit_card(policy, edit)
    with pytest.raises(PolicyLoadError, match=named):
        WarmStart.load(policy)


@pytest.mark.parametrize(
    "edit",
    [
        lambda c: c["normalisation"]["obs_mean"].__setitem__(0, 0.5),  # valid, but not what was trained
        lambda c: c["metrics"].__setitem__("bc_validation_mse", 0.0001),
        lambda c: c.pop("card_sha256") and None,
    ],
)
def test_a_tampered_card_is_refused(policy, edit):
    _edit_card(policy, edit, rehash=False)
    with pytest.raises(PolicyLoadError, match="card_sha256"):
        WarmStart.load(policy)


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("[1]", "expected a JSON object"),
        ("{", "unreadable card"),
        ('{"a": 1, "a": 2}', "duplicate key"),
        (b"\xff", "unreadable card"),
        (b"[" * 100_000 + b"]" * 100_000, "nested deeper than 32 levels"),
    ],
)
def test_an_unreadable_card_is_refused(policy, text, named):
    path = policy.with_suffix(".json")
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(PolicyLoadError, match=named):
        WarmStart.load(policy)


def test_an_oversized_card_is_refused_before_reading(policy):
    with policy.with_suffix(".json").open("r+b") as fh:
        fh.truncate(2 << 20)  # a sparse 2 MB file
    with pytest.raises(PolicyLoadError, match="more than the"):
        WarmStart.load(policy)


# ------------------------------------------------------------------------------ the weights
def test_a_corrupt_npz_with_a_matching_hash_is_refused(policy):
    arrays = _arrays()
    raw = bytearray(_npz(arrays, compress=False))
    at = raw.index(arrays["W1"].tobytes())
    raw[at + 5] ^= 0xFF  # one flipped bit pattern inside W1's data: its CRC no longer matches
    _replace_npz(policy, bytes(raw))
    with pytest.raises(PolicyLoadError, match="member 'W1.npy': corrupted data"):
        WarmStart.load(policy)


def test_a_corrupt_deflate_stream_is_refused(policy):
    arrays = _arrays()
    raw = bytearray(_npz(arrays))
    info = zipfile.ZipFile(io.BytesIO(bytes(raw))).getinfo("W1.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    for i in range(start + 8, start + 40):
        raw[i] ^= 0x5A
    _replace_npz(policy, bytes(raw))
    with pytest.raises(PolicyLoadError, match="W1.npy"):
        WarmStart.load(policy)


@pytest.mark.parametrize("keep", [0.5, 0.9, 0.0])
def test_a_truncated_npz_with_a_matching_hash_is_refused(policy, keep):
    raw = policy.with_suffix(".npz").read_bytes()
    _replace_npz(policy, raw[: int(keep * len(raw))])
    with pytest.raises(PolicyLoadError, match="not an npz"):
        WarmStart.load(policy)


def test_a_missing_array_is_named(policy):
    arrays = _arrays()
    del arrays["b1"]
    _replace_npz(policy, _npz(arrays))
    with pytest.raises(PolicyLoadError, match="missing array 'b1'"):
        WarmStart.load(policy)


def test_an_oversized_extra_member_is_refused_before_it_is_read(policy):
    # an extra member whose header declares 800 MB (only its first bytes are really there)
    members = {f"{k}.npy": _npy(v) for k, v in _arrays().items()}
    members["extra.npy"] = _npy_header((200_000_000,)) + b"\0" * 64
    _replace_npz(policy, _npz_with(members))
    tracemalloc.start()
    try:
        with pytest.raises(PolicyLoadError, match="unexpected member 'extra.npy'"):
            WarmStart.load(policy)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 20 << 20  # nothing near the declared size was allocated


def test_an_expected_member_declaring_a_huge_shape_is_refused_before_it_is_read(policy):
    members = {f"{k}.npy": _npy(v) for k, v in _arrays().items()}
    members["W0.npy"] = _npy_header((100_000, 2_000)) + b"\0" * 64
    _replace_npz(policy, _npz_with(members))
    tracemalloc.start()
    try:
        with pytest.raises(PolicyLoadError, match=r"array 'W0' declares shape \(100000, 2000\), expected \(8, 16\)"):
            WarmStart.load(policy)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 20 << 20


def test_a_member_whose_archive_size_disagrees_with_its_header_is_refused(policy):
    members = {f"{k}.npy": _npy(v) for k, v in _arrays().items()}
    members["b0.npy"] += b"\0" * 1000  # trailing bytes after the declared data
    _replace_npz(policy, _npz_with(members))
    with pytest.raises(PolicyLoadError, match="member 'b0.npy' is .* bytes, expected"):
        WarmStart.load(policy)


def test_a_pickled_member_is_refused(policy):
    arrays = {k: v for k, v in _arrays().items()}
    arrays["b0"] = np.array([object()] * 8, dtype=object)
    _replace_npz(policy, _npz(arrays))
    with pytest.raises(PolicyLoadError, match="array 'b0' has dtype object"):
        WarmStart.load(policy)


def test_non_finite_weights_are_refused(policy):
    arrays = _arrays()
    arrays["W1"][2, 3] = np.nan
    _replace_npz(policy, _npz(arrays))
    with pytest.raises(PolicyLoadError, match="array 'W1' has non-finite values"):
        WarmStart.load(policy)


def test_the_cli_reports_a_bad_policy_in_one_line(policy, tmp_path, capsys):
    from uvms_gym.cli import main

    data = tmp_path / "d.jsonl"
    argv = [
        "dataset",
        "--n",
        "1",
        "--seed",
        "3",
        "--multistart-k",
        "0",
        "--workers",
        "1",
        "--quiet",
        "--out",
        str(data),
    ]
    assert main(argv) == 0
    raw = policy.with_suffix(".npz").read_bytes()
    _replace_npz(policy, raw[: len(raw) // 2])
    capsys.readouterr()
    out = tmp_path / "r.jsonl"
    assert main(["dataset-relabel", str(data), "--out", str(out), "--policy", str(policy), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("uvms-gym: error:") and "not an npz" in err


# ------------------------------------------------------------------------------ the memory
@pytest.fixture
def memory(tmp_path):
    rng = np.random.default_rng(1)
    m = NearestNeighbourStart(rng.normal(size=(20, 16)), rng.uniform(-1, 1, size=(20, 5)))
    m.save(tmp_path / "m.npz")
    return tmp_path / "m.npz"


def test_the_memory_checks_its_hash_when_given(memory):
    good = hashlib.sha256(memory.read_bytes()).hexdigest()
    assert NearestNeighbourStart.load(memory, sha256=good).obs.shape == (20, 16)
    with pytest.raises(PolicyLoadError, match="SHA-256 does not match"):
        NearestNeighbourStart.load(memory, sha256="0" * 64)


@pytest.mark.parametrize(
    ("members", "named"),
    [
        ({"obs": np.zeros((3, 16), np.float32)}, "missing array 'actions'"),
        ({"obs": np.zeros((3, 16)), "actions": np.zeros((3, 5)), "x": np.zeros(1)}, "unexpected member 'x.npy'"),
        ({"obs": np.zeros((3, 16)), "actions": np.zeros(3)}, r"array 'actions' declares shape \(3,\)"),
        ({"obs": np.zeros((3, 16)), "actions": np.full((3, 5), 2.0)}, r"actions outside \[-1, 1\]"),
        ({"obs": np.full((3, 16), np.inf), "actions": np.zeros((3, 5))}, "array 'obs' has non-finite values"),
        ({"obs": np.zeros((3, 16)), "actions": np.zeros((4, 5))}, "bad shapes"),
        ({"obs": np.zeros((3, 16), np.int64), "actions": np.zeros((3, 5))}, "array 'obs' has dtype int64"),
    ],
)
def test_a_bad_memory_is_named(memory, members, named):
    np.savez_compressed(memory, **members)
    with pytest.raises(PolicyLoadError, match=named):
        NearestNeighbourStart.load(memory)


def test_a_damaged_memory_file_is_refused(memory):
    raw = memory.read_bytes()
    memory.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(PolicyLoadError, match="not an npz"):
        NearestNeighbourStart.load(memory)
    memory.write_bytes(
        _npz_with({"obs.npy": _npy_header((10**7, 16)) + b"\0" * 64, "actions.npy": _npy(np.zeros((2, 5)))})
    )
    tracemalloc.start()
    try:
        with pytest.raises(PolicyLoadError, match="declares 160000000 values, more than the limit"):
            NearestNeighbourStart.load(memory)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 20 << 20


def test_a_fifo_card_is_refused_without_blocking(policy):
    import os

    card = policy.with_suffix(".json")
    card.unlink()
    os.mkfifo(card)
    with pytest.raises(PolicyLoadError, match="not a regular file"):
        WarmStart.load(policy)


def test_save_replaces_a_planted_symlink_instead_of_writing_through_it(tmp_path, policy):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    loaded = WarmStart.load(policy)
    for suffix in (".json", ".npz"):
        (tmp_path / f"again{suffix}").symlink_to(victim)
    loaded.save(tmp_path / "again")
    assert victim.read_text() == "precious" and not (tmp_path / "again.json").is_symlink()
    assert WarmStart.load(tmp_path / "again").card["card_sha256"] == loaded.card["card_sha256"]
