"""SB3 zips are untrusted input: read without unpickling (no crafted file runs code), rebuilt to predict
exactly as SB3, and every refusal one PolicyLoadError naming the file and the problem."""

import base64
import io
import json
import os
import pickle
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch

import uvms_gym.envs  # noqa: F401
from tests.policies.sb3_helpers import ENV, observations, tiny_model
from uvms_gym.policies.card import PolicyLoadError
from uvms_gym.policies.sb3 import load_sb3_agent


def _policy(path, env):
    model = load_sb3_agent(path, env)
    return lambda obs: model.predict(obs, deterministic=True)[0]


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV)
    yield e
    e.close()


def _zip_members(path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {i.filename: z.read(i) for i in z.infolist()}


def _write_zip(path, members: dict[str, bytes]) -> None:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_sb3_zip_is_rebuilt_and_predicts_exactly_as_sb3(tmp_path, env, algo):
    model = tiny_model(algo, env)
    model.save(tmp_path / "m.zip")
    obs = observations()
    want = model.predict(obs, deterministic=True)[0]
    assert np.abs(want).max() == 1.0 if algo == "ppo" else np.abs(want).max() > 0.99  # clipped / saturated
    policy = _policy(str(tmp_path / "m.zip"), env)
    got = policy(obs)
    np.testing.assert_array_equal(got, want)  # bit for bit: SB3's own predict on the same weights


class _Marker:
    """Unpickling this creates the marker file (a stand-in for any shell command)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_a_pickle_payload_in_the_zip_data_never_runs(tmp_path, env):
    model = tiny_model("ppo", env)
    model.save(tmp_path / "m.zip")
    members = _zip_members(tmp_path / "m.zip")
    marker = tmp_path / "PWNED"
    payload = base64.b64encode(pickle.dumps(_Marker(marker))).decode()
    data = json.loads(members["data"])
    data["policy_class"][":serialized:"] = payload  # SB3's loader unpickles every ':serialized:' field
    data["gamma"] = {":type:": "<class 'float'>", ":serialized:": payload}
    members["data"] = json.dumps(data).encode()
    _write_zip(tmp_path / "evil.zip", members)
    try:
        policy = _policy(str(tmp_path / "evil.zip"), env)
    except ValueError:
        policy = None  # a clean refusal would do too
    assert not marker.exists(), "loading an agent zip ran code from its data entry"
    assert policy is not None  # here the weights themselves are fine: they load
    np.testing.assert_array_equal(policy(observations(1)[0]), model.predict(observations(1)[0], deterministic=True)[0])


def test_a_pickle_payload_in_policy_pth_is_refused(tmp_path, env):
    tiny_model("ppo", env).save(tmp_path / "m.zip")
    members = _zip_members(tmp_path / "m.zip")
    marker = tmp_path / "PWNED"
    buf = io.BytesIO()
    torch.save({"action_net.weight": _Marker(marker)}, buf)
    members["policy.pth"] = buf.getvalue()
    _write_zip(tmp_path / "evil.zip", members)
    with pytest.raises(PolicyLoadError, match=r"policy\.pth: not a plain tensor state dict"):
        _policy(str(tmp_path / "evil.zip"), env)
    assert not marker.exists()


@pytest.mark.parametrize(
    ("edit", "named"),
    [
        (lambda m: m.pop("data"), "expected one 'data' member"),
        (lambda m: m.pop("policy.pth"), "expected one 'policy.pth' member"),
        (lambda m: m.__setitem__("data", b"\0" * (5 << 20)), "'data' declares .* more than the limit"),  # a bomb
        (lambda m: m.__setitem__("data", b"[" * 100_000), "data: unreadable SB3 data entry"),
        (lambda m: m.__setitem__("policy.pth", b"not torch"), "not a plain tensor state dict"),
        (lambda m: m.__setitem__("policy.pth", _pth({"x.weight": torch.ones(2, 2)})), "no PPO, SAC or TD3"),
        (lambda m: m.__setitem__("policy.pth", _pth({"log_std": torch.ones(8, dtype=torch.complex64)})), "dtype"),
        (lambda m: _set_policy_kwarg(m, "activation_fn", "<class 'evil.Act'>"), "activation_fn: expected one of"),
        (lambda m: _set_policy_kwarg(m, "features_extractor_class", "<class 'x.Y'>"), "features_extractor_class"),
        (lambda m: _set_policy_kwarg(m, "lstm_hidden_size", 4), "policy_kwargs.lstm_hidden_size"),
    ],
)
def test_a_bad_sb3_zip_is_refused_cleanly(tmp_path, env, edit, named):
    tiny_model("ppo", env).save(tmp_path / "m.zip")
    members = _zip_members(tmp_path / "m.zip")
    edit(members)
    _write_zip(tmp_path / "bad.zip", members)
    with pytest.raises(PolicyLoadError, match=named):
        _policy(str(tmp_path / "bad.zip"), env)


def _pth(state: dict) -> bytes:
    buf = io.BytesIO()
    torch.save(state, buf)
    return buf.getvalue()


def _set_policy_kwarg(members: dict, key: str, value) -> None:
    data = json.loads(members["data"])
    data["policy_kwargs"] = dict(data["policy_kwargs"], **{key: value})
    members["data"] = json.dumps(data).encode()


def test_not_a_zip_or_not_a_file_is_refused(tmp_path, env):
    (tmp_path / "a.zip").write_bytes(b"PK\x03\x04 nonsense")
    with pytest.raises(PolicyLoadError, match="not an SB3 model"):
        _policy(str(tmp_path / "a.zip"), env)
    os.mkfifo(tmp_path / "fifo.zip")
    with pytest.raises(PolicyLoadError, match="not a regular file"):
        _policy(str(tmp_path / "fifo.zip"), env)
