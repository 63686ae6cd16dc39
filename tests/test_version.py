"""The package version: written once (``uvms_gym.__version__``), read by pyproject.toml, recorded in CHANGELOG.md.

Nothing here asks the installed metadata (``importlib.metadata``): an editable install made before a bump
would report the old version, and the source tree is what these checks are about.
"""

from __future__ import annotations

import re
from pathlib import Path

import uvms_gym

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]

# PEP 440's canonical public version (Appendix B of the PEP), without local versions.
_PEP440 = re.compile(
    r"([1-9][0-9]*!)?(0|[1-9][0-9]*)(\.(0|[1-9][0-9]*))*((a|b|rc)(0|[1-9][0-9]*))?"
    r"(\.post(0|[1-9][0-9]*))?(\.dev(0|[1-9][0-9]*))?"
)
_RELEASE = re.compile(r"^## \[([^\]]+)\] - (\d{4}-\d{2}-\d{2})\s*$", re.MULTILINE)


def _released() -> list[tuple[str, str]]:
    """(version, date) of every released entry of CHANGELOG.md, newest first."""
    return _RELEASE.findall((ROOT / "CHANGELOG.md").read_text(encoding="utf-8"))


def test_the_version_is_pep_440():
    assert isinstance(uvms_gym.__version__, str)
    assert _PEP440.fullmatch(uvms_gym.__version__), uvms_gym.__version__


def test_the_version_is_the_changelogs_latest_release():
    releases = _released()
    assert releases, "CHANGELOG.md has no '## [X.Y.Z] - YYYY-MM-DD' entry"
    assert releases[0][0] == uvms_gym.__version__


def test_the_changelog_lists_releases_newest_first():
    from packaging.version import Version

    releases = _released()
    versions = [Version(v) for v, _ in releases]
    assert versions == sorted(versions, reverse=True) and len(set(versions)) == len(versions)
    dates = [d for _, d in releases]
    assert dates == sorted(dates, reverse=True)
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    assert text.index("## [Unreleased]") < text.index(f"## [{releases[0][0]}]")


def test_pyproject_reads_the_version_from_the_package():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert "version" not in project["project"]  # written once, in uvms_gym/__init__.py
    assert "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "uvms_gym.__version__"}


def test_the_version_is_a_literal_setuptools_can_read_without_importing():
    # setuptools evaluates ``attr`` statically when the assignment is a literal, so building needs none of the
    # package's dependencies; an expression would make it import uvms_gym (numpy, casadi, MuJoCo...).
    source = (ROOT / "uvms_gym" / "__init__.py").read_text(encoding="utf-8")
    assert re.search(rf'^__version__ = "{re.escape(uvms_gym.__version__)}"', source, re.MULTILINE)
