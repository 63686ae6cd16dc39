"""Agent cards are untrusted input: every field validated and both files hashed (each refusal one
PolicyLoadError naming the file and the field); export writes atomically only what loads; the
shipped agent loads without unpickling and succeeds."""

import hashlib
import io
import json
import os

import gymnasium as gym
import numpy as np
import pytest

import uvms_gym.envs  # noqa: F401
from tests.policies.sb3_helpers import ENV, tiny_model
from uvms_gym.policies.agent import NumpyAgent, export_agent
from uvms_gym.policies.card import PolicyLoadError
from uvms_gym.policies.sb3 import load_sb3_agent
from uvms_gym.train.rl import evaluate


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV)
    yield e
    e.close()


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_an_agent_of_another_observation_size_is_refused_at_load(tmp_path, env, algo):
    other = gym.make(ENV, observe_current=False)  # 39 observations, the agent takes 42
    model = tiny_model(algo, env)
    model.save(tmp_path / "m.zip")
    with pytest.raises(PolicyLoadError, match="policy.pth: the agent takes 42 inputs, .* gives 39"):
        load_sb3_agent(tmp_path / "m.zip", other)
    card = export_agent(model, algo, tmp_path / "agent", {"env": ENV})
    with pytest.raises(PolicyLoadError, match=r"architecture\.layers: the agent takes 42 inputs, .* gives 39"):
        NumpyAgent.load(card, env=other)
    other.close()


@pytest.fixture
def card(tmp_path, env):
    return export_agent(
        tiny_model("sac", env), "sac", tmp_path / "agent", {"env": ENV, "env_kwargs": {}, "metrics": {}}
    )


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
    card = export_agent(tiny_model("td3", env), "td3", tmp_path / "agent", {"env": ENV})
    assert target.read_text() == "precious"  # the links were replaced, not written through
    assert not card.is_symlink() and NumpyAgent.load(card, env=env).card["algo"] == "td3"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["agent.json", "agent.npz", "victim.txt"]  # no temp files


def test_export_refuses_a_card_it_could_not_load(tmp_path, env):
    with pytest.raises(ValueError, match="cannot export the agent: card unknown card field 'notes'"):
        export_agent(tiny_model("td3", env), "td3", tmp_path / "agent", {"notes": "x"})
    assert not list(tmp_path.iterdir())


def test_exported_agent_matches_the_sb3_actor_and_checks_its_hashes(tmp_path):
    from stable_baselines3 import SAC

    model = SAC(
        "MlpPolicy", gym.make("uvms_gym/ValveTurn-v1"), policy_kwargs={"net_arch": [16, 16]}, device="cpu", seed=0
    )
    card = export_agent(model, "sac", tmp_path / "agent", {"env": "uvms_gym/ValveTurn-v1"})
    agent = NumpyAgent.load(card)
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 42)).astype(np.float32)
    np.testing.assert_allclose(agent(obs), model.predict(obs, deterministic=True)[0], atol=1e-5)
    npz = tmp_path / "agent.npz"
    raw = bytearray(npz.read_bytes())
    raw[-20] ^= 1
    npz.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="weights_sha256"):
        NumpyAgent.load(card)
    edited = json.loads(card.read_text())
    edited["algo"] = "td3"
    card.write_text(json.dumps(edited))
    with pytest.raises(ValueError, match="card_sha256"):
        NumpyAgent.load(card)


def _no_unpickling(monkeypatch):
    import pickle

    def refuse(*args, **kwargs):
        raise AssertionError("the shipped agent must load without unpickling")

    for name in ("load", "loads", "Unpickler"):
        monkeypatch.setattr(pickle, name, refuse)


def test_shipped_agent_loads_without_unpickling_and_succeeds(monkeypatch):
    _no_unpickling(monkeypatch)
    agent = NumpyAgent.load("shipped")
    card = agent.card
    assert card["env"] == "uvms_gym/ValveTurn-v1" and card["algo"] in ("ppo", "sac", "td3")
    assert card["metrics"]["heldout_episodes"] == 100 and card["metrics"]["success_rate"] >= 0.9
    assert {"rl_steps", "seeds", "cpu_time_s", "demos"} <= set(card["training"])
    seed = card["metrics"]["heldout_seeds_from"]  # one short seeded held-out episode
    failures = set(card["metrics"].get("failed_seeds", []))
    seed = next(s for s in range(seed, seed + 100) if s not in failures)
    out = evaluate(agent, episodes=1, seed=seed)
    assert out["success_rate"] == 1.0 and out["episodes"][0]["length"] < 300


def test_shipped_agent_refuses_tampered_files(tmp_path):
    from importlib import resources

    src = resources.files("uvms_gym") / "data" / "policies"
    for name in ("valveturn_v1.json", "valveturn_v1.npz"):
        (tmp_path / name).write_bytes((src / name).read_bytes())
    card = tmp_path / "valveturn_v1.json"
    assert NumpyAgent.load(card).card["card_sha256"] == NumpyAgent.load("shipped").card["card_sha256"]
    raw = bytearray((tmp_path / "valveturn_v1.npz").read_bytes())
    raw[len(raw) // 2] ^= 0x10
    (tmp_path / "valveturn_v1.npz").write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="weights_sha256"):
        NumpyAgent.load(card)
    (tmp_path / "valveturn_v1.npz").write_bytes((src / "valveturn_v1.npz").read_bytes())
    edited = json.loads(card.read_text())
    edited["metrics"]["heldout_episodes"] += 900  # a card claiming more evaluation than was done
    card.write_text(json.dumps(edited))
    with pytest.raises(ValueError, match="card_sha256"):
        NumpyAgent.load(card)
