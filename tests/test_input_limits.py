"""Input limits: every spec, scene, distribution, task file and URDF is read
as a regular file of bounded size, and a TOML nested too deep is one line naming the file.

A device (``/dev/zero``) or a FIFO is refused before anything is read: within a second, without
filling memory or blocking. Those cases run in a child process under a memory cap and with an alarm
per case, so that a regression fails here instead of exhausting the machine or hanging the suite.
"""

import json
import os
import subprocess
import sys
import textwrap
from importlib import resources
from pathlib import Path

import pytest

from uvms_gym.fileio import MAX_CONFIG_BYTES
from uvms_gym.scene import SceneError, get_scene, load_scene
from uvms_gym.spec import SpecError, load_spec
from uvms_gym.tasks import DistributionError, get_distribution, load_distribution

DATA = resources.files("uvms_gym") / "data"
URDF_DIR = Path(__file__).parent / "models" / "data"

# The child: every loader on /dev/zero and on a FIFO, each in a forked process of its own with a 5 s
# alarm and memory capped at 3 GB (a regression then fails, one case at a time, instead of hanging).
_CHILD = textwrap.dedent(
    """
    import json, os, resource, signal, sys, time
    from uvms_gym.scene import get_scene, load_scene
    from uvms_gym.spec import load_spec, spec_from_dict
    from uvms_gym.tasks import get_distribution, load_distribution, load_tasks
    import tomllib

    fifo, spec_text = sys.argv[1], open(sys.argv[2]).read()

    def urdf(path):
        data = tomllib.loads(spec_text)
        data["arm"] = {"urdf": path, "base_link": "a", "tip_link": "b", "link_volume": {}}
        return spec_from_dict(data)

    loaders = {
        "load_spec": load_spec, "load_scene": load_scene, "get_scene": get_scene,
        "load_distribution": load_distribution, "get_distribution": get_distribution,
        "load_tasks": load_tasks, "arm.urdf": urdf,
    }

    def alarm(signum, frame):
        raise TimeoutError("blocked for 5 s")

    def run(load, path):
        resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))
        signal.signal(signal.SIGALRM, alarm)
        signal.alarm(5)
        t0 = time.perf_counter()
        try:
            load(path)
            result = {"exc": None, "message": "accepted"}
        except BaseException as exc:
            result = {"exc": type(exc).__name__, "value_error": isinstance(exc, ValueError), "message": str(exc)}
        result["seconds"] = time.perf_counter() - t0
        return result

    out = {}
    for name, load in loaders.items():
        for kind, path in (("dev_zero", "/dev/zero"), ("fifo", fifo)):
            read, write = os.pipe()
            pid = os.fork()
            if pid == 0:
                os.close(read)
                try:
                    os.write(write, json.dumps(run(load, path)).encode())
                finally:
                    os._exit(0)
            os.close(write)
            with os.fdopen(read) as fh:
                text = fh.read()
            _, status = os.waitpid(pid, 0)
            out[f"{name}/{kind}"] = json.loads(text) if text else {"exc": f"died ({status})", "message": ""}
    print(json.dumps(out))
    """
)
LOADERS = ("load_spec", "load_scene", "get_scene", "load_distribution", "get_distribution", "load_tasks", "arm.urdf")


@pytest.fixture(scope="module")
def special_files(tmp_path_factory) -> dict:
    """What each loader did with /dev/zero and with a FIFO (one child process for all of them)."""
    tmp = tmp_path_factory.mktemp("special")
    fifo = tmp / "input.toml"
    os.mkfifo(fifo)
    spec = DATA / "girona500_arm5e.toml"
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(fifo), str(spec)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).parent.parent,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.splitlines()[-1])


@pytest.mark.skipif(not hasattr(os, "mkfifo") or not os.path.exists("/dev/zero"), reason="needs POSIX")
@pytest.mark.parametrize("kind", ["dev_zero", "fifo"])
@pytest.mark.parametrize("loader", LOADERS)
def test_a_device_or_a_fifo_is_refused_within_a_second(special_files, loader, kind):
    result = special_files[f"{loader}/{kind}"]
    assert result["exc"] is not None and result["value_error"], result
    assert "not a regular file" in result["message"] and "\n" not in result["message"], result
    assert result["seconds"] < 1.0, result


def _spec_text() -> str:
    return (DATA / "girona500_arm5e.toml").read_text()


def _padded(text: str, comment: str = "#") -> str:
    """``text`` with a comment that takes it past the config cap (5 MB): still valid, but too big."""
    return text + "\n" + comment + " " + "x" * (5 * 2**20) + "\n"


def test_a_5_mb_spec_is_refused_naming_the_file(tmp_path):
    path = tmp_path / "big.toml"
    path.write_text(_padded(_spec_text()))
    assert path.stat().st_size > MAX_CONFIG_BYTES
    with pytest.raises(SpecError, match=r"^spec file '.*big.toml': 5(\.[0-9]+)? MB exceeds the 4 MB limit$"):
        load_spec(path)
    (tmp_path / "ok.toml").write_text(_spec_text())  # the same spec within the cap loads
    assert load_spec(tmp_path / "ok.toml").name == "girona500_arm5e"


@pytest.mark.parametrize(
    "load, error, text",
    [
        (load_scene, SceneError, "[scene]\nseabed_z = 3.0\n"),
        (load_distribution, DistributionError, (DATA / "distributions" / "bluerov2_heavy_alpha5.toml").read_text()),
    ],
)
def test_a_5_mb_scene_or_distribution_is_refused(tmp_path, load, error, text):
    path = tmp_path / "big.toml"
    path.write_text(_padded(text))
    with pytest.raises(error, match="exceeds the 4 MB limit"):
        load(path)
    path.write_text(text)
    load(path)


def test_a_5_mb_urdf_is_refused_naming_arm_urdf(tmp_path):
    import tomllib

    from uvms_gym.spec import spec_from_dict

    urdf = (URDF_DIR / "toy5_arm.urdf").read_text()
    (tmp_path / "big.urdf").write_text(urdf.replace("</robot>", "<!-- " + "x" * (5 * 2**20) + " --></robot>"))
    data = tomllib.loads(_spec_text())
    data["arm"] = {"urdf": "big.urdf", "base_link": "base_link", "tip_link": "tool", "link_volume": {}}
    with pytest.raises(SpecError, match=r"^arm.urdf: URDF file '.*big.urdf': 5(\.[0-9]+)? MB exceeds the 4 MB limit$"):
        spec_from_dict(data, base_dir=tmp_path)


DEEP = 500
DEEP_TOML = {
    "array": "a = " + "[" * DEEP + "]" * DEEP + "\n",
    "inline_table": "a = " + "{b = " * DEEP + "1" + "}" * DEEP + "\n",
    "dotted_keys": "a" + ".a" * DEEP + " = 1\n",
}


@pytest.mark.parametrize("shape", sorted(DEEP_TOML))
@pytest.mark.parametrize(
    "load, error, header",
    [
        (load_spec, SpecError, ""),
        (get_scene, SceneError, "[scene]\n"),
        (get_distribution, DistributionError, "[tasks]\n"),
    ],
    ids=["spec", "scene", "distribution"],
)
def test_a_toml_nested_500_deep_is_one_line_naming_the_file(tmp_path, load, error, header, shape):
    path = tmp_path / "deep.toml"
    path.write_text(header + DEEP_TOML[shape])
    with pytest.raises(error) as info:
        load(str(path))
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "\n" not in message and "nested" in message, message


def test_a_deep_key_inside_a_spec_section_is_refused(tmp_path):
    # dotted keys nest tables without recursion in the parser, but a repr() of them would recurse
    path = tmp_path / "deep.toml"
    path.write_text(_spec_text().replace('name = "girona500_arm5e"', "name" + ".x" * 3000 + " = 1"))
    with pytest.raises(SpecError, match=r"nested more than 32 deep"):
        load_spec(path)


def test_an_integer_of_5000_digits_names_the_file(tmp_path):
    path = tmp_path / "big_int.toml"
    path.write_text("[scene]\nseabed_z = " + "9" * 5000 + "\n")
    with pytest.raises(SceneError, match=r"big_int.toml: not valid TOML: Exceeds the limit"):
        load_scene(path)


def test_the_shipped_files_load_through_the_caps():
    assert load_spec("bluerov2_heavy_alpha5").name == "bluerov2_heavy_alpha5"
    assert get_scene("bluerov2_heavy_alpha5").name and get_distribution("bluerov2_heavy_alpha5").name
