"""Agent files are untrusted input: SB3 zips are read without unpickling, agent cards are validated
field by field, rl-eval's own arguments are checked, and a card records the package's own commit.

Every refusal is one ValueError (PolicyLoadError) naming the file and the field, never KeyError,
TypeError, RecursionError or a traceback from torch / gymnasium; no crafted file runs code.
"""

import base64
import hashlib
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
from uvms_gym.cli import main
from uvms_gym.policies.agent import NumpyAgent, export_agent
from uvms_gym.policies.card import PolicyLoadError
from uvms_gym.train.rl import _resolve_agent, evaluate

ENV = "uvms_gym/ValveTurn-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV)
    yield e
    e.close()


def _tiny(algo: str, env, seed: int = 0):
    """A tiny SB3 model (no training); its output layer scaled up so that PPO's clip to the action
    bounds and SAC / TD3's tanh saturation are both exercised."""
    from stable_baselines3 import PPO, SAC, TD3

    cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]
    kw = {"buffer_size": 1} if algo != "ppo" else {}
    model = cls("MlpPolicy", env, policy_kwargs={"net_arch": [16, 16]}, device="cpu", seed=seed, **kw)
    with torch.no_grad():
        out = {"ppo": lambda: model.policy.action_net, "sac": lambda: model.actor.mu, "td3": lambda: model.actor.mu[-2]}
        layer = out[algo]()
        layer.weight.mul_(50.0)
        layer.bias.add_(0.5)
    return model


def _obs(n: int = 64) -> np.ndarray:
    return np.random.default_rng(1).uniform(-1, 1, (n, 42)).astype(np.float32)


def _zip_members(path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {i.filename: z.read(i) for i in z.infolist()}


def _write_zip(path, members: dict[str, bytes]) -> None:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)


# ------------------------------------------------------------------------------- SB3 zips
@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_sb3_zip_is_rebuilt_and_predicts_exactly_as_sb3(tmp_path, env, algo):
    model = _tiny(algo, env)
    model.save(tmp_path / "m.zip")
    obs = _obs()
    want = model.predict(obs, deterministic=True)[0]
    assert np.abs(want).max() == 1.0 if algo == "ppo" else np.abs(want).max() > 0.99  # clipped / saturated
    policy = _resolve_agent(str(tmp_path / "m.zip"), env)
    got = policy(obs)
    np.testing.assert_array_equal(got, want)  # bit for bit: SB3's own predict on the same weights


class _Marker:
    """Unpickling this creates the marker file (a stand-in for any shell command)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_a_pickle_payload_in_the_zip_data_never_runs(tmp_path, env):
    model = _tiny("ppo", env)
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
        policy = _resolve_agent(str(tmp_path / "evil.zip"), env)
    except ValueError:
        policy = None  # a clean refusal would do too
    assert not marker.exists(), "loading an agent zip ran code from its data entry"
    assert policy is not None  # here the weights themselves are fine: they load
    np.testing.assert_array_equal(policy(_obs(1)[0]), model.predict(_obs(1)[0], deterministic=True)[0])


def test_a_pickle_payload_in_policy_pth_is_refused(tmp_path, env):
    _tiny("ppo", env).save(tmp_path / "m.zip")
    members = _zip_members(tmp_path / "m.zip")
    marker = tmp_path / "PWNED"
    buf = io.BytesIO()
    torch.save({"action_net.weight": _Marker(marker)}, buf)
    members["policy.pth"] = buf.getvalue()
    _write_zip(tmp_path / "evil.zip", members)
    with pytest.raises(PolicyLoadError, match=r"policy\.pth: not a plain tensor state dict"):
        _resolve_agent(str(tmp_path / "evil.zip"), env)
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
    _tiny("ppo", env).save(tmp_path / "m.zip")
    members = _zip_members(tmp_path / "m.zip")
    edit(members)
    _write_zip(tmp_path / "bad.zip", members)
    with pytest.raises(PolicyLoadError, match=named):
        _resolve_agent(str(tmp_path / "bad.zip"), env)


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
        _resolve_agent(str(tmp_path / "a.zip"), env)
    os.mkfifo(tmp_path / "fifo.zip")
    with pytest.raises(PolicyLoadError, match="not a regular file"):
        _resolve_agent(str(tmp_path / "fifo.zip"), env)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_an_agent_of_another_observation_size_is_refused_at_load(tmp_path, env, algo):
    other = gym.make(ENV, observe_current=False)  # 39 observations, the agent takes 42
    model = _tiny(algo, env)
    model.save(tmp_path / "m.zip")
    with pytest.raises(PolicyLoadError, match="policy.pth: the agent takes 42 inputs, .* gives 39"):
        _resolve_agent(str(tmp_path / "m.zip"), other)
    card = export_agent(model, algo, tmp_path / "agent", {"env": ENV})
    with pytest.raises(PolicyLoadError, match=r"architecture\.layers: the agent takes 42 inputs, .* gives 39"):
        _resolve_agent(str(card), other)
    other.close()


# ------------------------------------------------------------------------------ agent cards
@pytest.fixture
def card(tmp_path, env):
    return export_agent(_tiny("sac", env), "sac", tmp_path / "agent", {"env": ENV, "env_kwargs": {}, "metrics": {}})


def _rehash(c: dict) -> dict:
    body = {k: v for k, v in c.items() if k != "card_sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    c["card_sha256"] = hashlib.sha256(text.encode()).hexdigest()
    return c


def _deep(n: int):
    v: list = []
    for _ in range(n):
        v = [v]
    return v


def _complex_weights(c: dict, path) -> None:
    npz = path.with_name(c["weights_file"])
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["W0"] = arrays["W0"].astype(np.complex128) + 1j
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    npz.write_bytes(buf.getvalue())
    c["weights_sha256"] = hashlib.sha256(buf.getvalue()).hexdigest()


CARD_EDITS = [
    (lambda c, p: c.pop("weights_file"), "missing card field 'weights_file'"),
    (lambda c, p: c.__setitem__("weights_file", "../agent.npz"), "weights_file: expected a file name"),
    (lambda c, p: c.__setitem__("weights_file", "/etc/passwd"), "weights_file: expected a file name"),
    (lambda c, p: c.__setitem__("weights_file", 5), "weights_file: expected a file name"),
    (lambda c, p: c.__setitem__("weights_file", "agent.json"), "weights_file: expected an .npz"),
    (lambda c, p: c.pop("architecture"), "missing card field 'architecture'"),
    (lambda c, p: c.__setitem__("architecture", [1]), "architecture: expected an object"),
    (lambda c, p: c["architecture"].__setitem__("layers", "abc"), "architecture.layers: expected a list"),
    (lambda c, p: c["architecture"]["layers"].__setitem__(1, [16]), r"architecture\.layers\[1\]: expected an \[out"),
    (lambda c, p: c["architecture"]["layers"].__setitem__(1, [16, 15]), r"architecture\.layers\[1\]: takes 15"),
    (lambda c, p: c["architecture"]["layers"].__setitem__(0, [10**9, 42]), r"architecture\.layers\[0\]: sizes"),
    (lambda c, p: c["architecture"]["layers"].__setitem__(0, [16.0, 42]), r"architecture\.layers\[0\]"),
    (lambda c, p: c["architecture"].__setitem__("activation", "gelu"), "architecture.activation"),
    (lambda c, p: c["architecture"].__setitem__("output", "clip"), "architecture.output: a sac actor's is 'tanh'"),
    (lambda c, p: c.__setitem__("algo", "dqn"), "algo: expected one of"),
    (lambda c, p: c.__setitem__("format", "uvms_gym.rl_agent/0"), "format: unknown"),
    (lambda c, p: c.__setitem__("weights_sha256", "abc"), "weights_sha256: expected a SHA-256"),
    (lambda c, p: c.__setitem__("extra", 1), "unknown card field 'extra'"),
    (lambda c, p: c.__setitem__("metrics", _deep(500)), "nested deeper than"),
    (lambda c, p: c.__setitem__("metrics", {"a": _deep(40)}), "nested deeper than"),
    (lambda c, p: c.__setitem__("metrics", {"x": float("nan")}), r"metrics\.x: non-finite"),
    (lambda c, p: c.__setitem__("training", "x"), "training: expected an object"),
    (lambda c, p: c.__setitem__("env", "nonexistent/Env-v0"), "env: unknown environment id"),
    (lambda c, p: c.__setitem__("env", ["x"]), "env: expected a registered environment id"),
    (lambda c, p: c.__setitem__("env_kwargs", "x"), "env_kwargs: expected an object"),
    (lambda c, p: c["env_kwargs"].__setitem__("nosuch", 1), "env_kwargs.nosuch: not an argument"),
    (lambda c, p: c["env_kwargs"].__setitem__("render_mode", "human"), "env_kwargs.render_mode"),
    (lambda c, p: c["env_kwargs"].__setitem__("target_angle", 1e9), "env_kwargs.target_angle: expected a number in"),
    (lambda c, p: c["env_kwargs"].__setitem__("frame_skip", 0), "env_kwargs.frame_skip: expected a positive"),
    (_complex_weights, "array 'W0' has dtype complex128"),
]


@pytest.mark.parametrize(("edit", "named"), CARD_EDITS)
def test_a_bad_agent_card_field_is_named(card, edit, named):
    """Every crafted card (with a valid hash) gives one ValueError naming the field."""
    c = json.loads(card.read_text())
    edit(c, card)
    card.write_text(json.dumps(_rehash(c) if isinstance(c, dict) else c))
    with pytest.raises(ValueError, match=named) as info:
        NumpyAgent.load(card)
    assert isinstance(info.value, PolicyLoadError) and "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("text", "named"),
    [
        (b"[1]", "expected a JSON object"),
        (b"{", "unreadable agent card"),
        (b'{"a": 1, "a": 2}', "duplicate key"),
        (b"\xff", "unreadable agent card"),
        (b"[" * 100_000 + b"]" * 100_000, "nested deeper than"),
    ],
)
def test_an_unreadable_agent_card_is_refused(card, text, named):
    card.write_bytes(text)
    with pytest.raises(PolicyLoadError, match=named):
        NumpyAgent.load(card)


def test_an_oversized_or_special_agent_card_is_refused_unread(tmp_path, card):
    with card.open("r+b") as fh:
        fh.truncate(5 << 20)  # a sparse 5 MB card
    with pytest.raises(PolicyLoadError, match="more than the"):
        NumpyAgent.load(card)
    os.mkfifo(tmp_path / "fifo.json")
    with pytest.raises(PolicyLoadError, match="not a regular file"):
        NumpyAgent.load(tmp_path / "fifo.json")


def test_export_writes_atomically_and_never_through_a_symlink(tmp_path, env):
    target = tmp_path / "victim.txt"
    target.write_text("precious")
    (tmp_path / "agent.json").symlink_to(target)
    (tmp_path / "agent.npz").symlink_to(target)
    card = export_agent(_tiny("td3", env), "td3", tmp_path / "agent", {"env": ENV})
    assert target.read_text() == "precious"  # the links were replaced, not written through
    assert not card.is_symlink() and NumpyAgent.load(card, env=env).card["algo"] == "td3"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["agent.json", "agent.npz", "victim.txt"]  # no temp files


def test_export_refuses_a_card_it_could_not_load(tmp_path, env):
    with pytest.raises(ValueError, match="cannot export the agent: card unknown card field 'notes'"):
        export_agent(_tiny("td3", env), "td3", tmp_path / "agent", {"notes": "x"})
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- rl-eval's own arguments
@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"env_id": "nonexistent/Env-v0"}, r"^env: unknown environment id 'nonexistent/Env-v0'"),
        ({"env_id": "uvms_gym/NoSuchEnv-v0"}, r"^env: unknown environment id"),
        ({"seed": -5}, r"^seed: expected a non-negative integer, got -5"),
        ({"seed": 1.5}, r"^seed: expected a non-negative integer"),
        ({"seed": True}, r"^seed: expected a non-negative integer"),
    ],
)
def test_evaluate_names_a_bad_env_or_seed(kwargs, named):
    with pytest.raises(ValueError, match=named):
        evaluate("expert", episodes=1, **kwargs)


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--env", "nonexistent/Env-v0"], "uvms-gym: error: env: unknown environment id"),
        (["--seed", "-5"], "uvms-gym: error: seed: expected a non-negative integer"),
    ],
)
def test_rl_eval_cli_gives_a_one_line_error(capsys, argv, named):
    assert main(["rl-eval", "--agent", "expert", "--episodes", "1", *argv]) == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err
