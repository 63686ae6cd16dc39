"""Scenes as files: a [scene] TOML table of Scene's fields, validated with errors naming the key,
accepted wherever a scene is (the NLP, the configuration env, the CLI)."""

import dataclasses

import gymnasium as gym
import pytest

import uvms_gym  # noqa: F401
from uvms_gym.cli import main
from uvms_gym.optim import HoverProblem
from uvms_gym.scene import VALVE_PANEL, SceneError, get_scene, load_scene, scene_from_dict


def _write(tmp_path, text, name="scene.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_scene_file_sets_the_fields_it_names_and_keeps_the_others(tmp_path):
    path = _write(tmp_path, '[scene]\nname = "deep"\nseabed_z = 3.5\npanel_clearance = 0.2\n')
    scene = load_scene(path)
    assert (scene.name, scene.seabed_z, scene.panel_clearance) == ("deep", 3.5, 0.2)
    assert scene.panel_x == VALVE_PANEL.panel_x  # unset: the default
    assert get_scene(str(path)) == scene and get_scene(path) == scene
    assert scene_from_dict(scene.to_dict()) == scene  # what cards and datasets record round-trips


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[scene]\npanel_x = 0.1\nwidth = 3\n", "scene.width: unknown key"),
        ('[scene]\nseabed_z = "2"\n', "scene.seabed_z: expected a number"),
        ("[scene]\nseabed_z = true\n", "scene.seabed_z: expected a number"),
        ("[scene]\nseabed_z = nan\n", "scene.seabed_z: expected a finite number"),
        ("[scene]\npanel_clearance = -0.1\n", "scene.panel_clearance: expected a number in \\[0"),
        ("[scene]\nvalve_bar_radius = 0.0\n", "scene.valve_bar_radius: expected a positive number"),
        ("[scene]\nname = 3\n", "scene.name: expected a non-empty string"),
        ("panel_x = 0.1\n", "scene: missing \\[scene\\] table"),
        ("[scene]\n[tasks]\n", "tasks: unknown top-level key"),
        ("[scene\n", "not valid TOML"),
    ],
)
def test_a_bad_scene_file_names_the_key(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(SceneError, match=message):
        load_scene(path)
    assert main(["solve", "--pose", "-0.3", "0", "0", "0", "0", "0", "--scene", str(path)]) == 2


def test_the_problem_and_the_env_use_the_scene_of_the_file(tmp_path, spec):
    # A seabed so shallow that no hull fits above it: the NLP proves the task infeasible and the
    # env's reward carries the seabed violation; the default scene solves the same task.
    pose = [-0.3, 0.0, 0.0, 0.0, 0.0, 0.0]
    shallow = dataclasses.replace(VALVE_PANEL, name="shallow", seabed_z=0.2)
    path = _write(tmp_path, '[scene]\nname = "shallow"\nseabed_z = 0.2\n')
    assert HoverProblem(spec).solve(pose).success
    assert not HoverProblem(spec, scene=str(path)).solve(pose).success
    env = gym.make("uvms_gym/HoverConfig-v1", spec=spec, scene=str(path)).unwrapped
    assert env.scene == shallow
    env.reset(options={"pose": pose, "w": 0.5})
    _, info = env.evaluate([0.0] * env.action_space.shape[0])
    assert info["seabed_violation"] > 0.0
    with pytest.raises(ValueError, match="scene: unknown scene 'nowhere'"):
        gym.make("uvms_gym/HoverConfig-v1", spec=spec, scene="nowhere")


def test_shipped_scenes_resolve_by_name():
    from uvms_gym.scene import get_scene, scene_names

    assert {"valve_panel", "bluerov2_heavy_alpha5"} <= set(scene_names())
    small = get_scene("bluerov2_heavy_alpha5")
    assert small.name == "bluerov2_heavy_alpha5" and small.seabed_z < get_scene("valve_panel").seabed_z
    with pytest.raises(ValueError, match="scene: unknown scene 'nope'"):
        get_scene("nope")


def test_a_path_that_is_not_a_regular_file_is_refused_as_one(tmp_path):
    # a directory (or a FIFO, a device: tests/test_input_limits.py) is a path, not an unknown scene name
    with pytest.raises(SceneError, match=r"^scene file '.*': not a regular file"):
        get_scene(str(tmp_path))
