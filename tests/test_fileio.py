"""Bounded reads and atomic writes (uvms_gym.fileio): what every loader and writer in the package relies on."""

import os
import stat
import sys
import threading

import pytest

from uvms_gym.errors import UserInputError
from uvms_gym.fileio import atomic_open, atomic_write, read_bytes, read_text


def test_an_atomic_write_never_follows_a_planted_symlink(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("root's file")
    out = tmp_path / "out.json"
    for name in (f".{out.name}.{os.getpid()}.tmp", f".{out.name}.tmp", f".{out.name}.0.tmp"):
        (tmp_path / name).symlink_to(victim)  # every predictable temp name points at the victim
    out.symlink_to(victim)  # and so does the destination: replaced as a link, not written through
    atomic_write(out, "rows")
    assert victim.read_text() == "root's file"
    assert not out.is_symlink() and out.read_text() == "rows"


def test_a_failed_write_leaves_the_old_file_and_no_temp_file(tmp_path):
    out = tmp_path / "out.txt"
    out.write_text("old")
    with pytest.raises(RuntimeError), atomic_open(out) as fh:
        fh.write("half of the new")
        raise RuntimeError("disk full")
    assert out.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_the_result_has_the_permissions_open_gives_or_the_ones_asked_for(tmp_path):
    old = os.umask(0o022)
    try:
        assert stat.S_IMODE(atomic_write(tmp_path / "a", b"x").stat().st_mode) == 0o644
        assert stat.S_IMODE(atomic_write(tmp_path / "b", b"x", permissions=0o600).stat().st_mode) == 0o600
        os.umask(0)
        assert stat.S_IMODE(atomic_write(tmp_path / "c", "x", permissions=0o600).stat().st_mode) == 0o600
    finally:
        os.umask(old)


def test_text_and_bytes_round_trip(tmp_path):
    assert read_text(atomic_write(tmp_path / "t", "é\n"), 100) == "é\n"
    assert read_bytes(atomic_write(tmp_path / "b", b"\x00\xff"), 100) == b"\x00\xff"


def test_a_file_over_the_cap_is_refused_naming_it(tmp_path):
    big = tmp_path / "big.toml"
    big.write_bytes(b"x" * 101)
    with pytest.raises(UserInputError, match=r"^spec '.*big.toml': 101 bytes exceeds the 100 bytes limit"):
        read_bytes(big, 100, "spec")
    assert read_bytes(big, 101, "spec") == b"x" * 101


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/dev/zero and mkfifo")
def test_devices_fifos_and_directories_are_refused_unread(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    result = {}

    def read_all():
        for path in ("/dev/zero", str(fifo), str(tmp_path)):
            try:
                read_bytes(path, 1 << 30, "spec")
            except UserInputError as exc:
                result[path] = str(exc)

    t = threading.Thread(target=read_all, daemon=True)
    t.start()
    t.join(5)  # a FIFO opened for reading blocks until a writer comes: a regression hangs here
    assert not t.is_alive(), "reading a FIFO blocked"
    assert set(result) == {"/dev/zero", str(fifo), str(tmp_path)}
    assert all("not a regular file" in m for m in result.values())


def test_a_missing_or_non_utf8_file_is_one_error_naming_it(tmp_path):
    with pytest.raises(UserInputError, match=r"cannot read scene '.*nope': No such file"):
        read_text(tmp_path / "nope", 10, "scene")
    (tmp_path / "bin").write_bytes(b"\xff\xfe")
    with pytest.raises(UserInputError, match=r"scene '.*bin': not UTF-8 text"):
        read_text(tmp_path / "bin", 10, "scene")


def test_a_json_object_or_one_error_naming_the_file(tmp_path):
    from uvms_gym.errors import UserInputError
    from uvms_gym.fileio import read_json_object

    good = atomic_write(tmp_path / "ok.json", '{"a": 1}')
    assert read_json_object(good, 100, "curves JSON") == {"a": 1}
    for text, problem in [("{", "not valid JSON"), ("[1]", "expected a JSON object, got a list"), ("[" * 100_000, "")]:
        bad = atomic_write(tmp_path / "bad.json", text)
        with pytest.raises(UserInputError, match=rf"^curves JSON '.*bad.json': .*{problem}"):
            read_json_object(bad, 1 << 20, "curves JSON")
