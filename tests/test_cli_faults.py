"""Faults of the command line: outputs checked before the work and written
atomically, bad counts refused naming the flag, special files refused as inputs at once."""

import json
import os
import resource
import signal
import subprocess
import sys

import pytest

from uvms_gym.cli import main
from uvms_gym.errors import UserInputError

PROBE_BYTES = 64 * 1024  # what the output probe writes (uvms_gym.cli.PROBE_BYTES)


def _refused(argv, capsys) -> str:
    """argparse's or main's refusal: exit status 2 and the stderr text (never a traceback)."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse refuses with status 2
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    "argv",
    [
        ["benchmark", "--tasks", "t.json", "--json", "b.json"],
        ["dataset", "--n", "1", "--out", "d.jsonl"],
    ],
)
@pytest.mark.parametrize("workers", ["0", "-3"])
def test_workers_below_one_are_refused_naming_the_flag(argv, workers, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    err = _refused([*argv, "--workers", workers], capsys)
    assert f"argument --workers: expected a positive integer, got {workers}" in err
    assert not os.listdir(tmp_path)  # refused before anything was written


def test_benchmark_refuses_multistart_k_0(tmp_path, capsys):
    tasks = tmp_path / "t.json"
    assert main(["tasks", "--n", "1", "--out", str(tasks)]) == 0
    out = tmp_path / "b.json"
    err = _refused(["benchmark", "--tasks", str(tasks), "--json", str(out), "--multistart-k", "0"], capsys)
    assert "argument --multistart-k: expected a positive integer, got 0" in err
    assert not out.exists()
    from uvms_gym.eval.benchmark import run_benchmark
    from uvms_gym.tasks import load_tasks

    with pytest.raises(UserInputError, match="^multistart_k: expected a positive integer, got 0"):
        run_benchmark(load_tasks(tasks), starts=("multistart",), multistart_k=0)
    with pytest.raises(UserInputError, match="^workers: expected a positive integer, got 0"):
        run_benchmark(load_tasks(tasks), workers=0)


@pytest.mark.parametrize("command", ["tasks", "dataset"])
def test_a_negative_seed_is_refused_naming_the_flag(command, tmp_path, capsys):
    err = _refused([command, "--n", "2", "--seed", "-1", "--out", str(tmp_path / "out")], capsys)
    assert "argument --seed: expected a non-negative integer, got -1" in err


def test_benchmark_refuses_a_device_or_fifo_as_its_task_file_at_once(tmp_path, capsys):
    out = tmp_path / "b.json"
    err = _refused(["benchmark", "--tasks", "/dev/null", "--json", str(out)], capsys)
    assert "uvms-gym: error: task file '/dev/null': not a regular file" in err
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    # in a subprocess with a timeout and a memory cap: a regression hangs or fails there, not the run
    for path in ("/dev/zero", str(fifo)):
        proc = _uvms(["benchmark", "--tasks", path, "--json", str(out)], timeout=60)
        assert proc.returncode == 2, proc.stderr[-2000:]
        assert f"uvms-gym: error: task file '{path}': not a regular file" in proc.stderr, proc.stderr[-2000:]
    assert not out.exists()


def _uvms(argv, fsize: int | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """``uvms-gym ARGV`` in a subprocess whose files may not grow past ``fsize`` bytes (a full disk,
    as the process sees it: writes past it fail with EFBIG) and whose address space is capped."""

    def limits():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # (EFBIG, not a kill)
        resource.setrlimit(resource.RLIMIT_AS, (3 * 2**30, 3 * 2**30))
        if fsize is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    try:
        return subprocess.run(
            [sys.executable, "-m", "uvms_gym.cli", *argv],
            capture_output=True,
            text=True,
            timeout=timeout,
            preexec_fn=limits,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"uvms-gym {' '.join(argv)} hangs")


def test_a_disk_too_full_for_the_probe_is_found_before_the_work(tmp_path):
    """The probe writes PROBE_BYTES: a disk that cannot take them refuses the output at once,
    naming the flag and the path, and leaves no file (an empty probe passed, and the work failed
    later with '[Errno 27] File too large' and no path, leaving a truncated file)."""
    out = tmp_path / "t.json"
    proc = _uvms(["tasks", "--n", "200", "--out", str(out)], fsize=PROBE_BYTES // 8)
    assert proc.returncode == 2, proc.stderr
    assert f"uvms-gym: error: --out: cannot write {out}" in proc.stderr, proc.stderr
    assert not out.exists() and os.listdir(tmp_path) == []


def test_tasks_never_leaves_a_truncated_file(tmp_path):
    out = tmp_path / "t.json"
    out.write_text('[{"pose": [0, 0, 0, 0, 0, 0], "w": 0.5}]\n')
    before = out.read_bytes()
    # the probe fits, the 2000 tasks (~500 kB) do not
    proc = _uvms(["tasks", "--n", "2000", "--out", str(out)], fsize=2 * PROBE_BYTES)
    assert proc.returncode == 2, proc.stderr
    assert f"uvms-gym: error: cannot write {out}" in proc.stderr, proc.stderr
    assert out.read_bytes() == before  # the old file, whole
    assert sorted(os.listdir(tmp_path)) == ["t.json"]  # no temporary file left


def test_benchmark_refuses_a_full_disk_before_solving(tmp_path):
    tasks = tmp_path / "t.json"
    assert main(["tasks", "--n", "1", "--out", str(tasks)]) == 0
    out = tmp_path / "b.json"
    proc = _uvms(["benchmark", "--tasks", str(tasks), "--json", str(out), "--quiet"], fsize=PROBE_BYTES // 8)
    assert proc.returncode == 2, proc.stderr
    assert f"uvms-gym: error: --json: cannot write {out}" in proc.stderr
    assert not out.exists()


def test_outputs_are_written_whole(tmp_path, capsys):
    out = tmp_path / "t.json"
    assert main(["tasks", "--n", "3", "--seed", "2", "--out", str(out)]) == 0
    from uvms_gym.tasks import sample_tasks

    assert json.loads(out.read_text()) == [t.to_dict() for t in sample_tasks(3, seed=2)]  # the format kept
    assert out.read_text().endswith("]\n") and sorted(os.listdir(tmp_path)) == ["t.json"]


def test_bad_hyperparameters_curves_and_solvers_are_one_line_naming_the_file_or_flag(tmp_path, capsys):
    """YAML that does not parse, a JSON that is not a curves file, an unknown solver: exit 2, one line."""
    bad_yaml = tmp_path / "h.yml"
    bad_yaml.write_text("a: [\n")
    not_curves = tmp_path / "c.json"
    not_curves.write_text('{"runs": 1}')
    not_json = tmp_path / "j.json"
    not_json.write_text("{")
    tasks = tmp_path / "t.json"
    assert main(["tasks", "--n", "1", "--out", str(tasks)]) == 0
    cases = [
        (["train", "--hyperparams", str(bad_yaml), "--out", str(tmp_path / "p")], "not valid YAML"),
        (["rl-train", "--hyperparams", str(bad_yaml), "--steps", "8", "--out", str(tmp_path / "r")], "not valid YAML"),
        (["rl-merge", str(not_curves), str(not_curves), "--out", str(tmp_path / "m.json")], "runs: missing or not"),
        (["rl-merge", str(not_json), str(not_json), "--out", str(tmp_path / "m.json")], "not valid JSON"),
        (["benchmark", "--tasks", str(tasks), "--solvers", "bogus", "--json", str(tmp_path / "b.json")], "solvers"),
    ]
    for argv, named in cases:
        err = _refused(argv, capsys)
        assert named in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "b.json").exists() and not (tmp_path / "m.json").exists()
