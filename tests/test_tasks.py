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
