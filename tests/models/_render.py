"""Helpers of the rendering tests: is a GL backend really there, and where does the vehicle show up."""

import ctypes.util
import os

import mujoco
import numpy as np

from uvms_gym.geometry import rpy_to_matrix

# Lower hull axis in {V} for the default spec (hull box +-0.5 m, radius 0.15 m: z_off = 0.3 m); it is orange.
LOWER_HULL = np.array([0.0, 0.0, 0.3])


def gl_unavailable_reason() -> str | None:
    """Why MuJoCo cannot render offscreen here (the backend's library or display is missing), else None."""
    backend = os.environ.get("MUJOCO_GL", "glfw").lower()
    if backend == "osmesa" and ctypes.util.find_library("OSMesa") is None:
        return "MUJOCO_GL=osmesa but libOSMesa is not installed (apt-get install libosmesa6)"
    if backend == "egl" and ctypes.util.find_library("EGL") is None:
        return "MUJOCO_GL=egl but libEGL is not installed"
    if backend == "glfw" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "MUJOCO_GL=glfw (the default) needs a display; set MUJOCO_GL=osmesa or egl"
    return None


def pixel_of(model: mujoco.MjModel, camera: str, point, width: int, height: int) -> tuple[int, int]:
    """(column, row) of a world point in the image of a fixed world camera (pinhole, MuJoCo's fovy)."""
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, model.cam_quat[cid])
    p = R.reshape(3, 3).T @ (np.asarray(point, float) - model.cam_pos[cid])  # camera looks along its -z
    f = 0.5 * height / np.tan(0.5 * np.deg2rad(model.cam_fovy[cid]))
    return int(round(0.5 * width + f * p[0] / -p[2])), int(round(0.5 * height - f * p[1] / -p[2]))


def hull_pixel(model: mujoco.MjModel, camera: str, eta, width: int, height: int) -> tuple[int, int]:
    """Where the lower hull of a vehicle at pose ``eta`` is seen."""
    eta = np.asarray(eta, float)
    return pixel_of(model, camera, eta[:3] + rpy_to_matrix(eta[3:6]) @ LOWER_HULL, width, height)


def is_orange(patch: np.ndarray) -> bool:
    """Every pixel of an RGB patch is the lower hull's orange (red well above green, green above blue)."""
    rgb = patch.reshape(-1, 3).astype(float)
    r, g, b = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    return bool(np.all((r > 100) & (r > 1.6 * g) & (g > 1.5 * b)))
