"""Helpers of the damaged-cache tests (tests/test_codegen.py, tests/optim/test_fastverify_cache.py)."""

import logging
import os
from pathlib import Path


def replace_bytes(lib: Path, data: bytes) -> None:
    """Overwrite ``lib`` by a rename, as a bad copy or a sync tool would (this process may have the old file mapped)."""
    tmp = lib.with_name(lib.name + ".damage")
    tmp.write_bytes(data)
    os.replace(tmp, lib)


def codegen_warnings(caplog) -> list[str]:
    """The warnings uvms_gym.codegen logged."""
    return [r.getMessage() for r in caplog.records if r.name == "uvms_gym.codegen" and r.levelno >= logging.WARNING]
