"""End-effector paths for the reach-to-grasp phase.

The thesis's image-based controller (sec. 4.2) is not available; a smooth SE(3) path stands in:
linear position, slerp orientation and quintic time scaling, so the EE starts and stops at rest.
"""

from __future__ import annotations

import numpy as np

from ..errors import UserInputError
from ..geometry import matrix_to_rpy, rpy_to_matrix, so3_exp, so3_log

__all__ = ["ee_path", "validate_poses", "quintic"]

_TWO_PI = 2.0 * np.pi


def quintic(t: np.ndarray) -> np.ndarray:
    """Time scaling s(t) = 10 t^3 - 15 t^4 + 6 t^5: zero velocity and acceleration at both ends."""
    t = np.asarray(t, dtype=float)
    return t**3 * (10.0 + t * (-15.0 + 6.0 * t))


def validate_poses(poses) -> np.ndarray:
    """A user pose sequence as a float array (k, 6) of [x, y, z, roll, pitch, yaw], k >= 1.

    Raises:
        ValueError: wrong shape, non-numeric or non-finite entries.
    """
    try:
        arr = np.array(poses, dtype=float)
    except (TypeError, ValueError):
        raise UserInputError("poses: expected a numeric array of shape (k, 6)") from None
    if arr.ndim == 1 and arr.shape[0] == 6:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 6 or arr.shape[0] < 1:
        raise UserInputError(f"poses: expected shape (k, 6) with k >= 1, got {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise UserInputError(f"poses: pose {row} has a non-finite value: {arr[row].tolist()}")
    return arr


def _check_pose(pose, name: str) -> np.ndarray:
    arr = np.array(pose, dtype=float).ravel() if np.ndim(pose) else np.array([pose], dtype=float)
    if arr.shape != (6,) or not np.all(np.isfinite(arr)):
        raise UserInputError(f"{name}: expected 6 finite numbers [x, y, z, roll, pitch, yaw], got {pose!r}")
    return arr


def _nearest_equivalent(rpy: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Of the ZYX Euler triples of one rotation, the one closest to ``ref`` (no 2 pi jumps).

    Every rotation has two triples modulo 2 pi away from gimbal lock: (r, p, y) and
    (r + pi, pi - p, y + pi); each component is then shifted by 2 pi k to lie within pi of ``ref``.
    """
    best, best_d = rpy, np.inf
    for cand in (rpy, np.array([rpy[0] + np.pi, np.pi - rpy[1], rpy[2] + np.pi])):
        cand = ref + (cand - ref + np.pi) % _TWO_PI - np.pi
        d = float(np.sum((cand - ref) ** 2))
        if d < best_d:
            best, best_d = cand, d
    return best


def ee_path(start_pose, goal_pose, n: int = 100) -> np.ndarray:
    """A smooth EE path of ``n`` poses from ``start_pose`` to ``goal_pose`` (both included).

    Position is interpolated linearly and orientation by slerp, R(s) = R_0 exp(s log(R_0^T R_1)),
    both along the quintic s(t); the Euler angles are unwrapped so that they change continuously.

    The first row equals ``start_pose`` exactly. The last row equals ``goal_pose`` exactly unless
    the shortest rotation from start to goal crosses an Euler-angle wrap (e.g. yaw from 3 to -3):
    then it is the continuous triple of the same rotation (it differs from ``goal_pose`` by
    multiples of 2 pi, or is the goal's equivalent twin), so that the sequence has no jumps.

    Args:
        start_pose, goal_pose: [x, y, z, roll, pitch, yaw] in {I} (ZYX Euler, thesis eq. 2.2).
        n: number of poses, >= 2.
    """
    p0, p1 = _check_pose(start_pose, "start_pose"), _check_pose(goal_pose, "goal_pose")
    if isinstance(n, bool) or int(n) != n or n < 2:
        raise UserInputError(f"n: expected an integer >= 2, got {n!r}")
    n = int(n)
    s = quintic(np.linspace(0.0, 1.0, n))
    R0, R1 = rpy_to_matrix(p0[3:]), rpy_to_matrix(p1[3:])
    w = so3_log(R0.T @ R1)  # shortest rotation (angle < pi)
    out = np.empty((n, 6))
    out[:, :3] = p0[:3] + s[:, None] * (p1[:3] - p0[:3])
    out[0, 3:] = p0[3:]
    for k in range(1, n):
        rpy = matrix_to_rpy(R0 @ so3_exp(s[k] * w))
        out[k, 3:] = _nearest_equivalent(rpy, out[k - 1, 3:])
    if np.allclose(out[-1, 3:], p1[3:], atol=1e-8):
        out[-1, 3:] = p1[3:]
    out[-1, :3] = p1[:3]
    return out
