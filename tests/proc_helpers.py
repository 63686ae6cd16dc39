"""Process-tree helpers for the fault tests (Linux /proc): who is still alive after a kill -9."""

import os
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
