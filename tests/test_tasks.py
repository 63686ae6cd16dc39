"""Task suites: seeded sampling from the default distribution and strict task-file validation."""

import json

import numpy as np
import pytest

from uvms_gym.tasks import DEFAULT_BOUNDS, TaskFileError, load_tasks, sample_tasks, save_tasks


def test_sampling_is_seeded_and_in_bounds():
    a, b = sample_tasks(50, seed=7), sample_tasks(50, seed=7)
    assert all(np.array_equal(x.pose, y.pose) and x.w == y.w for x, y in zip(a, b, strict=True))
    poses = np.array([t.pose for t in a])
    assert np.all(poses >= DEFAULT_BOUNDS[:, 0]) and np.all(poses <= DEFAULT_BOUNDS[:, 1])
    assert {t.w for t in a} <= {0.0, 0.5, 0.9}
    assert not np.array_equal(poses, np.array([t.pose for t in sample_tasks(50, seed=8)]))


def test_roundtrip(tmp_path):
    tasks = sample_tasks(5, seed=1)
    save_tasks(tasks, tmp_path / "t.json")
    back = load_tasks(tmp_path / "t.json")
    for x, y in zip(tasks, back, strict=True):
        np.testing.assert_array_equal(x.pose, y.pose)


@pytest.mark.parametrize(
    "entries, match",
    [
        ([{"pose": [0] * 6, "w": 0.9}, {"w": 0.9}], "task 1: missing field 'pose'"),
        ([{"pose": [0] * 5, "w": 0.9}], "task 0: pose: expected shape \\(6,\\)"),
        ([{"pose": [0, 0, 0, 0, 0, "x"], "w": 0.9}], "task 0: pose: expected 6 numbers, got 'x'"),
        ([{"pose": [0] * 6}], "task 0: missing field 'w'"),
        ([{"pose": [0] * 6, "w": 2}], r"task 0: w: expected a number in \[0, 1\]"),
        ([{"pose": [0] * 6, "w": 0.5, "force_axis": [0, 0, 0]}], "task 0: force_axis: must be non-zero"),
        ([{"pose": [0] * 6, "w": 0.5, "extra": 1}], "task 0: unknown field"),
        ({"pose": [0] * 6}, "JSON list"),
        # booleans and numeric strings are not numbers; floats must not overflow
        ([{"pose": [0] * 6, "w": True}], "task 0: w: expected a number, got True"),
        ([{"pose": ["0"] * 6, "w": 0.5}], "task 0: pose: expected 6 numbers, got '0'"),
        ([{"pose": [10**400, 0, 0, 0, 0, 0], "w": 0.5}], "task 0: pose: value beyond the float range"),
        ([{"pose": [[0]] * 6, "w": 0.5}], r"task 0: pose: expected shape \(6,\)"),
    ],
)
def test_bad_task_files_name_the_entry(tmp_path, entries, match):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(entries))
    with pytest.raises(TaskFileError, match=match):
        load_tasks(path)


def test_nan_in_task_file(tmp_path):
    path = tmp_path / "nan.json"
    path.write_text('[{"pose": [0, 0, NaN, 0, 0, 0], "w": 0.5}]')
    with pytest.raises(TaskFileError, match="task 0: pose: non-finite value"):
        load_tasks(path)


@pytest.mark.parametrize(
    "text, match",
    [
        ("[" * 100_000 + "]" * 100_000, "not valid JSON"),  # RecursionError inside json
        ('[{"pose": [' + "9" * 5000 + ', 0, 0, 0, 0, 0], "w": 0.5}]', "not valid JSON"),  # > 4300 digits
        ('[{"pose": [' + "9" * 400 + ', 0, 0, 0, 0, 0], "w": 0.5}]', "value beyond the float range"),
    ],
)
def test_hostile_task_files_give_one_line_errors(tmp_path, text, match):
    path = tmp_path / "hostile.json"
    path.write_text(text)
    with pytest.raises(TaskFileError, match=match) as err:
        load_tasks(path)
    assert "\n" not in str(err.value)


# ------------------------------------------------------------------------------ distribution files
_BOX = {"x": [-0.6, -0.1], "y": [-0.4, 0.4], "z": [0.1, 0.3], "roll": [-0.5, 0.5], "pitch": [0, 0.2], "yaw": [-1, 1]}


def _toml(table: dict) -> str:
    return "[tasks]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in table.items())


def test_a_distribution_file_is_sampled_within_its_box_and_weights(tmp_path):
    from uvms_gym.tasks import get_distribution, load_distribution

    path = tmp_path / "small.toml"
    path.write_text(_toml({**_BOX, "w": [0.25, 1.0]}))
    dist = load_distribution(path)
    assert dist.name == "small" and dist.weights == (0.25, 1.0)
    tasks = sample_tasks(200, seed=3, distribution=str(path))
    poses = np.array([t.pose for t in tasks])
    assert np.all(poses >= dist.bounds[:, 0]) and np.all(poses <= dist.bounds[:, 1])
    assert {t.w for t in tasks} == {0.25, 1.0}
    assert get_distribution(dist.to_dict()) == dist  # what datasets and cards record round-trips
    # the default's values in a file give the default's tasks (the same sampler)
    default = get_distribution("default").to_dict()
    path.write_text(_toml({k: v for k, v in default.items() if k != "name"}))
    a, b = sample_tasks(20, seed=9, distribution=path), sample_tasks(20, seed=9)
    assert [t.to_dict() for t in a] == [t.to_dict() for t in b]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.pop("yaw"), "tasks.yaw: missing"),
        (lambda t: t.update(w=[]), "tasks.w: expected a list of 1 to"),
        (lambda t: t.update(w=[0.5, 1.5]), r"tasks.w\[1\]: expected a number in \[0, 1\]"),
        (lambda t: t.update(w=0.5), "tasks.w: expected a list"),
        (lambda t: t.update(x=[0.0, -1.0]), "tasks.x: low 0 > high -1"),
        (lambda t: t.update(y=[0.0]), r"tasks.y: expected shape \(2,\)"),
        (lambda t: t.update(z=["a", 1]), "tasks.z: expected 2 numbers"),
        (lambda t: t.update(pitch=[-4.0, 0.0]), "tasks.pitch: an angle range must lie within"),
        (lambda t: t.update(depth=[0, 1]), "tasks.depth: unknown key"),
    ],
)
def test_a_bad_distribution_file_names_the_key(tmp_path, edit, message):
    from uvms_gym.cli import main
    from uvms_gym.tasks import DistributionError, load_distribution

    table = {**_BOX, "w": [0.5]}
    edit(table)
    path = tmp_path / "bad.toml"
    path.write_text(_toml(table))
    with pytest.raises(DistributionError, match=message):
        load_distribution(path)
    assert main(["tasks", "--n", "2", "--distribution", str(path), "--out", str(tmp_path / "t.json")]) == 2


def test_the_env_samples_the_distribution_and_normalises_to_its_box(tmp_path, spec):
    import gymnasium as gym

    import uvms_gym  # noqa: F401
    from uvms_gym.tasks import load_distribution

    path = tmp_path / "small.toml"
    path.write_text(_toml({**_BOX, "w": [0.5]}))
    dist = load_distribution(path)
    env = gym.make("uvms_gym/HoverConfig-v1", spec=spec, distribution=str(path)).unwrapped
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        assert np.all(info["task_pose"] >= dist.bounds[:, 0]) and np.all(info["task_pose"] <= dist.bounds[:, 1])
        assert info["task_w"] == 0.5
    lo, hi = dist.bounds[:3, 0], dist.bounds[:3, 1]
    for corner, expected in ((lo, -1.0), (hi, 1.0), ((lo + hi) / 2, 0.0)):
        obs, info = env.reset(options={"pose": [*corner, 0, 0, 0]})
        np.testing.assert_allclose(obs[:3], expected, atol=1e-6)  # the box's corners map to -1 / +1
        assert not info["obs_clipped"]


def test_shipped_distributions_resolve_by_name():
    from uvms_gym.tasks import distribution_names, get_distribution, sample_tasks

    assert {"default", "bluerov2_heavy_alpha5"} <= set(distribution_names())
    dist = get_distribution("bluerov2_heavy_alpha5")
    assert dist.name == "bluerov2_heavy_alpha5" and not dist.is_default
    poses = np.array([t.pose for t in sample_tasks(50, 0, "bluerov2_heavy_alpha5")])
    assert np.all(poses >= dist.bounds[:, 0]) and np.all(poses <= dist.bounds[:, 1])


def test_a_task_file_beyond_the_cap_is_refused_unread(tmp_path):
    from uvms_gym.fileio import MAX_TASKS_BYTES

    path = tmp_path / "huge.json"
    with open(path, "wb") as fh:
        fh.truncate(MAX_TASKS_BYTES + 1)  # sparse: nothing is written, and nothing must be read
    with pytest.raises(TaskFileError, match=r"^task file '.*huge.json': 64.* MB exceeds the 64 MB limit$"):
        load_tasks(path)


def test_save_tasks_replaces_a_planted_symlink_instead_of_writing_through_it(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    out = tmp_path / "tasks.json"
    out.symlink_to(victim)
    save_tasks(sample_tasks(3, seed=0), out)
    assert victim.read_text() == "precious\n"
    assert not out.is_symlink() and len(load_tasks(out)) == 3
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary file left
