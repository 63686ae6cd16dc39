"""The dataset store: files from older versions and rows of two runs refused, damaged lines skipped
with a warning naming the line, the output locked (a stale lock taken over), special files refused."""

import fcntl
import json
import os
import signal
import subprocess
import sys
import textwrap

import pytest

from tests.train.dataset_helpers import one_line_error, run_dataset
from uvms_gym.train.store import load_dataset


def test_a_file_from_an_older_version_is_refused(data, capsys):
    rows = [json.loads(line) for line in data.read_text().splitlines()]
    data.write_text(
        "".join(json.dumps({k: v for k, v in r.items() if k not in ("format", "settings")}) + "\n" for r in rows)
    )
    assert run_dataset(data) == 2
    err = one_line_error(capsys)
    assert "older" in err and "regenerate" in err and "--out" in err
    with pytest.raises(ValueError, match="older"):
        load_dataset(data)


def test_a_second_run_on_a_locked_file_is_refused(data, capsys):
    before = data.read_bytes()
    with data.open("ab") as fh:  # another run holds the file
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert run_dataset(data) == 2
        err = one_line_error(capsys)
    assert f"{data} is locked by another running uvms-gym process" in err
    assert data.read_bytes() == before
    assert run_dataset(data) == 0  # lock released: the run proceeds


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
    assert run_dataset(data) == 0  # resumes (nothing to do), warning on stderr, no traceback
    err = capsys.readouterr().err
    assert f"{data} line 2: {problem}" in err and "Traceback" not in err


def test_a_damaged_row_is_skipped_and_redone(data, capsys):
    lines = data.read_text().splitlines()
    row = json.loads(lines[1])
    row["eta"] = "oops"
    data.write_text(lines[0] + "\n" + json.dumps(row) + "\n")
    with pytest.warns(UserWarning, match="line 2: 'eta' must be a list"):
        assert [r["index"] for r in load_dataset(data, successful_only=False)] == [0]
    assert run_dataset(data) == 0
    assert "line 2: 'eta' must be a list" in capsys.readouterr().err
    with pytest.warns(UserWarning, match="line 2"):  # the damaged line stays, the task is redone
        assert [r["index"] for r in load_dataset(data, successful_only=False)] == [0, 1]


def test_rows_of_two_runs_in_one_file_are_refused(data, made, tmp_path):
    other = tmp_path / "seed6.jsonl"
    assert run_dataset(other, seed=6) == 0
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


SPECIAL_FILES = """
import sys
from uvms_gym.train.dataset import build_dataset, merge_datasets
from uvms_gym.train.store import DatasetError, load_dataset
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
        assert run_dataset(data) == 0
        err = capsys.readouterr().err
        assert f"{data} was locked by process {taker}, which is gone" in err and "taking the lock over" in err
        assert data.read_bytes() == before  # resumed: nothing to redo, nothing lost
        assert [r["index"] for r in load_dataset(data)] == [0, 1]
    finally:
        os.kill(orphan, signal.SIGKILL)


def test_a_lock_held_by_a_running_process_is_still_refused(data, capsys):
    with data.open("ab") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert run_dataset(data) == 2
    assert f"{data} is locked by another running uvms-gym process" in capsys.readouterr().err
