"""Faults of the expert datasets (issue #21): forged rows, planted temp-file links, special files as
inputs and outputs, workers orphaned by a kill -9 and the lock they held."""

import ctypes
import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tests.proc_helpers import alive, descendants
from uvms_gym.cli import main
from uvms_gym.train.dataset import (
    _locked,
    load_dataset,
    merge_datasets,
    relabel_dataset,
    run_jobs,
)

BASE = ["--workers", "1", "--quiet"]


def _dataset(out, n=2, seed=5, k=0, *extra):
    return main(
        ["dataset", "--n", str(n), "--seed", str(seed), "--multistart-k", str(k), "--out", str(out), *BASE, *extra]
    )


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A 2-task dataset of seed 5, k = 0, both tasks with a verified optimum (tests work on copies)."""
    path = tmp_path_factory.mktemp("made") / "d.jsonl"
    assert _dataset(path) == 0
    assert all(r["success"] for r in load_dataset(path, successful_only=False))
    return path


@pytest.fixture
def data(made, tmp_path):
    path = tmp_path / "d.jsonl"
    shutil.copy(made, path)
    return path


def _rows(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines()]


def _write(path, rows):
    Path(path).write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


# ------------------------------------------------------------------------------ item 10: forged rows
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
    rows = _rows(data)
    FORGERIES[how][0](rows[1])
    return _write(tmp_path / "forged.jsonl", rows)


@pytest.mark.parametrize("how", sorted(FORGERIES))
def test_merge_drops_a_forged_row_with_a_warning_naming_the_line(data, tmp_path, capsys, how):
    forged = _forge(data, tmp_path, how)
    out = tmp_path / "merged.jsonl"
    assert main(["dataset-merge", str(data), str(forged), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert f"{forged} line 2: {FORGERIES[how][1]}" in captured.err, captured.err
    assert "Traceback" not in captured.err
    assert "0 labels improved" in captured.out
    honest = {r["index"]: r for r in _rows(data)}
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


# ------------------------------------------------------------------------------ item 3: planted links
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


# ------------------------------------------------------------------------------ bounded reads, special files
SPECIAL_FILES = """
import sys
from uvms_gym.train.dataset import DatasetError, build_dataset, load_dataset, merge_datasets
fifo, out = sys.argv[1:3]
for what, call in [
    ("device", lambda: load_dataset("/dev/zero")),
    ("fifo", lambda: load_dataset(fifo)),
    ("merge", lambda: merge_datasets([fifo], out)),
    ("output", lambda: build_dataset(1, 0, fifo, workers=1, multistart_k=0, progress=False)),
]:
    try:
        call()
    except DatasetError as exc:
        assert "not a regular file" in str(exc), (what, str(exc))
        print(what, "refused")
    else:
        print(what, "accepted")
"""


def _run_capped(argv, timeout=60):
    """A Python subprocess with its address space capped at 1.5 GB and a timeout: a regression (an
    unbounded read of /dev/zero, a FIFO opened blocking) fails there, not the machine or the run."""
    import resource

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (3 * 2**29, 3 * 2**29))

    try:
        return subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=timeout, preexec_fn=cap)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{' '.join(argv)[:80]} hangs")


def test_a_device_or_fifo_as_a_dataset_is_refused_at_once(tmp_path):
    fifo = tmp_path / "fifo.jsonl"
    os.mkfifo(fifo)
    proc = _run_capped(["-c", SPECIAL_FILES, str(fifo), str(tmp_path / "merged.jsonl")])
    assert proc.stdout.split("\n")[:4] == [f"{w} refused" for w in ("device", "fifo", "merge", "output")], (
        proc.stdout + proc.stderr[-2000:]
    )


def test_a_fifo_as_input_or_output_does_not_hang_the_cli(tmp_path):
    fifo = tmp_path / "fifo.jsonl"
    os.mkfifo(fifo)
    merge = ["dataset-merge", str(fifo), "--out", str(tmp_path / "m.jsonl")]
    for argv in (merge, ["dataset", "--n", "1", "--out", str(fifo), "--quiet"]):
        proc = _run_capped(["-m", "uvms_gym.cli", *argv])
        assert proc.returncode == 2 and "not a regular file" in proc.stderr, proc.stderr[-2000:]


# ------------------------------------------------------------------------------ item 4: worker lifetime, locks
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


def _worker_state(path):
    """Run in a pool worker: (its pid, whether it holds a descriptor on ``path``, its parent-death signal)."""
    st = os.stat(path)
    holds = False
    for fd in os.listdir("/proc/self/fd"):
        try:
            s = os.stat(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        holds |= (s.st_dev, s.st_ino) == (st.st_dev, st.st_ino)
    pr_get_pdeathsig = 2
    sig = ctypes.c_int(0)
    ctypes.CDLL(None).prctl(pr_get_pdeathsig, ctypes.byref(sig), 0, 0, 0)
    return os.getpid(), holds, sig.value


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and prctl are Linux's")
def test_pool_workers_hold_no_lock_and_die_with_their_parent(tmp_path):
    out = tmp_path / "d.jsonl"
    with _locked(out, "dataset"):
        states = list(run_jobs(_worker_state, [str(out)] * 4, 2, "process"))
        assert _lock_holders(out) == [os.getpid()]
    assert os.getpid() not in {pid for pid, _, _ in states}  # (run in workers)
    assert not any(holds for _, holds, _ in states)  # the lock is the parent's only
    assert all(sig == signal.SIGKILL for _, _, sig in states)  # and the workers die with it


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
    proc = subprocess.Popen([sys.executable, "-m", "uvms_gym.cli", *argv], stderr=subprocess.PIPE)
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 60
        while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
            workers = descendants(proc.pid)
            time.sleep(0.1)
        assert len(workers) >= 2, "the pool did not start"
        time.sleep(1.5)  # the workers are solving
        assert proc.poll() is None
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 5
        while alive(workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not alive(workers), f"workers {sorted(alive(workers))} outlived their parent"
        assert not _lock_holders(out)
        assert out.read_bytes().count(b"\n") == 0  # no chunk had finished: any settings may resume
        assert _dataset(out, n=1) == 0  # not refused as locked
    finally:
        for pid in alive(workers):
            os.kill(pid, signal.SIGKILL)


def test_a_stale_lock_whose_holder_is_gone_is_taken_over(data, capsys):
    """The lock is held by a process left behind (as an older version's orphaned workers did) while
    the process that took it is gone: the resume warns, takes the lock over and proceeds."""
    script = textwrap.dedent(
        f"""
        import fcntl, os, time
        fh = open({str(data)!r}, "ab")
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        child = os.fork()
        if child == 0:
            null = os.open(os.devnull, os.O_RDWR)
            for fd in (0, 1, 2):  # (the test reads the parent's output to its end)
                os.dup2(null, fd)
            time.sleep(120)
            os._exit(0)
        print(os.getpid(), child, flush=True)
        os._exit(0)
        """
    )
    found = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    taker, orphan = map(int, found.stdout.split())
    try:
        before = data.read_bytes()
        with data.open("ab") as fh, pytest.raises(BlockingIOError):  # really still locked
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert _dataset(data) == 0
        err = capsys.readouterr().err
        assert f"{data} was locked by process {taker}, which is gone" in err and "taking the lock over" in err
        assert data.read_bytes() == before  # resumed: nothing to redo, nothing lost
        assert [r["index"] for r in load_dataset(data)] == [0, 1]
    finally:
        os.kill(orphan, signal.SIGKILL)


def test_a_lock_held_by_a_running_process_is_still_refused(data, capsys):
    with data.open("ab") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert _dataset(data) == 2
    assert f"{data} is locked by another running uvms-gym process" in capsys.readouterr().err
