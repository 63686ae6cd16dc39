"""Expert labelling: rows keyed by what produced them, resumes refused across settings, merges and
relabellings refused across specs and tasks (tiny runs: k = 0; the fixtures are in conftest.py)."""

import json

import pytest

from tests.train.dataset_helpers import one_line_error, run_dataset
from uvms_gym.cli import main
from uvms_gym.train.store import load_dataset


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
    assert run_dataset(data, **args) == 2
    err = one_line_error(capsys)
    assert f"dataset: {data} {named}" in err
    assert data.read_bytes() == before  # nothing appended


def test_resume_with_another_spec_is_refused(data, other_spec, capsys):
    before = data.read_bytes()
    assert run_dataset(data, 2, 5, 0, "--spec", str(other_spec)) == 2
    assert "was made with spec_hash=" in one_line_error(capsys)
    assert data.read_bytes() == before


def test_resume_with_the_policy_start_is_refused(data, capsys):
    assert run_dataset(data, 2, 5, 0, "--with-policy") == 2
    assert "with_policy=False, not True" in one_line_error(capsys)


def test_resume_with_the_same_settings_redoes_only_missing_rows(data, capsys):
    lines = data.read_text().splitlines()
    data.write_text(lines[0] + "\n" + lines[1][:50])  # task 1 torn by a crash
    assert run_dataset(data) == 0
    assert "line 2: not valid JSON" in capsys.readouterr().err
    with pytest.warns(UserWarning, match="line 2: not valid JSON"):  # the torn line stays, ended
        rows = load_dataset(data, successful_only=False)
    assert [r["index"] for r in rows] == [0, 1]
    assert json.dumps(rows[0]) == json.dumps(json.loads(lines[0]))  # task 0 kept, not re-solved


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
    err = one_line_error(capsys)
    assert "dataset-merge:" in err and "spec_hash=000000000000 (spec 'another')" in err
    assert not out.exists() or out.read_bytes() == b""

    seed6 = tmp_path / "seed6.jsonl"
    assert run_dataset(seed6, seed=6) == 0
    assert main(["dataset-merge", str(data), str(seed6), "--out", str(out)]) == 2
    assert "seed=6, not 5" in one_line_error(capsys)


def test_merge_keeps_provenance_and_refuses_to_overwrite_an_input(data, tmp_path, capsys):
    k1 = tmp_path / "k1.jsonl"
    assert run_dataset(k1, k=1) == 0
    out = tmp_path / "merged.jsonl"
    assert main(["dataset-merge", str(data), str(k1), "--out", str(out)]) == 0
    rows = load_dataset(out, successful_only=False)
    s = rows[0]["settings"]
    assert s["made_by"] == "dataset-merge" and s["seed"] == 5 and s["n"] == 2
    assert [src["multistart_k"] for src in s["sources"]] == [0, 1]
    assert rows[0]["n_starts"] == 1 + 2
    capsys.readouterr()
    # a merged file is not resumable by `dataset`, and an input is never the output
    assert run_dataset(out) == 2
    assert "was made by dataset-merge, not by dataset" in one_line_error(capsys)
    assert main(["dataset-merge", str(data), str(k1), "--out", str(k1)]) == 2
    assert "is one of the inputs" in one_line_error(capsys)


def test_relabel_refuses_another_spec(data, other_spec, tmp_path, capsys):
    out = tmp_path / "relabelled.jsonl"
    argv = ["dataset-relabel", str(data), "--out", str(out), "--spec", str(other_spec), "--quiet"]
    assert main(argv) == 2
    err = one_line_error(capsys)
    assert "dataset-relabel:" in err and "was made with spec_hash=" in err and "--spec" in err
    assert not out.exists()


def test_relabel_refuses_an_older_file(data, tmp_path, capsys):
    rows = [json.loads(line) for line in data.read_text().splitlines()]
    old = tmp_path / "old.jsonl"
    old.write_text(
        "".join(json.dumps({k: v for k, v in r.items() if k != "settings" and k != "format"}) + "\n" for r in rows)
    )
    assert main(["dataset-relabel", str(old), "--out", str(tmp_path / "r.jsonl"), "--quiet"]) == 2
    assert "older" in one_line_error(capsys)
