"""The one offscreen renderer (uvms_gym.models.rendering): camera config, current state, ownership of the context."""

import numpy as np
import pytest

from uvms_gym.models.mujoco_model import MujocoModel
from uvms_gym.models.rendering import CameraConfig, Renderer
from uvms_gym.spec import load_spec

from ._render import hull_pixel, is_orange

SPEC = load_spec()
N = SPEC.n_joints
HERE = np.array([-1.3, 0.0, -0.74, 0.0, 0.0, 0.0])
THERE = np.array([-2.3, -0.8, -0.5, 0.0, 0.0, 0.7])


@pytest.fixture(scope="module")
def sim() -> MujocoModel:
    return MujocoModel(SPEC)


@pytest.mark.parametrize(
    "config, match",
    [
        (CameraConfig("nope"), "camera"),
        (CameraConfig("side", 0, 120), "width, height"),
        (CameraConfig("side", 160, -1), "width, height"),
    ],
)
def test_bad_config_raises_before_any_gl_context(sim, config, match):
    with pytest.raises(ValueError, match=match):
        Renderer(sim.model, config)


def test_renders_the_current_qpos_not_the_stale_kinematics(sim, gl):
    # mj_step leaves data's positions one step behind qpos; the renderer must draw qpos.
    width, height = 320, 240
    sim.set_state(HERE, np.zeros(N))
    xpos = sim.data.xpos.copy()
    sim.data.qpos[:3] = THERE[:3]  # the vehicle moved; data.xpos still says HERE
    with Renderer(sim.model, CameraConfig("overview", width, height)) as r:
        img = r.render(sim.data)
    assert np.array_equal(sim.data.xpos, xpos) and np.array_equal(sim.data.qpos[:3], THERE[:3])  # data untouched
    u, v = hull_pixel(sim.model, "overview", [*THERE[:3], 0.0, 0.0, 0.0], width, height)
    assert is_orange(img[v - 2 : v + 3, u - 2 : u + 3])
    u, v = hull_pixel(sim.model, "overview", HERE, width, height)
    assert not is_orange(img[v - 2 : v + 3, u - 2 : u + 3])


def test_one_renderer_for_every_frame_and_for_model_render(sim, gl):
    # A kept renderer gives the same pixels as a fresh one (MujocoModel.render) for each state.
    config = CameraConfig("side", 160, 120)
    with Renderer(sim.model, config) as r:
        for eta in (HERE, THERE, HERE):
            sim.set_state(eta, np.zeros(N))
            img = r.render(sim.data)
            assert img.std() > 5.0 and np.array_equal(img, sim.render(config.width, config.height, config.camera))


def test_image_larger_than_the_offscreen_buffer(gl):
    sim = MujocoModel(SPEC, scene=None)
    vis = sim.model.vis.global_
    width, height = vis.offwidth + 80, vis.offheight + 20
    with Renderer(sim.model, CameraConfig("wide", width, height)) as r:
        assert r.render(sim.data).shape == (height, width, 3)
    assert (vis.offwidth, vis.offheight) == (width, height)


def test_close_is_idempotent_and_final(sim, gl):
    r = Renderer(sim.model, CameraConfig("side", 64, 48))
    assert r.render(sim.data).shape == (48, 64, 3)
    r.close()
    r.close()
    with pytest.raises(RuntimeError, match="closed"):
        r.render(sim.data)


def test_a_following_camera_looks_at_the_vehicle_wherever_it_is(sim, gl):
    vehicle = sim.model.body("vehicle").id
    for eta in (HERE, THERE):
        sim.set_state(eta, np.zeros(N))
        with Renderer(sim.model, CameraConfig("overview", 160, 120, follow="vehicle", distance=4.0)) as r:
            image = r.render(sim.data)
            pos, forward = r.camera_pose()
            np.testing.assert_allclose(r.lookat(), sim.data.xpos[vehicle], atol=1e-12)
        aim = sim.data.xpos[vehicle] - pos
        assert abs(np.linalg.norm(aim) - 4.0) < 1e-3  # from the distance asked
        np.testing.assert_allclose(aim / np.linalg.norm(aim), forward / np.linalg.norm(forward), atol=1e-4)
        assert image.std() > 5  # not a blank frame
    with Renderer(sim.model, CameraConfig("overview", 160, 120)) as fixed:  # a named camera stays where it is
        fixed.render(sim.data)
        assert fixed.lookat() is None
        np.testing.assert_allclose(
            fixed.camera_pose()[0], sim.model.cam_pos[sim.model.camera("overview").id], atol=1e-4
        )


def test_an_unknown_followed_body_or_a_bad_distance_is_refused(sim):
    with pytest.raises(ValueError, match="follow"):
        Renderer(sim.model, CameraConfig("overview", follow="nope"))
    with pytest.raises(ValueError, match="distance"):
        Renderer(sim.model, CameraConfig("overview", follow="vehicle", distance=-1.0))


def test_a_snapshot_carries_its_caption_at_the_image_size(tmp_path):
    from PIL import Image

    from uvms_gym.models.rendering import captioned, save_snapshot

    image = np.full((90, 160, 3), 30, np.uint8)
    fig = captioned(image, "step 20/99, t = 0.42 s")
    assert [t.get_text() for t in fig.axes[0].texts] == ["step 20/99, t = 0.42 s"]
    save_snapshot(image, "step 20/99, t = 0.42 s", tmp_path / "s.png")
    drawn = np.asarray(Image.open(tmp_path / "s.png").convert("RGB"))
    assert drawn.shape == image.shape and (drawn != 30).any()  # same size, the caption drawn on it
