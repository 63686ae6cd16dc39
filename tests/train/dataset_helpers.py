"""Helpers of the dataset and store tests: tiny ``uvms-gym dataset`` runs, JSON-lines files, one-line errors."""

import json
from pathlib import Path

from uvms_gym.cli import main

BASE = ["--workers", "1", "--quiet"]


def run_dataset(out, n=2, seed=5, k=0, *extra) -> int:
    """``uvms-gym dataset`` on ``n`` tasks of ``seed`` with ``k`` random starts, in this process."""
    return main(
        ["dataset", "--n", str(n), "--seed", str(seed), "--multistart-k", str(k), "--out", str(out), *BASE, *extra]
    )


def read_lines(path) -> list[dict]:
    return [json.loads(line) for line in Path(path).read_text().splitlines()]


def write_lines(path, rows) -> Path:
    Path(path).write_text("".join(json.dumps(r) + "\n" for r in rows))
    return Path(path)


def one_line_error(capsys) -> str:
    """The test's stderr, asserted to be one line without a traceback."""
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err
