"""Process-tree helpers for the fault tests (Linux /proc): who is still alive after a kill -9."""

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def _state(pid) -> bytes | None:
    try:
        return Path(f"/proc/{pid}/stat").read_bytes().rsplit(b")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None


def descendants(root: int) -> set[int]:
    """Living (not zombie) descendants of ``root``, from /proc."""
    parent = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            stat = Path(f"/proc/{pid}/stat").read_bytes().rsplit(b")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if stat[0] != b"Z":
            parent[int(pid)] = int(stat[1])
    found, frontier = set(), {root}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier} - found
        found |= frontier
    return found


def alive(pids) -> set[int]:
    """Those of ``pids`` that are still running (zombies count as gone)."""
    return {pid for pid in pids if _state(pid) not in (None, b"Z")}


@contextlib.contextmanager
def killed_with_workers(argv: list[str], n_workers: int = 2):
    """Run ``uvms-gym argv`` until its pool has ``n_workers`` busy workers, ``kill -9`` it, and yield the
    workers' pids once they have had 5 s to die (the caller asserts none is alive); any that
    outlived their parent are killed afterwards."""
    proc = subprocess.Popen([sys.executable, "-m", "uvms_gym.cli", *argv], stderr=subprocess.DEVNULL)
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 60
        while len(workers) < n_workers and time.monotonic() < deadline and proc.poll() is None:
            workers = descendants(proc.pid)
            time.sleep(0.1)
        assert len(workers) >= n_workers, "the pool did not start"
        time.sleep(1.5)  # the workers are solving
        assert proc.poll() is None
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 5
        while alive(workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        yield workers
    finally:
        for pid in alive(workers):
            os.kill(pid, signal.SIGKILL)
