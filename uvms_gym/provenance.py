"""Provenance, the package's bottom layer: which commit of uvms_gym produced a result.

Cards, benchmark JSONs and experiment records name the commit of the package's own source
checkout. Git runs in the package's directory, never the caller's working directory (whose
repository may be any project), with ``GIT_*`` variables cleared, and its HEAD is recorded only if
that repository tracks this package's ``__init__.py``: an installed copy inside some other
repository's (ignored) virtual environment records none.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

__all__ = ["package_commit"]


def package_commit(package_dir: str | Path | None = None) -> str:
    """The commit of the package's own source checkout, or "" when it is not in one."""
    pkg = Path(package_dir) if package_dir is not None else Path(__file__).resolve().parent
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}

    def git(*args: str) -> str | None:
        try:
            r = subprocess.run(["git", *args], cwd=pkg, env=env, capture_output=True, text=True, timeout=5)
        except (OSError, subprocess.SubprocessError):
            return None
        return r.stdout.strip() if r.returncode == 0 else None

    if not (pkg / "__init__.py").is_file() or git("rev-parse", "--is-inside-work-tree") != "true":
        return ""
    if git("ls-files", "--error-unmatch", "--", "__init__.py") is None:
        return ""  # (the repository around it does not hold this package)
    return git("rev-parse", "HEAD") or ""
