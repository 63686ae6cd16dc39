"""Provenance: the commit recorded is the package's own checkout's, never the working directory's."""

import os
import subprocess

import pytest

import uvms_gym
from uvms_gym.provenance import package_commit


def _git(cwd, *args) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()


@pytest.fixture
def other_repo(tmp_path):
    try:
        _git(tmp_path, "init", "-q")
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("git is not available")
    (tmp_path / "f.txt").write_text("x")
    _git(tmp_path, "add", "f.txt")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "unrelated")
    return tmp_path, _git(tmp_path, "rev-parse", "HEAD")


def test_the_commit_is_the_packages_not_the_working_directorys(other_repo, monkeypatch):
    repo, head = other_repo
    monkeypatch.chdir(repo)
    monkeypatch.setenv("GIT_DIR", str(repo / ".git"))  # (not even an exported GIT_DIR redirects it)
    got = package_commit()
    assert got != head
    pkg = os.path.dirname(os.path.abspath(uvms_gym.__file__))
    monkeypatch.delenv("GIT_DIR")
    try:
        tracked = _git(pkg, "ls-files", "--error-unmatch", "__init__.py")
    except subprocess.CalledProcessError:
        tracked = ""
    assert got == (_git(pkg, "rev-parse", "HEAD") if tracked else "")


def test_a_package_copy_the_repository_does_not_track_records_no_commit(other_repo):
    repo, _ = other_repo
    pkg = repo / ".venv" / "site-packages" / "uvms_gym"  # an installed copy inside another project
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    assert package_commit(pkg) == ""
    _git(repo, "add", "-f", str(pkg / "__init__.py"))
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "vendored")
    assert package_commit(pkg) == _git(repo, "rev-parse", "HEAD")  # a checkout that holds it: its HEAD
