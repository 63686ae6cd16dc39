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

__all__ = ["CameraConfig", "Renderer", "follow_vehicle", "captioned", "save_snapshot"]

FOLLOW_DISTANCE_HULLS = 3.0  # a following camera's distance, in hull diagonals (vehicle and arm in view)


@dataclass(frozen=True)
class CameraConfig:
    """Which fixed camera of the model renders, and the image size in pixels.

    ``follow``: a body name; the camera then keeps the named camera's orientation but is moved,
    each frame, to look at that body from ``distance`` m (a camera that follows the vehicle).
    ``distance`` None: the named camera's distance to the origin of {I} (the valve).
    """

    camera: str = "overview"
    width: int = 640
    height: int = 480
    follow: str | None = None
    distance: float | None = None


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
        self._cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        self._body = -1
        if config.follow is not None:
            self._body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, config.follow)
            if self._body < 0:
                raise UserInputError(f"follow: unknown body '{config.follow}'")
        distance = config.distance
        if distance is not None and not (np.isfinite(distance) and distance > 0):
            raise UserInputError(f"distance: must be a positive number, got {distance!r}")
        self.model = model
        self.config = CameraConfig(camera, width, height, config.follow, distance)
        self._lookat: np.ndarray | None = None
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
        if self._body >= 0:  # the named camera's view, moved to look at the followed body
            forward = -rd.cam_xmat[self._cam].reshape(3, 3)[:, 2]  # a camera looks along its -z axis
            d = self.config.distance
            if d is None:
                d = float(np.linalg.norm(rd.cam_xpos[self._cam]))
            self._lookat = rd.xpos[self._body].copy()
            rd.cam_xpos[self._cam] = self._lookat - d * forward
        self._renderer.update_scene(rd, camera=self.config.camera)
        return self._renderer.render().copy()

    def lookat(self) -> np.ndarray | None:
        """The point in {I} the last image looked at when following a body (else None)."""
        return None if self._lookat is None else self._lookat.copy()

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position, viewing direction) in {I} of the camera of the last image (OpenGL's, as drawn)."""
        if self._renderer is None:
            raise RuntimeError("Renderer.camera_pose: the renderer is closed")
        cams = self._renderer.scene.camera
        pos = 0.5 * (np.asarray(cams[0].pos) + np.asarray(cams[1].pos))
        return pos, np.asarray(cams[0].forward, float).copy()

    def close(self) -> None:
        """Free the OpenGL context (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def follow_vehicle(spec, width: int, height: int, camera: str = "overview") -> CameraConfig:
    """A camera with ``camera``'s orientation that follows the vehicle from a distance sized to it
    (``FOLLOW_DISTANCE_HULLS`` hull diagonals): the snapshots of the case studies and the demo."""
    v = spec.vehicle
    distance = FOLLOW_DISTANCE_HULLS * float(np.linalg.norm(np.asarray(v.hull_max) - np.asarray(v.hull_min)))
    return CameraConfig(camera, width, height, follow="vehicle", distance=distance)


def captioned(image: np.ndarray, caption: str):
    """A matplotlib Figure of exactly the image's size showing ``image`` with ``caption`` drawn in its
    top-left corner (white on a dark box); no pyplot, so no backend or window is involved."""
    from matplotlib.figure import Figure

    height, width = image.shape[:2]
    fig = Figure(figsize=(width / 100, height / 100), dpi=100)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.imshow(image, interpolation="nearest")
    ax.set_axis_off()
    ax.text(
        0.012,
        0.985,
        caption,
        transform=ax.transAxes,
        ha="left",
        va="top",
        color="white",
        fontsize=max(8.0, height / 45),
        bbox={"facecolor": "black", "alpha": 0.55, "edgecolor": "none", "pad": 4},
    )
    return fig


def save_snapshot(image: np.ndarray, caption: str, path) -> None:
    """Write ``image`` with its caption (:func:`captioned`) as a PNG of the same size, atomically."""
    from ..fileio import atomic_open

    fig = captioned(image, caption)
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=100)
