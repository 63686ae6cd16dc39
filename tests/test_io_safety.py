"""The package's own source never loads a user's file through something that can run code, and never
writes a file except atomically (uvms_gym.fileio) or into a private temporary directory.

A static check over every module's syntax tree: it fails when a change adds ``pickle.load``, a
``torch.load`` without ``weights_only=True``, an SB3 ``PPO.load``, ``yaml.load``, an
``np.load(allow_pickle=True)``, or a plain ``write_text`` / ``open(..., "w")`` outside the places
listed below (each of which writes into a ``tempfile.TemporaryDirectory`` of its own).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import uvms_gym

PACKAGE = Path(uvms_gym.__file__).resolve().parent
SOURCES = sorted(p for p in PACKAGE.rglob("*.py"))

UNSAFE_LOADERS = {
    ("pickle", "load"),
    ("pickle", "loads"),
    ("cloudpickle", "load"),
    ("cloudpickle", "loads"),
    ("dill", "load"),
    ("dill", "loads"),
    ("marshal", "load"),
    ("marshal", "loads"),
    ("joblib", "load"),
    ("yaml", "load"),
    ("yaml", "unsafe_load"),
    ("yaml", "full_load"),
}
SB3_CLASSES = {"PPO", "SAC", "TD3", "A2C", "DQN", "DDPG", "cls", "model_cls", "algo_cls"}
# (module, enclosing function): writes into a private tempfile.TemporaryDirectory, or to os.devnull.
PRIVATE_WRITES = {
    ("optim/fastverify.py", "build"),
    ("optim/polish.py", "write"),
    ("optim/solvers.py", "_quiet_stdout"),
    ("planning/_chord.py", "write"),
    ("codegen.py", "_compile"),
}


def _calls(tree: ast.AST):
    """(call, name of the enclosing function) for every call in ``tree``."""
    stack = [(tree, "")]
    while stack:
        node, fn = stack.pop()
        for child in ast.iter_child_nodes(node):
            inner = child.name if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else fn
            if isinstance(child, ast.Call):
                yield child, inner
            stack.append((child, inner))


def _kw(call: ast.Call, name: str):
    return next((k.value for k in call.keywords if k.arg == name), None)


def _is_true(node) -> bool:
    return isinstance(node, ast.Constant) and node.value is True


def problems(path: Path, source: str | None = None) -> list[str]:
    """What the rules above find in one module (``source`` overrides the file's text)."""
    rel = path.relative_to(PACKAGE).as_posix()
    tree = ast.parse(path.read_text(encoding="utf-8") if source is None else source)
    found = []
    for call, fn in _calls(tree):
        f = call.func
        where = f"{rel}:{call.lineno} ({fn or 'module'})"
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
            owner, attr = f.value.id, f.attr
            if (owner, attr) in UNSAFE_LOADERS:
                found.append(f"{where}: {owner}.{attr} can run code from the file")
            if owner == "torch" and attr == "load" and not _is_true(_kw(call, "weights_only")):
                found.append(f"{where}: torch.load without weights_only=True")
            if owner in ("np", "numpy") and attr == "load" and _is_true(_kw(call, "allow_pickle")):
                found.append(f"{where}: np.load with allow_pickle=True")
            if owner in SB3_CLASSES and attr == "load":
                found.append(f"{where}: {owner}.load unpickles the zip's data")
        if isinstance(f, ast.Attribute) and f.attr in ("write_text", "write_bytes") and rel != "fileio.py":
            if (rel, fn) not in PRIVATE_WRITES:
                found.append(f"{where}: {f.attr} is not atomic (use fileio.atomic_write)")
        if isinstance(f, ast.Name) and f.id == "open" and rel != "fileio.py":
            mode = call.args[1] if len(call.args) > 1 else _kw(call, "mode")
            if isinstance(mode, ast.Constant) and isinstance(mode.value, str) and set(mode.value) & set("wax+"):
                if (rel, fn) not in PRIVATE_WRITES:
                    found.append(f"{where}: open(..., {mode.value!r}) is not atomic (use fileio.atomic_open)")
        if isinstance(f, ast.Attribute) and f.attr == "open" and rel != "fileio.py":  # Path.open("w")
            mode = call.args[0] if call.args else _kw(call, "mode")
            if isinstance(mode, ast.Constant) and isinstance(mode.value, str) and set(mode.value) & set("wx+"):
                if (rel, fn) not in PRIVATE_WRITES:
                    found.append(f"{where}: .open({mode.value!r}) is not atomic (use fileio.atomic_open)")
    return found


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: p.relative_to(PACKAGE).as_posix())
def test_no_loader_runs_code_and_every_write_is_atomic(path):
    assert problems(path) == []


@pytest.mark.parametrize(
    "snippet",
    [
        "import pickle\ndef f(p):\n    return pickle.loads(p.read_bytes())\n",
        "import torch\ndef f(b):\n    return torch.load(b)\n",
        "import torch\ndef f(b):\n    return torch.load(b, weights_only=False)\n",
        "from stable_baselines3 import PPO\ndef f(p):\n    return PPO.load(p)\n",
        "import yaml\ndef f(t):\n    return yaml.load(t)\n",
        "import numpy as np\ndef f(p):\n    return np.load(p, allow_pickle=True)\n",
        "def f(p, rows):\n    p.write_text(rows)\n",
        "def f(p, rows):\n    with open(p, 'w') as fh:\n        fh.write(rows)\n",
        "import os\ndef f(out):\n    with out.with_name(f'.{out.name}.{os.getpid()}.tmp').open('w') as fh:\n        pass\n",
    ],
)
def test_the_check_finds_what_it_forbids(snippet):
    """Each forbidden pattern, planted in a module, is reported (the rules above are not vacuous)."""
    assert problems(PACKAGE / "train" / "rl.py", snippet)


def test_the_allowed_forms_pass():
    snippet = (
        "import torch, yaml, numpy as np\n"
        "def f(b, t, p):\n"
        "    torch.load(b, weights_only=True)\n"
        "    yaml.safe_load(t)\n"
        "    np.load(p, allow_pickle=False)\n"
        "    open(p, 'rb')\n"
    )
    assert problems(PACKAGE / "train" / "rl.py", snippet) == []
