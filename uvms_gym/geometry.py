"""Rigid-body geometry in numpy: rotations, DH and general joint transforms, and the spec's fixed frames.

The CasADi model has its own symbolic versions of these formulas and Pinocchio uses its
own; the three models are cross-checked in the tests, so a slip here cannot hide.
"""

from __future__ import annotations

import math

import numpy as np

from .spec import UVMSSpec

__all__ = [
    "rot_x",
    "rot_y",
    "rot_z",
    "rpy_to_matrix",
    "rpy_to_quaternion",
    "matrix_to_rpy",
    "skew",
    "transform",
    "dh_transform",
    "axis_rotation",
    "joint_transform",
    "mount_transform",
    "ee_transform",
    "link_offset",
    "link_points",
    "so3_exp",
    "so3_log",
    "rotation_angle",
    "integrate",
]


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(rpy) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (thesis eq. 2.2)."""
    r, p, y = rpy
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def rpy_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of :func:`rpy_to_matrix` (Pinocchio's coefficient order), w >= 0
    for |angles| <= pi; float math, as it sits on the verification's per-step path."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_to_matrix` with pitch in [-pi/2, pi/2]."""
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    roll = np.arctan2(R[2, 1], R[2, 2])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def skew(a) -> np.ndarray:
    """S(a) with S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def transform(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def dh_transform(d: float, theta: float, a: float, alpha: float) -> np.ndarray:
    """Standard DH transform {i-1} -> {i} = Rz(theta) Tz(d) Tx(a) Rx(alpha) (thesis eq. 4.3)."""
    return transform(rot_z(theta), [0.0, 0.0, 0.0]) @ transform(rot_x(alpha), [a * 1.0, 0.0, d * 1.0])


def axis_rotation(axis, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit ``axis``: the elementary rotation for +-e_x, +-e_y, +-e_z
    (so that a DH joint's numbers are those of :func:`dh_transform`), Rodrigues' formula otherwise."""
    a = np.asarray(axis, dtype=float)
    k = int(np.argmax(np.abs(a)))
    if abs(a[k]) == 1.0 and np.count_nonzero(a) == 1:
        return (rot_x, rot_y, rot_z)[k](angle if a[k] > 0 else -angle)
    c, s = np.cos(angle), np.sin(angle)
    return c * np.eye(3) + s * skew(a) + (1.0 - c) * np.outer(a, a)


def joint_transform(spec: UVMSSpec, i: int, q_i: float) -> np.ndarray:
    """Frame {i} in frame {i-1} (0-based joint ``i``): the joint's turn, then ``chain.after[i]``.

    For a DH row this is :func:`dh_transform` ``(d, q_i + theta0, a, alpha)``.
    """
    ch = spec.arm.chain
    return transform(axis_rotation(ch.axis[i], q_i + ch.offset[i]), [0.0, 0.0, 0.0]) @ ch.after[i]


def mount_transform(spec: UVMSSpec) -> np.ndarray:
    """V_T_0, the arm base in the vehicle frame (thesis eq. 4.2)."""
    return transform(rpy_to_matrix(spec.arm.mount_rpy), spec.arm.mount_translation)


def ee_transform(spec: UVMSSpec) -> np.ndarray:
    """n_T_E, the end effector in the tip frame {n} (the last DH frame, or the URDF tip link)."""
    return transform(rpy_to_matrix(spec.arm.ee_rpy), spec.arm.ee_translation)


def link_offset(spec: UVMSSpec, i: int) -> np.ndarray:
    """Origin of frame {i+1} in the frame of link i+1 (frame {i} turned by q_{i+1}); [a, 0, d] for DH.

    Link ``i`` (0-based) spans from this link frame's origin to ``link_offset``; a DH link's CG and
    CB given as fractions lie at ``fraction * link_offset`` (thesis eqs. 2.60-2.61).
    """
    return spec.arm.chain.after[i][:3, 3].copy()


def link_points(spec: UVMSSpec, eta, q) -> np.ndarray:
    """World positions of the joint frames {0'}..{n-1} (joint origins) and the tip {n}, shape (n + 1, 3).

    For a DH arm these are the origins of DH frames {0}..{n}.
    """
    ch = spec.arm.chain
    T = transform(rpy_to_matrix(eta[3:6]), eta[:3]) @ mount_transform(spec)
    if ch.dh is None:
        T = T @ ch.origin0
    pts = [T[:3, 3].copy()]
    for i in range(ch.n):
        T = T @ joint_transform(spec, i, q[i])
        pts.append(T[:3, 3].copy())
    return np.array(pts)


def so3_exp(w) -> np.ndarray:
    """Rotation matrix exp(S(w)) (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    th = np.linalg.norm(w)
    K = skew(w)
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K


def so3_log(R: np.ndarray) -> np.ndarray:
    """The rotation vector w with exp(S(w)) = R, exact on the whole range of angles [0, pi].

    The angle is atan2(|vee(R)|, (trace R - 1) / 2), well conditioned everywhere (arccos loses half
    the digits near 0 and pi). Near pi, vee(R) = sin(th) n vanishes, so the axis comes from the
    symmetric part (R + R^T) / 2 - cos(th) I = (1 - cos th) n n^T instead; at exactly pi both
    signs of the axis are valid and the one vee points to (or +) is returned.
    """
    R = np.asarray(R, dtype=float)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2
    s, c = float(np.linalg.norm(v)), (float(np.trace(R)) - 1) / 2
    th = math.atan2(s, c)
    if c > 0:  # th < pi/2: vee carries the axis accurately
        return v if s == 0.0 else v * (th / s)
    M = (R + R.T) / 2 - c * np.eye(3)
    k = int(np.argmax(np.diag(M)))
    n = M[:, k] / math.sqrt(max(M[k, k], 1e-300) * (1 - c))
    n /= np.linalg.norm(n)
    if n @ v < 0:
        n = -n
    return th * n


def rotation_angle(R) -> float:
    """|so3_log(R)| = atan2(|vee(R)|, (trace R - 1) / 2) in scalar float math (no numpy linear algebra on a 3x3)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).tolist()
    w0, w1, w2 = (r21 - r12) / 2, (r02 - r20) / 2, (r10 - r01) / 2
    return math.atan2(math.sqrt(w0 * w0 + w1 * w1 + w2 * w2), (r00 + r11 + r22 - 1) / 2)


def integrate(eta, q, zeta, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Move (eta, q) for time h at constant body velocity zeta = [v1, v2, qdot] (first order in v1)."""
    eta, q, zeta = np.asarray(eta, float), np.asarray(q, float), np.asarray(zeta, float)
    R = rpy_to_matrix(eta[3:6])
    R_new = R @ so3_exp(zeta[3:6] * h)
    eta_new = np.concatenate([eta[:3] + R @ zeta[:3] * h, matrix_to_rpy(R_new)])
    return eta_new, q + zeta[6:] * h
