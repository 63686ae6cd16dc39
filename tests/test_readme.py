"""The README runs as written.

* Every ```python block runs on its own in a fresh interpreter (a temporary working directory,
  ``MUJOCO_GL=osmesa``); a block whose first line is ``# slow`` runs only under ``-m slow``.
* Every ``uvms-gym`` line of the ```bash blocks is checked against the real parser: a line with
  ``[optional]`` parts, ``a|b`` alternatives or ``...`` is a synopsis (its command, each flag and
  each listed choice must exist); any other line must parse as written. The cheap commands of a
  block (:data:`RUN`) are then run in order in a temporary directory, as a newcomer would; paths
  of the clone (``uvms_gym/data/...``, ``docs/results/...``) are read from the repository.
* Every inline ```uvms-gym ...``` of the prose names a real command and real flags.
* The URDF example's ``[arm]`` table is the shipped example spec's.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from uvms_gym.cli import build_parser

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
EXAMPLE_SPEC = ROOT / "uvms_gym" / "data" / "examples" / "girona500_example_arm4.toml"
# Commands cheap enough to run from the README's shell blocks (the rest are parsed, not run).
RUN = ("spec", "solve", "tasks", "benchmark", "report", "case-study")
_FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.MULTILINE | re.DOTALL)
_SYNOPSIS = re.compile(r"\[|\||\.\.\.")


def _blocks(lang: str) -> list[tuple[int, str]]:
    """(line number, code) of every fenced block of ``lang``."""
    return [(README[: m.start()].count("\n") + 1, m.group(2)) for m in _FENCE.finditer(README) if m.group(1) == lang]


def _commands(code: str) -> list[str]:
    """The ``uvms-gym`` lines of a shell block: continuations joined, comments dropped."""
    lines, pending = [], ""
    for raw in code.splitlines():
        line = pending + re.sub(r"\s+#.*$", "", raw).strip()
        if line.endswith("\\"):
            pending = line[:-1].rstrip() + " "
            continue
        pending = ""
        if line.startswith("uvms-gym "):
            lines.append(line)
    return lines


def _subparsers() -> dict:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
    return sub.choices


def _check_synopsis(line: str) -> None:
    """The commands, flags and listed choices of a synopsis line exist."""
    parsers = _subparsers()
    words = line.split()[1:]
    commands = [words[0]]
    while len(words) > 2 and words[1] == "|":  # `uvms-gym intervene | valve-sweep | push-test ...`
        words = words[2:]
        commands.append(words[0])
    for command in commands:
        assert command in parsers, f"README: `{line}`: no command '{command}'"
    for flag, value in re.findall(r"(--[a-z][\w-]*)(?:[ =]([^\s\[\]]+))?", line):
        for command in commands:
            action = parsers[command]._option_string_actions.get(flag)
            assert action is not None, f"README: `{line}`: '{command}' has no flag {flag}"
            if action.choices and value and "|" in value:
                for choice in value.split("|"):
                    assert choice in action.choices, f"README: `{line}`: {flag} has no choice '{choice}'"


def _shell_lines() -> list[tuple[int, str]]:
    return [(n, line) for n, code in _blocks("bash") for line in _commands(code)]


def test_the_readme_has_blocks_to_check():
    assert len(_blocks("python")) >= 5 and len(_shell_lines()) >= 25


@pytest.mark.parametrize("line", [line for _, line in _shell_lines()], ids=[f"L{n}" for n, _ in _shell_lines()])
def test_every_shell_line_names_real_flags(line):
    if _SYNOPSIS.search(line):
        _check_synopsis(line)
        return
    try:
        build_parser().parse_args(shlex.split(line)[1:])
    except SystemExit:
        pytest.fail(f"README: `{line}` does not parse (see stderr)")


def test_every_inline_command_names_real_flags():
    spans = re.findall(r"`(uvms-gym [a-z][^`]*)`", README)
    assert len(spans) > 20
    for span in spans:
        _check_synopsis(span)


def _argv(line: str, cwd: Path) -> list[str]:
    """The line's words, with the clone's own files (read, never written) taken from the repository."""
    words = shlex.split(line)[1:]
    return [str(ROOT / w) if "/" in w and (ROOT / w).exists() and not (cwd / w).exists() else w for w in words]


def _uvms_gym() -> list[str]:
    script = Path(sys.executable).with_name("uvms-gym")
    return [str(script)] if script.exists() else [sys.executable, "-m", "uvms_gym.cli"]


def _runnable_blocks() -> list[tuple[int, list[str]]]:
    out = []
    for n, code in _blocks("bash"):
        lines = [line for line in _commands(code) if not _SYNOPSIS.search(line) and line.split()[1] in RUN]
        lines = [line for line in lines if "--backend ray" not in line]
        if lines:
            out.append((n, lines))
    return out


@pytest.mark.parametrize("lines", [b for _, b in _runnable_blocks()], ids=[f"L{n}" for n, _ in _runnable_blocks()])
def test_the_cheap_shell_lines_run(lines, tmp_path):
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    for line in lines:
        proc = subprocess.run(
            [*_uvms_gym(), *_argv(line, tmp_path)], cwd=tmp_path, capture_output=True, text=True, env=env, timeout=300
        )
        assert proc.returncode == 0, f"README: `{line}` exited {proc.returncode}:\n{proc.stderr[-3000:]}"


def _python_params():
    for n, code in _blocks("python"):
        marks = [pytest.mark.slow] if code.lstrip().startswith("# slow") else []
        yield pytest.param(code, id=f"L{n}", marks=marks)


@pytest.mark.parametrize("code", list(_python_params()))
def test_every_python_block_runs_on_its_own(code, tmp_path):
    (tmp_path / "snippet.py").write_text(code, encoding="utf-8")
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    proc = subprocess.run(
        [sys.executable, "snippet.py"], cwd=tmp_path, capture_output=True, text=True, env=env, timeout=900
    )
    assert proc.returncode == 0, f"README snippet:\n{code}\nfailed:\n{proc.stderr[-3000:]}"


def test_the_urdf_example_is_the_shipped_one():
    (arm,) = [code for _, code in _blocks("toml") if code.startswith("[arm]")]
    assert tomllib.loads(arm) == {"arm": tomllib.loads(EXAMPLE_SPEC.read_text())["arm"]}
    assert (EXAMPLE_SPEC.parent / tomllib.loads(arm)["arm"]["urdf"]).is_file()
