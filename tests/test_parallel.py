"""The job runner: in-process, pool and argument checks, and pool workers that drop the descriptors
kept from them (a dataset's lock) and die with their parent."""

import contextlib
import ctypes
import fcntl
import os
import signal
import sys

import pytest

from uvms_gym.errors import UserInputError
from uvms_gym.parallel import check_backend, check_workers, chunked, kept_from_workers, run_jobs


def _square(x):
    return x * x


def test_in_process_jobs_run_in_order_and_a_pool_runs_them_all():
    assert list(run_jobs(_square, [3, 1, 2], 1, "process")) == [9, 1, 4]
    assert sorted(run_jobs(_square, list(range(6)), 2, "process")) == [0, 1, 4, 9, 16, 25]


def test_chunks_are_consecutive_slices():
    assert chunked(list(range(7)), 3) == [[0, 1, 2], [3, 4, 5], [6]]
    assert chunked([], 4) == []


@pytest.mark.parametrize("workers", [0, -1, 1.5, True, "2"])
def test_workers_must_be_a_positive_integer(workers):
    with pytest.raises(UserInputError, match="^workers: expected a positive integer"):
        check_workers(workers)
    with pytest.raises(UserInputError, match="^workers: expected a positive integer"):
        list(run_jobs(_square, [1], workers, "process"))


def test_an_unknown_backend_is_refused():
    with pytest.raises(UserInputError, match="^backend: expected 'process' or 'ray', got 'threads'"):
        check_backend("threads")
    with pytest.raises(UserInputError, match="^backend: expected 'process' or 'ray'"):
        list(run_jobs(_square, [1], 1, "threads"))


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


@contextlib.contextmanager
def _flocked_and_kept(path):
    with path.open("ab") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        with kept_from_workers(fh.fileno()):
            yield


def _dataset_lock(path):
    from uvms_gym.train.store import locked

    return locked(path, "dataset")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and prctl are Linux's")
@pytest.mark.parametrize("hold", [_flocked_and_kept, _dataset_lock], ids=["kept_from_workers", "dataset_lock"])
def test_pool_workers_hold_no_lock_and_die_with_their_parent(tmp_path, hold):
    out = tmp_path / "d.jsonl"
    with hold(out):
        states = list(run_jobs(_worker_state, [str(out)] * 4, 2, "process"))
        with out.open("ab") as other, pytest.raises(BlockingIOError):  # the parent's lock still holds
            fcntl.flock(other.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    assert os.getpid() not in {pid for pid, _, _ in states}  # (run in workers)
    assert not any(holds for _, holds, _ in states)  # the lock is the parent's only
    assert all(sig == signal.SIGKILL for _, _, sig in states)  # and the workers die with it


def _marked(x):
    """The warm-up job (a directory) leaves a mark per call; a job returns its worker's pid."""
    if isinstance(x, str):
        with open(os.path.join(x, f"{os.getpid()}-{len(os.listdir(x))}"), "w"):
            pass
        return None
    return os.getpid(), x * x


def test_a_warm_up_job_runs_once_in_each_worker_before_its_jobs(tmp_path):
    for workers, sub in ((1, "one"), (2, "pool")):
        d = tmp_path / sub
        d.mkdir()
        out = list(run_jobs(_marked, list(range(6)), workers, "process", warmup=str(d)))
        warmed = [int(p.name.split("-")[0]) for p in d.iterdir()]
        assert len(warmed) == len(set(warmed)) >= 1  # once per worker
        assert {pid for pid, _ in out} <= set(warmed) and sorted(x for _, x in out) == [x * x for x in range(6)]
    assert list(run_jobs(_square, [2], 1, "process")) == [4]  # no warm-up job: nothing extra runs


def _slow_mark(args):
    import time

    folder, i = args
    time.sleep(0.2)
    open(os.path.join(folder, str(i)), "w").close()
    return i


def test_a_run_stopped_early_does_not_run_its_queued_jobs(tmp_path):
    """Closing the results (Ctrl-C in the caller) cancels the jobs not yet started, instead of running them all."""
    results = run_jobs(_slow_mark, [(str(tmp_path), i) for i in range(40)], 2, "process")
    next(results)
    results.close()  # GeneratorExit in run_jobs, as a KeyboardInterrupt in the consumer's loop would end it
    assert len(os.listdir(tmp_path)) < 10  # the 2 running (and a few started) finish; the rest never run
