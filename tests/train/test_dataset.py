"""Expert datasets: rows keyed by what produced them, resumes and merges refused across settings,
the output locked, damaged lines skipped with a warning naming the line (tiny runs: k = 0)."""

import fcntl
import json
import shutil
from importlib import resources

import pytest

from uvms_gym.cli import main
from uvms_gym.train.dataset import load_dataset

BASE = ["--workers", "1", "--quiet"]


def _dataset(out, n=2, seed=5, k=0, *extra):
    return main(
        ["dataset", "--n", str(n), "--seed", str(seed), "--multistart-k", str(k), "--out", str(out), *BASE, *extra]
    )


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A 2-task dataset of seed 5, k = 0 (made once; tests work on copies)."""
    path = tmp_path_factory.mktemp("made") / "d.jsonl"
    assert _dataset(path) == 0
    return path


@pytest.fixture
def data(made, tmp_path):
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


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_rows_record_what_produced_them(data):
    rows = load_dataset(data, successful_only=False)
    assert [r["index"] for r in rows] == [0, 1]
    s = rows[0]["settings"]
    assert rows[0]["format"] == "uvms_gym.dataset/2"
    assert {k: s[k] for k in ("made_by", "spec", "distribution", "seed", "n", "multistart_k", "with_policy")} == {
        "made_by": "dataset",
        "spec": "girona500_arm5e",
        "distribution": "default",
        "seed": 5,
        "n": 2,
        "multistart_k": 0,
        "with_policy": False,
    }
    assert len(s["spec_hash"]) == 64 and s["policy"] is None
    for key in ("index", "task", "success", "objective", "x", "eta", "q", "lam", "thrust", "n_starts", "time_s"):
        assert key in rows[0]  # the old schema's fields are all kept


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (dict(seed=6), "was made with seed=5, not 6"),
        (dict(n=3), "was made with n=2, not 3"),
        (dict(k=1), "was made with multistart_k=0, not 1"),
    ],
)
def test_resume_with_other_settings_is_refused(data, capsys, args, named):
    before = data.read_bytes()
    assert _dataset(data, **args) == 2
    err = _one_line_error(capsys)
    assert f"dataset: {data} {named}" in err
    assert data.read_bytes() == before  # nothing appended


def test_resume_with_another_spec_is_refused(data, other_spec, capsys):
    before = data.read_bytes()
    assert _dataset(data, 2, 5, 0, "--spec", str(other_spec)) == 2
    assert "was made with spec_hash=" in _one_line_error(capsys)
    assert data.read_bytes() == before


def test_resume_with_the_policy_start_is_refused(data, capsys):
    assert _dataset(data, 2, 5, 0, "--with-policy") == 2
    assert "with_policy=False, not True" in _one_line_error(capsys)


def test_resume_with_the_same_settings_redoes_only_missing_rows(data, capsys):
    lines = data.read_text().splitlines()
    data.write_text(lines[0] + "\n" + lines[1][:50])  # task 1 torn by a crash
    assert _dataset(data) == 0
    assert "line 2: not valid JSON" in capsys.readouterr().err
    with pytest.warns(UserWarning, match="line 2: not valid JSON"):  # the torn line stays, ended
        rows = load_dataset(data, successful_only=False)
    assert [r["index"] for r in rows] == [0, 1]
    assert json.dumps(rows[0]) == json.dumps(json.loads(lines[0]))  # task 0 kept, not re-solved


def test_a_file_from_an_older_version_is_refused(data, capsys):
    rows = [json.loads(line) for line in data.read_text().splitlines()]
    data.write_text(
        "".join(json.dumps({k: v for k, v in r.items() if k not in ("format", "settings")}) + "\n" for r in rows)
    )
    assert _dataset(data) == 2
    err = _one_line_error(capsys)
    assert "older" in err and "regenerate" in err and "--out" in err
    with pytest.raises(ValueError, match="older"):
        load_dataset(data)


def test_a_second_run_on_a_locked_file_is_refused(data, capsys):
    before = data.read_bytes()
    with data.open("ab") as fh:  # another run holds the file
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert _dataset(data) == 2
        err = _one_line_error(capsys)
    assert f"{data} is locked by another running uvms-gym process" in err
    assert data.read_bytes() == before
    assert _dataset(data) == 0  # lock released: the run proceeds


@pytest.mark.parametrize(
    ("line", "problem"),
    [
        ("123", "expected a JSON object, got a number"),
        ("null", "expected a JSON object, got null"),
        ("[1]", "expected a JSON object, got an array"),
        ('"row"', "expected a JSON object, got a string"),
        ('{"index": 1e400}', "'index' must be a non-negative integer, got inf"),
        ('{"index": -1}', "'index' must be a non-negative integer"),
        ('{"index": true}', "'index' must be a non-negative integer"),
        ('{"index": 0, "task": {"pose": [0, 0', "not valid JSON"),
        ("[" * 100000, "not valid JSON"),
    ],
)
def test_lines_that_are_not_rows_are_skipped_with_a_warning(data, capsys, line, problem):
    text = data.read_text().splitlines()
    data.write_text(text[0] + "\n" + line + "\n" + text[1] + "\n")
    with pytest.warns(UserWarning, match=f"line 2: {problem}"):
        rows = load_dataset(data, successful_only=False)
    assert [r["index"] for r in rows] == [0, 1]
    assert _dataset(data) == 0  # resumes (nothing to do), warning on stderr, no traceback
    err = capsys.readouterr().err
    assert f"{data} line 2: {problem}" in err and "Traceback" not in err


def test_a_damaged_row_is_skipped_and_redone(data, capsys):
    lines = data.read_text().splitlines()
    row = json.loads(lines[1])
    row["eta"] = "oops"
    data.write_text(lines[0] + "\n" + json.dumps(row) + "\n")
    with pytest.warns(UserWarning, match="line 2: 'eta' must be a list"):
        assert [r["index"] for r in load_dataset(data, successful_only=False)] == [0]
    assert _dataset(data) == 0
    assert "line 2: 'eta' must be a list" in capsys.readouterr().err
    with pytest.warns(UserWarning, match="line 2"):  # the damaged line stays, the task is redone
        assert [r["index"] for r in load_dataset(data, successful_only=False)] == [0, 1]


def test_rows_of_two_runs_in_one_file_are_refused(data, made, tmp_path):
    other = tmp_path / "seed6.jsonl"
    assert _dataset(other, seed=6) == 0
    mixed = tmp_path / "mixed.jsonl"
    mixed.write_text(data.read_text() + other.read_text())
    with pytest.raises(ValueError, match="rows of different settings .*seed=5, not 6"):
        load_dataset(mixed)
    twice = tmp_path / "twice.jsonl"
    twice.write_text(data.read_text() + data.read_text())  # two runs of the same command, unlocked
    with pytest.raises(ValueError, match="task 0 appears twice"):
        load_dataset(twice)


def test_a_row_whose_task_is_not_its_settings_task_is_refused(data):
    lines = data.read_text().splitlines()
    row = json.loads(lines[1])
    row["task"]["pose"][0] += 0.01
    data.write_text(lines[0] + "\n" + json.dumps(row) + "\n")
    with pytest.raises(ValueError, match="task 1 is not task 1 of the 'default' sample with seed=5, n=2"):
        load_dataset(data)


def _with_settings(src, dst, **changes):
    rows = [json.loads(line) for line in src.read_text().splitlines()]
    for r in rows:
        r["settings"] |= changes
    dst.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return dst


def test_merge_refuses_datasets_of_other_specs_or_tasks(data, tmp_path, capsys):
    out = tmp_path / "merged.jsonl"
    other = _with_settings(data, tmp_path / "other_spec.jsonl", spec_hash="0" * 64, spec="another")
    assert main(["dataset-merge", str(data), str(other), "--out", str(out)]) == 2
    err = _one_line_error(capsys)
    assert "dataset-merge:" in err and "spec_hash=000000000000 (spec 'another')" in err
    assert not out.exists() or out.read_bytes() == b""

    seed6 = tmp_path / "seed6.jsonl"
    assert _dataset(seed6, seed=6) == 0
    assert main(["dataset-merge", str(data), str(seed6), "--out", str(out)]) == 2
    assert "seed=6, not 5" in _one_line_error(capsys)


def test_merge_keeps_provenance_and_refuses_to_overwrite_an_input(data, tmp_path, capsys):
    k1 = tmp_path / "k1.jsonl"
    assert _dataset(k1, k=1) == 0
    out = tmp_path / "merged.jsonl"
    assert main(["dataset-merge", str(data), str(k1), "--out", str(out)]) == 0
    rows = load_dataset(out, successful_only=False)
    s = rows[0]["settings"]
    assert s["made_by"] == "dataset-merge" and s["seed"] == 5 and s["n"] == 2
    assert [src["multistart_k"] for src in s["sources"]] == [0, 1]
    assert rows[0]["n_starts"] == 1 + 2
    capsys.readouterr()
    # a merged file is not resumable by `dataset`, and an input is never the output
    assert _dataset(out) == 2
    assert "was made by dataset-merge, not by dataset" in _one_line_error(capsys)
    assert main(["dataset-merge", str(data), str(k1), "--out", str(k1)]) == 2
    assert "is one of the inputs" in _one_line_error(capsys)


def test_relabel_refuses_another_spec(data, other_spec, tmp_path, capsys):
    out = tmp_path / "relabelled.jsonl"
    argv = ["dataset-relabel", str(data), "--out", str(out), "--spec", str(other_spec), "--quiet"]
    assert main(argv) == 2
    err = _one_line_error(capsys)
    assert "dataset-relabel:" in err and "was made with spec_hash=" in err and "--spec" in err
    assert not out.exists()


def test_relabel_refuses_an_older_file(data, tmp_path, capsys):
    rows = [json.loads(line) for line in data.read_text().splitlines()]
    old = tmp_path / "old.jsonl"
    old.write_text(
        "".join(json.dumps({k: v for k, v in r.items() if k != "settings" and k != "format"}) + "\n" for r in rows)
    )
    assert main(["dataset-relabel", str(old), "--out", str(tmp_path / "r.jsonl"), "--quiet"]) == 2
    assert "older" in _one_line_error(capsys)


def test_spec_hash_is_of_the_content(other_spec, tmp_path):
    from uvms_gym import load_spec
    from uvms_gym.train.dataset import spec_hash

    text = (resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text(encoding="utf-8")
    copy = tmp_path / "copy.toml"
    copy.write_text("# a comment\n" + text, encoding="utf-8")
    default = spec_hash(load_spec())
    assert len(default) == 64 and default == spec_hash(load_spec(copy))  # the source is not content
    assert spec_hash(load_spec(other_spec)) != default
