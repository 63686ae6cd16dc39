"""A policy belongs to one platform: its card records the spec (name + spec_hash), scene and
task distribution; using it, or its neighbour memory, with another spec is refused naming both,
and a spec with no trained policy says how to train one."""

import dataclasses
import json
import shutil
from importlib import resources

import numpy as np
import pytest

from uvms_gym.cli import main
from uvms_gym.optim import HoverProblem
from uvms_gym.policies import NearestNeighbourStart, PolicyLoadError, WarmStart
from uvms_gym.policies.card import card_sha256
from uvms_gym.policies.warm_start import read_card, spec_record
from uvms_gym.scene import VALVE_PANEL, scene_from_dict
from uvms_gym.spec import spec_hash
from uvms_gym.tasks import DEFAULT_DISTRIBUTION, get_distribution, sample_tasks


@pytest.fixture(scope="module")
def other(spec):
    """The spec with weaker thrusters (every limit scaled by 0.8) under another name."""
    t = dataclasses.replace(spec.thrusters, u_min=0.8 * spec.thrusters.u_min, u_max=0.8 * spec.thrusters.u_max)
    return dataclasses.replace(spec, name=f"{spec.name}_weak", thrusters=t)


def test_the_shipped_card_records_the_default_platform(spec):
    card = read_card("default")
    assert card["spec"] == {"name": spec.name, "sha256": spec_hash(spec)}
    assert scene_from_dict(card["scene"]) == VALVE_PANEL
    assert get_distribution(card["distribution"]) == DEFAULT_DISTRIBUTION
    WarmStart.load("default", spec=spec)  # still the default spec's policy


def test_a_policy_of_another_spec_is_refused_naming_both(spec, other):
    task = sample_tasks(1, seed=5)[0]
    problem = HoverProblem(other)
    policy = WarmStart.load("default")
    both = rf"trained for spec '{spec.name}' \(sha256 {spec_hash(spec)[:12]}\), not for spec '{other.name}' \(sha256 {spec_hash(other)[:12]}\)"
    with pytest.raises(PolicyLoadError, match=both):
        policy.start(problem, task)  # same joint and thruster counts: it would decode silently otherwise
    with pytest.raises(PolicyLoadError, match=both):
        WarmStart.load(resources.files("uvms_gym") / "data" / "policies" / "warm_start", spec=other)
    memory = NearestNeighbourStart.load("default")
    with pytest.raises(PolicyLoadError, match=rf"nearest-neighbour memory was trained for spec '{spec.name}'"):
        memory.start(problem, task)


@pytest.mark.parametrize("start", ["policy", "nearest"])
def test_a_spec_without_a_policy_says_so_and_how_to_train_one(other, start):
    problem = HoverProblem(other)
    with pytest.raises(PolicyLoadError, match=rf"no policy was trained for spec '{other.name}'.*uvms-gym train --spec"):
        problem.solve([-0.3, 0, 0, 0, 0, 0], start=start)


def test_a_card_without_a_spec_is_refused_for_any_spec(tmp_path, spec):
    stem = tmp_path / "old"
    for suffix in (".npz", ".json"):
        shutil.copy(resources.files("uvms_gym") / "data" / "policies" / f"warm_start{suffix}", stem.with_suffix(suffix))
    card = json.loads(stem.with_suffix(".json").read_text())
    del card["spec"]
    card["card_sha256"] = card_sha256(card)
    stem.with_suffix(".json").write_text(json.dumps(card))
    with pytest.raises(PolicyLoadError, match="records no spec"):
        WarmStart.load(stem, spec=spec)
    with pytest.raises(PolicyLoadError, match="records no spec"):
        WarmStart.load(stem).start(HoverProblem(spec), sample_tasks(1)[0])


def test_a_policy_decodes_with_its_cards_task_box(tmp_path, spec):
    # The same weights with another recorded box give another observation, hence another start.
    stem = tmp_path / "p"
    for suffix in (".npz", ".json"):
        shutil.copy(resources.files("uvms_gym") / "data" / "policies" / f"warm_start{suffix}", stem.with_suffix(suffix))
    card = json.loads(stem.with_suffix(".json").read_text())
    card["distribution"] = dict(card["distribution"], x=[-0.5, -0.2], z=[0.0, 0.2])
    card["card_sha256"] = card_sha256(card)
    stem.with_suffix(".json").write_text(json.dumps(card))
    task = sample_tasks(1, seed=5)[0]
    shipped, boxed = WarmStart.load("default"), WarmStart.load(stem, spec=spec)
    assert not np.allclose(shipped.decoder(spec).observation(task)[0], boxed.decoder(spec).observation(task)[0])
    np.testing.assert_allclose(boxed.decoder(spec).bounds[0], [-0.5, -0.2])


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda c: c.__setitem__("spec", {"name": "x"}), "spec: expected"),
        (lambda c: c["scene"].__setitem__("seabed_z", "deep"), "scene.seabed_z: expected a number"),
        (lambda c: c["distribution"].__setitem__("x", [1, 0]), "tasks.x: low 1 > high 0"),
    ],
)
def test_bad_platform_fields_of_a_card_are_named(tmp_path, edit, message):
    stem = tmp_path / "p"
    for suffix in (".npz", ".json"):
        shutil.copy(resources.files("uvms_gym") / "data" / "policies" / f"warm_start{suffix}", stem.with_suffix(suffix))
    card = json.loads(stem.with_suffix(".json").read_text())
    edit(card)
    card["card_sha256"] = card_sha256(card)
    stem.with_suffix(".json").write_text(json.dumps(card))
    with pytest.raises(PolicyLoadError, match=message):
        WarmStart.load(stem)


def test_cli_refuses_another_specs_policy_with_exit_2(tmp_path, spec, other, capsys):
    path = tmp_path / "weak.toml"
    text = (resources.files("uvms_gym") / "data" / f"{spec.name}.toml").read_text()
    path.write_text(text.replace(f'name = "{spec.name}"', 'name = "weak_copy"', 1) + "\n# (a changed comment)\n")
    pose = ["--pose", "-0.3", "0", "0", "0", "0", "0"]
    # a copy with only the name changed is another spec's content: refused, both named
    assert main(["solve", *pose, "--start", "policy", "--spec", str(path)]) == 2
    err = capsys.readouterr().err
    assert "no policy was trained for spec 'weak_copy'" in err and "uvms-gym train --spec" in err
    stem = str(resources.files("uvms_gym") / "data" / "policies" / "warm_start")
    assert main(["solve", *pose, "--start", "policy", "--spec", str(path), "--policy", stem]) == 2
    err = capsys.readouterr().err
    assert f"trained for spec '{spec.name}'" in err and "not for spec 'weak_copy'" in err
    assert spec_record(spec)["name"] == spec.name


def test_a_changed_spec_under_a_shipped_name_says_its_contents_differ(spec):
    # The user's spec keeps the shipped name but not its contents: the message says the contents
    # (hash) differ from the spec the policy was trained on, and how to train one.
    changed = dataclasses.replace(spec, thrusters=dataclasses.replace(spec.thrusters, u_max=0.9 * spec.thrusters.u_max))
    assert changed.name == spec.name
    for start in ("policy", "nearest"):
        with pytest.raises(
            PolicyLoadError, match=r"contents \(sha256 \w+\) differ.*trained on.*make train SPEC="
        ) as err:
            HoverProblem(changed).solve([-0.3, 0, 0, 0, 0, 0], start=start)
        assert "no policy was trained" not in str(err.value)
