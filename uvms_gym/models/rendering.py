"""Offscreen rendering: one renderer with a camera configuration, for every image the package makes.

One subsystem: RGB images of a MuJoCo simulation from one of the model's named cameras
(``side``, ``overview``, ``wide``; see :mod:`.mujoco_build`). Like Gymnasium's ``MujocoRenderer``,
:class:`Renderer` owns its :class:`mujoco.Renderer` (an OpenGL context) and closes it:
call :meth:`Renderer.close` or use it as a context manager, because an OSMesa context left to the
garbage collector at interpreter exit prints a traceback (or crashes).

The renderer draws the *current* state of the ``MjData`` it is given without touching it: it
copies the state into a private ``MjData`` and recomputes the kinematics there (``mj_step`` leaves
the positions of the previous step in ``data``).

Needs an OpenGL backend: on a headless machine set ``MUJOCO_GL=osmesa`` (or ``egl``) before
importing mujoco.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..errors import UserInputError

__all__ = ["CameraConfig", "Renderer"]


@dataclass(frozen=True)
class CameraConfig:
    """Which fixed camera of the model renders, and the image size in pixels."""

    camera: str = "overview"
    width: int = 640
    height: int = 480


class Renderer:
    """RGB images (height, width, 3) uint8 of a simulation of ``model`` from one camera.

    Raises ``ValueError`` for an unknown camera or a non-positive size before any OpenGL context
    is made. The model's offscreen buffer is enlarged when the image is bigger than it.
    """

    def __init__(self, model: mujoco.MjModel, config: CameraConfig | None = None):
        config = CameraConfig() if config is None else config
        camera, width, height = config.camera, int(config.width), int(config.height)
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise UserInputError(f"camera: unknown camera '{camera}'")
        if width <= 0 or height <= 0:
            raise UserInputError(f"width, height: must be positive, got {width} x {height}")
        self.model = model
        self.config = CameraConfig(camera, width, height)
        vis = model.vis.global_
        vis.offwidth, vis.offheight = max(vis.offwidth, width), max(vis.offheight, height)
        self._data = mujoco.MjData(model)  # the rendered state: the caller's data is never touched
        self._renderer: mujoco.Renderer | None = mujoco.Renderer(model, height=height, width=width)

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """An image of ``data``'s current state (a new array)."""
        if self._renderer is None:
            raise RuntimeError("Renderer.render: the renderer is closed")
        rd = self._data
        rd.qpos[:], rd.qvel[:] = data.qpos, data.qvel
        rd.eq_active[:] = data.eq_active
        rd.mocap_pos[:], rd.mocap_quat[:] = data.mocap_pos, data.mocap_quat
        mujoco.mj_fwdPosition(self.model, rd)  # kinematics of the current state (mj_step leaves them stale)
        self._renderer.update_scene(rd, camera=self.config.camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        """Free the OpenGL context (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
