"""docs/thesis-map.md names real code: every ``module:qualname`` in it resolves.

The map names code as ``module:qualname`` with the ``uvms_gym.`` prefix dropped (``optim.problem:HoverProblem._build``),
whole modules as ``module`` followed by "(module)", and data files and tests by their paths. A row that points at
code which has moved or been renamed fails here, named.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAP = ROOT / "docs" / "thesis-map.md"

_QUALIFIED = re.compile(r"`([a-z_][\w.]*):([A-Za-z_][\w.]*)`")
_MODULE = re.compile(r"`([a-z_][\w.]*)` \(module")
_PATH = re.compile(r"`((?:data|tests)/[\w./-]+?)(?:::(\w+))?`")


def _text() -> str:
    return MAP.read_text(encoding="utf-8")


def _resolve(module: str, qualname: str | None) -> str | None:
    """Why ``uvms_gym.<module>:<qualname>`` does not resolve, or None if it does."""
    name = f"uvms_gym.{module}"
    try:
        obj = importlib.import_module(name)
    except ImportError as exc:
        return f"{module}: no such module ({exc})"
    for part in qualname.split(".") if qualname else ():
        if not hasattr(obj, part):
            return f"{module}:{qualname}: no attribute {part!r}"
        obj = getattr(obj, part)
    return None


def code_references(text: str) -> list[tuple[str, str | None]]:
    """Every (module, qualname) the map names (qualname None for a whole module), in order, once each."""
    refs = [(m, q) for m, q in _QUALIFIED.findall(text)] + [(m, None) for m in _MODULE.findall(text)]
    return list(dict.fromkeys(refs))


def test_the_map_names_enough_code():
    refs = code_references(_text())
    assert len(refs) >= 50, refs  # the parser found the map's rows (a changed format would find none)


def test_every_code_reference_resolves():
    broken = [why for module, qualname in code_references(_text()) if (why := _resolve(module, qualname))]
    assert not broken, "docs/thesis-map.md names code that does not exist:\n" + "\n".join(broken)


def test_every_file_and_test_reference_exists():
    broken = []
    for path, test in dict.fromkeys(_PATH.findall(_text())):
        file = ROOT / "uvms_gym" / path if path.startswith("data/") else ROOT / path
        if not file.is_file():
            broken.append(f"{path}: no such file")
        elif test and not re.search(rf"^def {test}\(", file.read_text(encoding="utf-8"), re.MULTILINE):
            broken.append(f"{path}::{test}: no such test")
    assert not broken, "docs/thesis-map.md names files that do not exist:\n" + "\n".join(broken)


def test_no_commit_pinned_locations():
    assert not re.search(r"as of commit", _text(), re.IGNORECASE)


def test_a_broken_reference_is_named():
    assert _resolve("optim.problem", "HoverProblem._build") is None
    assert "no attribute 'nowhere'" in _resolve("optim.problem", "HoverProblem.nowhere")
    assert "no such module" in _resolve("case_studies", "CASES")
