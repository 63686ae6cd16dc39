"""Helpers of the damaged-cache and cache-trust tests (tests/test_codegen.py, tests/test_cache_trust.py,
tests/optim/test_fastverify_cache.py)."""

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path


def replace_bytes(lib: Path, data: bytes) -> None:
    """Overwrite ``lib`` by a rename, as a bad copy or a sync tool would (this process may have the old file mapped)."""
    tmp = lib.with_name(lib.name + ".damage")
    tmp.write_bytes(data)
    os.replace(tmp, lib)


def codegen_warnings(caplog) -> list[str]:
    """The warnings uvms_gym.codegen logged."""
    return [r.getMessage() for r in caplog.records if r.name == "uvms_gym.codegen" and r.levelno >= logging.WARNING]


# ---------------------------------------------------------------- planted libraries (tests/test_cache_trust.py)

MARKER_ENV = "UVMS_TEST_PLANT_MARKER"
CC = shutil.which("gcc") or shutil.which("cc")

_CONSTRUCTOR = r"""
#include <stdio.h>
#include <stdlib.h>
/* What an attacker's library does the moment the dynamic loader maps it. */
__attribute__((constructor)) static void uvms_test_planted(void) {
  const char* path = getenv("UVMS_TEST_PLANT_MARKER");
  FILE* f = path ? fopen(path, "w") : NULL;
  if (f) { fputs("planted code ran\n", f); fclose(f); }
}
"""


def recorded_key(lib: Path) -> str | None:
    """The key in ``lib``'s hash record (None: a record without one, as the old format had)."""
    lines = lib.with_name(lib.name + ".sha256").read_text(encoding="ascii").splitlines()
    return next((ln.split(None, 1)[1] for ln in lines[1:] if ln.startswith("key ")), None)


def plant_library(lib: Path, source: str, key: str | None) -> None:
    """Replace ``lib`` by ``source`` (C) compiled with a constructor that writes ``$UVMS_TEST_PLANT_MARKER``,
    with a hash record that matches it in every way a record can: its SHA-256 and, when ``key`` is
    given, that key, which the library also carries in its bytes as a genuine one does."""
    text = _CONSTRUCTOR + source
    if key is not None:
        text += f'\nstatic const char planted_key[] __attribute__((used)) = "UVMS_GYM_CACHE_KEY={key}";\n'
    with tempfile.TemporaryDirectory() as tmp:
        src, out = Path(tmp) / "planted.c", Path(tmp) / "planted.so"
        src.write_text(text)
        subprocess.run([CC, "-shared", "-fPIC", "-O0", str(src), "-o", str(out)], check=True, capture_output=True)
        data = out.read_bytes()
    replace_bytes(lib, data)
    record_hash(lib, key)


def record_hash(lib: Path, key: str | None) -> None:
    """Write ``lib``'s hash record for its present bytes (as ``sha256sum`` would, plus ``key`` if given)."""
    data = lib.read_bytes()
    text = f"{hashlib.sha256(data).hexdigest()}  {lib.name}\n" + (f"key {key}\n" if key is not None else "")
    lib.with_name(lib.name + ".sha256").write_text(text, encoding="ascii")
