"""Fixtures of the dataset and store tests: one tiny expert dataset (2 tasks of seed 5, k = 0), copied per test."""

import shutil
from importlib import resources

import pytest

from tests.train.dataset_helpers import run_dataset
from uvms_gym.train.store import load_dataset


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A 2-task dataset of seed 5, k = 0, both tasks with a verified optimum (made once per module)."""
    path = tmp_path_factory.mktemp("made") / "d.jsonl"
    assert run_dataset(path) == 0
    assert all(r["success"] for r in load_dataset(path, successful_only=False))
    return path


@pytest.fixture
def data(made, tmp_path):
    """A copy of :func:`made` the test may change."""
    path = tmp_path / "d.jsonl"
    shutil.copy(made, path)
    return path


@pytest.fixture(scope="module")
def other_spec(tmp_path_factory):
    """The default spec with one value changed (vehicle mass 148.5 -> 149.0 kg)."""
    text = (resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text(encoding="utf-8")
    assert "mass = 148.5 " in text
    path = tmp_path_factory.mktemp("spec") / "heavier.toml"
    path.write_text(text.replace("mass = 148.5 ", "mass = 149.0 ", 1), encoding="utf-8")
    return path
