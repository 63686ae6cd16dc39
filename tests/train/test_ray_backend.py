"""The Ray backend on a local 2-CPU cluster: the same rows as the process backend, a driver killed
mid-run resumes, and a worker killed mid-task is retried with no row lost or duplicated."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="the optional 'ray' extra is not installed (pip install -e '.[ray]')")

from uvms_gym.eval.benchmark import run_benchmark  # noqa: E402
from uvms_gym.tasks import sample_tasks  # noqa: E402
from uvms_gym.train.dataset import build_dataset  # noqa: E402
from uvms_gym.train.store import load_dataset  # noqa: E402

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="finds Ray workers through /proc")

N, SEED, K = 12, 3, 1


@pytest.fixture(autouse=True)
def local_cluster(monkeypatch):
    """A local 2-CPU cluster of the test's own, whatever RAY_ADDRESS the environment names."""
    monkeypatch.delenv("RAY_ADDRESS", raising=False)


def _content(rows: list[dict]) -> list[dict]:
    """Rows without their timing (the only field that may differ between runs)."""
    return [{k: v for k, v in r.items() if k != "time_s"} for r in sorted(rows, key=lambda r: r["index"])]


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _task_pids() -> list[int]:
    """Processes of this machine executing the dataset's Ray task (Ray titles them ``ray::_work``)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if (d / "cmdline").read_bytes().startswith(b"ray::_work"):
                    pids.append(int(d.name))
            except OSError:
                continue
    return pids


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> list[dict]:
    out = tmp_path_factory.mktemp("ref") / "ref.jsonl"
    build_dataset(N, SEED, out, workers=1, multistart_k=K, progress=False)
    return _content(load_dataset(out, successful_only=False))


def test_driver_crash_resume_and_a_killed_worker_lose_and_duplicate_no_row(tmp_path, reference):
    out = tmp_path / "ray.jsonl"
    cmd = [sys.executable, "-m", "uvms_gym.cli", "dataset", "--n", str(N), "--seed", str(SEED)]
    cmd += ["--multistart-k", str(K), "--out", str(out), "--backend", "ray", "--workers", "1", "--quiet"]
    env = dict(os.environ, RAY_ADDRESS="")  # a local cluster, whatever the environment says
    # 1. The driver is killed (SIGKILL, with the cluster it started) once the first chunk is written.
    driver = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 240
        while not (out.exists() and out.read_bytes().count(b"\n") >= 1):
            assert driver.poll() is None, driver.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "no row written in 240 s"
            time.sleep(0.05)
    finally:
        os.killpg(driver.pid, signal.SIGKILL)
        driver.wait()
    # Its workers are in their own sessions: one still running a task would be the one killed below,
    # so wait for them to notice the dead cluster, and end the ones this run started that do not.
    deadline = time.monotonic() + 15
    while _task_pids() and time.monotonic() < deadline:
        time.sleep(0.1)
    for pid in _task_pids():
        os.kill(pid, signal.SIGKILL)
    partial = _lines(out)
    assert 1 <= len(partial) < N  # the crash left the run unfinished

    # 2. The rerun resumes on a 2-CPU cluster, and one worker is killed while it runs a task.
    killed: list[int] = []
    stop = threading.Event()

    def kill_one_worker():
        while not stop.is_set() and not killed:
            pids = _task_pids()
            if pids:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
            time.sleep(0.02)

    killer = threading.Thread(target=kill_one_worker, daemon=True)
    killer.start()
    try:
        build_dataset(N, SEED, out, workers=2, multistart_k=K, backend="ray", progress=False)
    finally:
        stop.set()
        killer.join()
    assert killed, "no Ray worker was seen running a task"
    rows = _lines(out)
    assert sorted(r["index"] for r in rows) == list(range(N))  # none lost, none twice
    assert _content(rows) == reference  # identical to the process backend for the same seed


def test_benchmark_on_ray_gives_the_process_backend_results():
    tasks = sample_tasks(3, seed=2)
    kwargs = dict(starts=("cold", "multistart"), multistart_k=2, workers=2)
    local = run_benchmark(tasks, **kwargs)
    on_ray = run_benchmark(tasks, backend="ray", **kwargs)
    assert on_ray["meta"]["backend"] == "ray"

    def strip(out):
        return [{k: v for k, v in r.items() if k != "solve_time_s"} for r in out["results"]]

    assert strip(on_ray) == strip(local)


def test_ray_workers_warm_up_once_each_before_any_job_and_the_results_are_unchanged(tmp_path):
    from uvms_gym.parallel import run_jobs

    def job(x):  # a local function: Ray ships it by value
        if isinstance(x, str):  # the warm-up job: leave a mark naming this worker and the moment
            Path(x, f"{os.getpid()}-{time.monotonic_ns()}").touch()
            return None
        return os.getpid(), time.monotonic_ns(), x * x

    out = list(run_jobs(job, list(range(8)), 2, "ray", warmup=str(tmp_path)))
    marks = [tuple(int(v) for v in p.name.split("-")) for p in tmp_path.iterdir()]
    warmed = [pid for pid, _ in marks]
    assert len(warmed) == len(set(warmed)) == 2  # once on each of the cluster's 2 CPUs' workers
    assert sorted(x for _, _, x in out) == [x * x for x in range(8)]  # the process backend's results
    assert {pid for pid, _, _ in out} <= set(warmed)  # every job ran on a warmed worker...
    assert min(t for _, t, _ in out) > max(t for _, t in marks)  # ...after every warm-up had finished
