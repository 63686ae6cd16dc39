"""The job runner: run a function over a list of jobs in this process, a process pool or on Ray.

A generic layer below ``eval`` and ``train`` (it imports nothing of theirs): the expert dataset and
the benchmark both hand it their chunks of tasks.

Backends: ``process`` (a local process pool) and ``ray`` (a Ray cluster: ``ray.init(address=...)``
from ``ray_address`` or ``RAY_ADDRESS``, else a local one with ``workers`` CPUs). A job's result
must be a deterministic function of the job for both to give the same results; a Ray task whose
worker dies is retried (``RAY_MAX_RETRIES``), and a result is yielded only once its job has
returned, so a caller that writes what it is given writes a retried job's result once.

Timings taken inside a job exclude the workers' start-up on both backends: with a ``warmup`` job,
every worker runs ``fn(warmup)`` once (its result dropped) before its first job, and on Ray the
driver waits for one warm-up on each of the cluster's CPUs (on distinct workers, held together by
a barrier) before it submits a job, so no timed job shares the machine with a worker still
starting (Ray's own processes, imports, a problem being built).

Pool workers live exactly as long as the process that started them: each drops its inherited
copies of the descriptors registered with :func:`kept_from_workers` (a lock stays the parent's) and
dies with its parent (``PR_SET_PDEATHSIG`` on Linux, a watchdog on the parent's pid elsewhere), so
a ``kill -9`` of the parent leaves neither workers nor a lock.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from .errors import UserInputError

__all__ = [
    "BACKENDS",
    "RAY_MAX_RETRIES",
    "check_backend",
    "check_workers",
    "chunked",
    "kept_from_workers",
    "ray_cluster",
    "run_jobs",
]

BACKENDS = ("process", "ray")
# Ray retries a task whose worker process died this many times (a node lost, a killed worker).
RAY_MAX_RETRIES = 3
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>

_PARENT_ONLY_FDS: set[int] = set()  # descriptors a forked pool worker points at /dev/null
_WARMED: set[str] = set()  # the warm-ups (by run) this process has run
RAY_BARRIER_S = 60.0  # a Ray warm-up waits at most this long for the others to start (then goes on)


@contextlib.contextmanager
def kept_from_workers(fd: int) -> Iterator[None]:
    """While in the block, pool workers started by :func:`run_jobs` drop their inherited copy of ``fd``."""
    _PARENT_ONLY_FDS.add(fd)
    try:
        yield
    finally:
        _PARENT_ONLY_FDS.discard(fd)


def check_backend(backend: object) -> None:
    """Refuse a ``backend`` other than ``process`` and ``ray``."""
    if backend not in BACKENDS:
        raise UserInputError(f"backend: expected 'process' or 'ray', got {backend!r}")


def check_workers(workers: object) -> None:
    """Refuse a ``workers`` count that is not a positive integer."""
    if not (isinstance(workers, (int, np.integer)) and not isinstance(workers, bool)) or workers < 1:
        raise UserInputError(f"workers: expected a positive integer, got {workers!r}")


def chunked(items: Sequence, size: int) -> list:
    """``items`` cut into consecutive slices of ``size`` (the last one shorter)."""
    return [items[i : i + size] for i in range(0, len(items), size)]


@contextlib.contextmanager
def ray_cluster(address: str | None = None, num_cpus: int = 2) -> Iterator:
    """Ray, connected to the cluster at ``address`` (or ``RAY_ADDRESS``), else to a local cluster of
    ``num_cpus`` CPUs started here and shut down on exit. An already initialised Ray is used as is."""
    try:
        import ray
    except ImportError:
        raise UserInputError("backend: 'ray' needs the optional extra: pip install 'uvms-gym[ray]'") from None
    if ray.is_initialized():
        yield ray
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        # address="local": a new cluster, not one a `ray start` on this machine left behind
        ray.init(address="local", num_cpus=max(1, int(num_cpus)), include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()


def _watch_parent(parent: int) -> None:
    while True:
        if os.getppid() != parent:  # re-parented: the parent is gone
            os._exit(1)
        time.sleep(0.5)


def _warm(token: str, fn: Callable, warmup) -> None:
    """``fn(warmup)`` once per process and run (``token``); nothing without a warm-up job."""
    if warmup is not None and token not in _WARMED:
        fn(warmup)
        _WARMED.add(token)


def _call(token: str, fn: Callable, warmup, job):
    """A Ray task: the warm-up first if this worker has not run it (a worker started late, a retry)."""
    _warm(token, fn, warmup)
    return fn(job)


def _warm_ray_workers(ray, token: str, fn: Callable, warmup) -> list[int]:
    """One warm-up per CPU of the cluster, each on its own worker (they wait for each other at a
    barrier, at most ``RAY_BARRIER_S``), finished before any job is submitted; their pids."""
    n = max(1, int(ray.cluster_resources().get("CPU", 1)))

    @ray.remote(num_cpus=0)
    class Barrier:
        def __init__(self):
            self.pids: set[int] = set()

        def arrive(self, pid: int) -> int:
            self.pids.add(pid)
            return len(self.pids)

    barrier = Barrier.remote()  # type: ignore[attr-defined]

    def start(barrier, n: int) -> int:
        from uvms_gym import parallel

        deadline = time.monotonic() + parallel.RAY_BARRIER_S
        while ray.get(barrier.arrive.remote(os.getpid())) < n and time.monotonic() < deadline:
            time.sleep(0.05)
        parallel._warm(token, fn, warmup)
        return os.getpid()

    try:
        return ray.get([ray.remote(max_retries=RAY_MAX_RETRIES)(start).remote(barrier, n) for _ in range(n)])
    finally:
        ray.kill(barrier)


def _worker_init(parent: int, token: str = "", fn: Callable | None = None, warmup=None) -> None:
    """Run first in every pool worker: tie its life to its parent's and drop inherited descriptors.

    A forked worker holds copies of the parent's descriptors, so without this a locked file stays
    locked, and the worker burns CPU, after a ``kill -9`` of the parent. The copies registered with
    :func:`kept_from_workers` are pointed at ``/dev/null`` (their numbers stay taken, so nothing
    closes a reused descriptor); on Linux the kernel then sends SIGKILL when the parent dies
    (``PR_SET_PDEATHSIG``), elsewhere a daemon thread watches the parent's pid.
    """
    if _PARENT_ONLY_FDS:
        null = os.open(os.devnull, os.O_RDWR)
        for fd in _PARENT_ONLY_FDS:
            with contextlib.suppress(OSError):
                os.dup2(null, fd)
        os.close(null)
    tied = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            tied = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            tied = False
    if os.getppid() != parent:  # the parent died before the tie was made
        os._exit(1)
    if not tied:
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="uvms-gym-parent-watch").start()
    if fn is not None:
        _warm(token, fn, warmup)


def run_jobs(
    fn: Callable, jobs: list, workers: int, backend: str, ray_address: str | None = None, warmup=None
) -> Iterator:
    """``fn(job)`` for every job, yielded as each finishes: in this process (``workers`` <= 1), a
    process pool whose workers die with this process (:func:`_worker_init`), or Ray tasks retried
    on worker failure (``RAY_MAX_RETRIES``). ``warmup``: a job each worker (this process when
    ``workers`` <= 1) runs once first, its result dropped (the set-up a job's timing must not
    include, e.g. a chunk of no tasks); on Ray the workers start and warm up before any job
    (module docstring)."""
    check_backend(backend)
    check_workers(workers)
    token = uuid.uuid4().hex
    if backend == "ray":
        with ray_cluster(ray_address, workers) as ray:
            _warm_ray_workers(ray, token, fn, warmup)
            remote = ray.remote(max_retries=RAY_MAX_RETRIES)(_call).options(name=getattr(fn, "__name__", "job"))
            pending = [remote.remote(token, fn, warmup, j) for j in jobs]
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                yield ray.get(ready[0])
        return
    if workers <= 1:
        _warm(token, fn, warmup)
        for j in jobs:
            yield fn(j)
        return
    init = (os.getpid(), token, fn, warmup)
    with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init, initargs=init) as pool:
        try:
            for fut in as_completed([pool.submit(fn, j) for j in jobs]):
                yield fut.result()
        except (KeyboardInterrupt, GeneratorExit):  # stopped early: the queued jobs are not run on exit
            pool.shutdown(wait=False, cancel_futures=True)
            raise
