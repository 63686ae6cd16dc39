"""The shared card and weights-file checks: one PolicyLoadError (a UserInputError) naming the field or member."""

import io
import json
import zipfile

import numpy as np
import pytest

from uvms_gym.errors import UserInputError
from uvms_gym.policies.card import (
    MAX_JSON_DEPTH,
    PolicyLoadError,
    card_sha256,
    check_card_fields,
    check_file_name,
    check_layers,
    non_finite,
    parse_card_json,
    read_npz,
)


def _npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def test_a_policy_load_error_is_bad_user_input():
    assert issubclass(PolicyLoadError, UserInputError) and issubclass(PolicyLoadError, ValueError)


def test_card_hash_ignores_its_own_field_and_key_order():
    card = {"b": 1, "a": [1.5, "x"]}
    assert card_sha256(card) == card_sha256({"a": [1.5, "x"], "b": 1, "card_sha256": "0" * 64})
    assert card_sha256(card) != card_sha256({"b": 2, "a": [1.5, "x"]})


@pytest.mark.parametrize(
    ("raw", "named"),
    [
        (b"[1]", "expected a JSON object"),
        (b'{"a": 1, "a": 2}', "duplicate key"),
        (b"\xff", "unreadable card"),
        (json.dumps({"a": [[[]]] * 1}).replace("[]", "[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH).encode(), "deeper"),
    ],
)
def test_an_unreadable_card_is_one_line_naming_the_file(raw, named):
    with pytest.raises(PolicyLoadError, match=named) as info:
        parse_card_json(raw, "c.json")
    assert str(info.value).startswith("c.json: ") and "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("card", "named"),
    [
        ([], "the card must be a JSON object"),
        ({"format": "f/0"}, r"format: unknown 'f/0', expected 'f/1' \(old\)"),
        ({"format": "f/1", "x": 1}, "unknown card field 'x'"),
        ({"format": "f/1"}, "missing card field 'weights_sha256'"),
        ({"format": "f/1", "weights_sha256": "ab"}, "weights_sha256: expected a SHA-256"),
        ({"format": "f/1", "weights_sha256": "0" * 64, "metrics": {"m": [1, float("inf")]}}, r"metrics\.m\[1\]: non-"),
    ],
)
def test_the_shared_card_fields_are_named(card, named):
    with pytest.raises(PolicyLoadError, match=named):
        check_card_fields(card, "f/1", ("format", "weights_sha256"), ("metrics",), {"f/0": " (old)"})


def test_non_finite_names_the_path():
    assert non_finite({"a": {"b": [0.0, float("nan")]}}, "") == "a.b[1]"
    assert non_finite({"a": [1, 2]}, "") is None


@pytest.mark.parametrize("name", ["", "..", "a/b", "a\\b", "a\x00b", "x" * 256, 5])
def test_a_file_name_beside_the_card_only(name):
    with pytest.raises(PolicyLoadError, match="weights_file: expected a file name"):
        check_file_name(name, "weights_file")


def test_layers_within_the_limits():
    assert check_layers([3, 4, 2]) == [3, 4, 2]
    with pytest.raises(PolicyLoadError, match=r"architecture\.layers\[1\]: expected an integer"):
        check_layers([3, 0, 2])
    with pytest.raises(PolicyLoadError, match="parameters, more than the limit"):
        check_layers([4096] * 3)


def test_read_npz_reads_the_expected_arrays_as_float64():
    raw = _npz(W0=np.ones((2, 3), np.float32), b0=np.zeros(2))
    out = read_npz(raw, "w.npz", {"W0": (2, 3), "b0": (None,)}, "weights")
    assert out["W0"].dtype == np.float64 and out["W0"].shape == (2, 3) and out["b0"].shape == (2,)


@pytest.mark.parametrize(
    ("raw", "named"),
    [
        (b"not a zip", "not an npz"),
        (_npz(W0=np.ones((2, 3))), "missing array 'b0'"),
        (_npz(W0=np.ones((2, 3)), b0=np.ones(2), c=np.ones(1)), "unexpected member 'c.npy'"),
        (_npz(W0=np.ones((3, 2)), b0=np.ones(2)), r"array 'W0' declares shape \(3, 2\), expected \(2, 3\)"),
        (_npz(W0=np.ones((2, 3), np.int64), b0=np.ones(2)), "array 'W0' has dtype int64"),
        (_npz(W0=np.full((2, 3), np.nan), b0=np.ones(2)), "array 'W0' has non-finite values"),
    ],
)
def test_a_bad_npz_is_refused_naming_the_member(raw, named):
    with pytest.raises(PolicyLoadError, match=named) as info:
        read_npz(raw, "w.npz", {"W0": (2, 3), "b0": (None,)}, "weights")
    assert str(info.value).startswith("w.npz: unreadable weights: ")


def test_an_object_array_is_refused_before_anything_is_unpickled():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        arr = io.BytesIO()
        np.save(arr, np.array([object()], dtype=object), allow_pickle=True)
        z.writestr("W0.npy", arr.getvalue())
    with pytest.raises(PolicyLoadError, match="dtype object"):
        read_npz(buf.getvalue(), "w.npz", {"W0": (None,)}, "weights")
