"""Faults of expert labelling: forged rows dropped by merge and relabel, planted temp-file links not
followed, and a kill -9 of a dataset run that leaves neither workers nor a lock."""

import os
import sys

import pytest

from tests.proc_helpers import alive, killed_with_workers
from tests.train.dataset_helpers import read_lines, run_dataset, write_lines
from uvms_gym.cli import main
from uvms_gym.train.dataset import merge_datasets, relabel_dataset
from uvms_gym.train.store import load_dataset


# ------------------------------------------------------------------------------ forged rows
def _lie_objective(row):
    row["objective"] = 12345.0  # x untouched: the objective it gives is the old one


def _lie_consistently(row):
    # lam (in x as well) scaled so that the objective is 12345: the wrench is then far beyond what holds
    n = 6 + len(row["q"])
    w = row["task"]["w"]
    scale = 12345.0 / row["objective"]
    row["lam"] = [v * scale for v in row["lam"]]
    row["x"][n : n + 2] = row["lam"]
    row["objective"] = (1 - w) * abs(row["lam"][0]) + w * abs(row["lam"][1])


def _lie_about_eta(row):
    row["eta"][0] += 0.5  # the configuration a policy would learn is not the verified one in x


def _lie_about_failure(row):
    row["success"], row["objective"] = True, 12345.0
    row["x"] = row["x"][:5]  # not even a decision vector


FORGERIES = {
    "objective": (_lie_objective, "claims objective 12345.0"),
    "consistent": (_lie_consistently, "claims an optimum, but its 'x' fails the independent verification"),
    "eta": (_lie_about_eta, "'eta' is not the one in its 'x'"),
    "short_x": (_lie_about_failure, "'x' has 5 entries, expected 17"),
}


def _forge(data, tmp_path, how):
    rows = read_lines(data)
    FORGERIES[how][0](rows[1])
    return write_lines(tmp_path / "forged.jsonl", rows)


@pytest.mark.parametrize("how", sorted(FORGERIES))
def test_merge_drops_a_forged_row_with_a_warning_naming_the_line(data, tmp_path, capsys, how):
    forged = _forge(data, tmp_path, how)
    out = tmp_path / "merged.jsonl"
    assert main(["dataset-merge", str(data), str(forged), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert f"{forged} line 2: {FORGERIES[how][1]}" in captured.err, captured.err
    assert "Traceback" not in captured.err
    assert "0 labels improved" in captured.out
    honest = {r["index"]: r for r in read_lines(data)}
    merged = load_dataset(out, successful_only=False)
    assert [r["index"] for r in merged] == [0, 1]
    for r in merged:  # the honest labels, never the forged one
        assert r["objective"] == honest[r["index"]]["objective"] and r["x"] == honest[r["index"]]["x"]


def test_merge_of_a_forged_file_alone_drops_the_row(data, tmp_path):
    forged = _forge(data, tmp_path, "objective")
    out = tmp_path / "merged.jsonl"
    with pytest.warns(UserWarning, match="line 2: claims objective 12345.0"):
        assert merge_datasets([forged], out) == (1, 0)
    assert [r["index"] for r in load_dataset(out)] == [0]


def test_relabel_drops_a_forged_row(data, tmp_path):
    forged = _forge(data, tmp_path, "consistent")
    out = tmp_path / "relabelled.jsonl"
    with pytest.warns(UserWarning, match="forged.jsonl line 2: claims an optimum, but its 'x' fails"):
        n, _ = relabel_dataset(forged, out, progress=False)
    assert n == 1
    rows = load_dataset(out, successful_only=False)
    assert [r["index"] for r in rows] == [0] and all(r["objective"] < 1000 for r in rows)


def test_merge_refuses_a_spec_other_than_the_datasets(data, tmp_path, capsys):
    from importlib import resources

    text = (resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text(encoding="utf-8")
    heavier = tmp_path / "heavier.toml"
    heavier.write_text(text.replace("mass = 148.5 ", "mass = 149.0 ", 1), encoding="utf-8")
    out = tmp_path / "merged.jsonl"
    assert main(["dataset-merge", str(data), "--out", str(out), "--spec", str(heavier)]) == 2
    err = capsys.readouterr().err.strip()
    assert "dataset-merge:" in err and "was made with spec_hash=" in err and "--spec" in err and "\n" not in err


# ------------------------------------------------------------------------------ planted links


@pytest.mark.parametrize("command", ["merge", "relabel"])
def test_a_planted_temp_file_link_is_not_followed(data, tmp_path, command):
    victim = tmp_path / "victim.txt"
    victim.write_text("root's file\n")
    out = tmp_path / "out.jsonl"
    # the temporary name the old code used, predictable from the pid
    (tmp_path / f".{out.name}.{os.getpid()}.tmp").symlink_to(victim)
    if command == "merge":
        merge_datasets([data], out)
    else:
        relabel_dataset(data, out, progress=False)
    assert victim.read_text() == "root's file\n"
    assert not out.is_symlink() and [r["index"] for r in load_dataset(out)] == [0, 1]


# ------------------------------------------------------------------------------ worker lifetime, locks


def _lock_holders(path) -> list[int]:
    """The pids of the processes holding a descriptor on ``path`` (from /proc)."""
    st = os.stat(path)
    pids = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                s = os.stat(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if (s.st_dev, s.st_ino) == (st.st_dev, st.st_ino):
                pids.append(int(pid))
                break
    return pids


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc is Linux's")
def test_kill_9_of_a_dataset_run_leaves_no_worker_and_no_lock(tmp_path):
    out = tmp_path / "d.jsonl"
    # chunks of 4 tasks x 61 starts: each worker is busy for many seconds when the parent is killed
    argv = [
        "dataset",
        "--n",
        "8",
        "--seed",
        "5",
        "--multistart-k",
        "60",
        "--workers",
        "2",
        "--out",
        str(out),
        "--quiet",
    ]
    with killed_with_workers(argv) as workers:
        assert not alive(workers), f"workers {sorted(alive(workers))} outlived their parent"
        assert not _lock_holders(out)
        assert out.read_bytes().count(b"\n") == 0  # no chunk had finished: any settings may resume
        assert run_dataset(out, n=1) == 0  # not refused as locked
