"""Certified orientation reach: the EE tilts the UVMS can take at all, as an infeasibility proof.

The EE's world-frame z-row R_E[2, :] does not depend on the vehicle's position or yaw, only on
its roll, pitch and the joints: R_E = Rz(yaw) Ry(pitch) Rx(roll) R_mount R_0 prod_i Rot(axis_i,
theta_i + q_i) R_after_i R_ee (for DH rows: Rz(theta_i + q_i) Rx(alpha_i)). A desired pose whose R_d[2, j] lies outside the range of R_E[2, j] over the
joint and attitude limits cannot be reached by any configuration (the pose rows of the NLP are
equalities), so the problem is infeasible; e.g. the ARM 5E cannot pitch the EE beyond 0.473 rad
on a level vehicle.

Each entry of a product of rotations changes by at most |dq| per joint angle (|d/dq e_z^T R e_j|
= |a . (w x b)| <= 1 for unit vectors a, w, b), so a branch-and-bound over the limit box with
that Lipschitz bound gives rigorous outer bounds of each range. Joints that structurally cannot
change an entry (a vertical first joint on a level vehicle, a last joint about the column's own
axis) get bound 0, which keeps the search low-dimensional.
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry import rpy_to_matrix
from ..scene import Scene
from ..spec import UVMSSpec

__all__ = [
    "tilt_range",
    "cached_tilt_range",
    "tilt_violation",
    "arm_reach",
    "hull_reach_bound",
    "unreachable_reason",
    "ReachCheck",
]


def _rot(axis: str, a: np.ndarray) -> np.ndarray:
    """Batched elementary rotations (N, 3, 3): :func:`~uvms_gym.geometry.rot_x` etc. for N angles at once."""
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((a.size, 3, 3))
    i, j, k = {"x": (0, 1, 2), "y": (1, 2, 0), "z": (2, 0, 1)}[axis]
    R[:, i, i] = 1.0
    R[:, j, j], R[:, j, k], R[:, k, j], R[:, k, k] = c, -s, s, c
    return R


def _z_rows(spec: UVMSSpec, v: np.ndarray) -> np.ndarray:
    """e_z^T R_E at variables v = [roll, pitch, q_1..q_n] (N, 2 + n), shape (N, 3)."""
    row = np.tile([0.0, 0.0, 1.0], (v.shape[0], 1))
    mats = [_rot("y", v[:, 1]), _rot("x", v[:, 0])]
    for M in mats:
        row = np.einsum("ni,nij->nj", row, M)
    ch = spec.arm.chain
    row = row @ rpy_to_matrix(spec.arm.mount_rpy)
    if ch.dh is None:
        row = row @ ch.origin0[:3, :3]
    for i in range(ch.n):
        row = np.einsum("ni,nij->nj", row, _axis_rot(ch.axis[i], ch.offset[i] + v[:, 2 + i]))
        row = row @ ch.after[i][:3, :3]
    return row @ rpy_to_matrix(spec.arm.ee_rpy)


def _axis_rot(axis: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Batched rotations (N, 3, 3) about a constant unit axis (elementary ones for +-e_k)."""
    k = int(np.argmax(np.abs(axis)))
    if abs(axis[k]) == 1.0 and np.count_nonzero(axis) == 1:
        return _rot("xyz"[k], a if axis[k] > 0 else -a)
    c, s = np.cos(a)[:, None, None], np.sin(a)[:, None, None]
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return c * np.eye(3) + s * K + (1.0 - c) * np.outer(axis, axis)


def _lipschitz(spec: UVMSSpec, level: bool) -> np.ndarray:
    """(2 + n, 3) bounds on |d R_E[2, j] / d v_k|: 1, or 0 where the chain's structure rules a change out."""
    n = spec.n_joints
    L = np.ones((2 + n, 3))
    z = np.array([0.0, 0.0, 1.0])
    if level:
        L[:2] = 0.0
        # A first joint about the vertical leaves every z-component alone (level vehicle only).
        ch = spec.arm.chain
        first = rpy_to_matrix(spec.arm.mount_rpy) @ ch.origin0[:3, :3] @ ch.axis[0]
        if np.linalg.norm(np.cross(first, z)) < 1e-12:
            L[2] = 0.0
    # The last joint turns the EE about its own axis: a column along that axis does not move.
    ch = spec.arm.chain
    cols = ch.after[-1][:3, :3] @ rpy_to_matrix(spec.arm.ee_rpy)
    for j in range(3):
        if np.linalg.norm(np.cross(cols[:, j], ch.axis[-1])) < 1e-12:
            L[1 + n, j] = 0.0
    return L


def _minimum(spec, lo, hi, L, j, sign, tol, max_boxes) -> float:
    """A rigorous lower bound of min over the box of sign * R_E[2, j] (within ``tol`` if the search ends)."""
    centre, half = 0.5 * (lo + hi)[None, :], 0.5 * (hi - lo)[None, :]
    best = np.inf
    for _ in range(200):
        f = sign * _z_rows(spec, centre)[:, j]
        best = min(best, float(f.min()))
        if best <= -1.0 + tol:  # rotation entries never go below -1: nothing left to prove
            return -1.0
        lower = f - half @ L[:, j]
        keep = lower <= best  # boxes that may still hold the minimum
        centre, half, lower = centre[keep], half[keep], lower[keep]
        floor = float(lower.min())
        if best - floor <= tol or centre.shape[0] * 2 > max_boxes:
            return floor
        # Split every remaining box along its widest Lipschitz-weighted side.
        k = np.argmax(half * L[:, j], axis=1)
        step = np.zeros_like(half)
        step[np.arange(k.size), k] = 0.5 * half[np.arange(k.size), k]
        half = half - step
        centre = np.vstack([centre - step, centre + step])
        half = np.vstack([half, half])
    return floor


def tilt_range(spec: UVMSSpec, roll_limits, pitch_limits, tol: float = 1e-5, max_boxes: int = 100_000) -> np.ndarray:
    """(3, 2) outer bounds [min, max] of R_E[2, j] over the joint limits and vehicle roll/pitch limits."""
    lo = np.concatenate([[roll_limits[0], pitch_limits[0]], spec.arm.joint_lower]).astype(float)
    hi = np.concatenate([[roll_limits[1], pitch_limits[1]], spec.arm.joint_upper]).astype(float)
    level = roll_limits[0] == roll_limits[1] == pitch_limits[0] == pitch_limits[1] == 0.0
    L = _lipschitz(spec, level)
    out = np.zeros((3, 2))
    for j in range(3):
        out[j, 0] = _minimum(spec, lo, hi, L, j, 1.0, tol, max_boxes)
        out[j, 1] = -_minimum(spec, lo, hi, L, j, -1.0, tol, max_boxes)
    return np.clip(out, -1.0, 1.0)


def tilt_violation(R_d: np.ndarray, bounds: np.ndarray) -> tuple[int, float] | None:
    """(column, value) of the first entry of R_d[2, :] outside ``bounds`` (by more than 1e-9), else None."""
    for j in range(3):
        v = float(R_d[2, j])
        if v < bounds[j, 0] - 1e-9 or v > bounds[j, 1] + 1e-9:
            return j, v
    return None


_CACHE: dict[tuple, np.ndarray] = {}


def cached_tilt_range(spec: UVMSSpec, roll_limits, pitch_limits) -> np.ndarray:
    """:func:`tilt_range`, computed once per arm geometry and attitude limits in a process."""
    arm = spec.arm
    ch = arm.chain
    geometry = [np.ravel(ch.origin0[:3, :3]), np.ravel(ch.axis), ch.offset, np.ravel(ch.after[:, :3, :3])]
    key = tuple(
        np.concatenate(
            [*geometry, arm.mount_rpy, arm.ee_rpy, arm.joint_lower, arm.joint_upper, roll_limits, pitch_limits]
        ).tolist()
    )
    if key not in _CACHE:
        _CACHE[key] = tilt_range(spec, roll_limits, pitch_limits)
    return _CACHE[key].copy()


def arm_reach(spec: UVMSSpec) -> float:
    """Upper bound of the EE's distance from the vehicle origin (mount, links, EE offset)."""
    arm = spec.arm
    ch = arm.chain
    # |t| of each link's offset; for a DH row t = [a, 0, d] and this is hypot(a, d) exactly.
    links = sum(np.hypot(np.hypot(t[0], t[1]), t[2]) for t in ch.after[:, :3, 3])
    if ch.dh is None:
        links += float(np.linalg.norm(ch.origin0[:3, 3]))
    return float(np.linalg.norm(arm.mount_translation) + links + np.linalg.norm(arm.ee_translation))


def hull_reach_bound(spec: UVMSSpec, fix_roll_pitch: bool) -> float:
    """Upper bound of a hull point's depth below the vehicle origin (for the linear seabed row).

    Upright, it is the hull's lowest face; with free roll/pitch, the farthest corner.
    """
    if fix_roll_pitch:
        return float(spec.vehicle.hull_max[2])
    return float(np.max(np.linalg.norm(spec.vehicle.hull_corners, axis=1)))


def unreachable_reason(spec: UVMSSpec, scene: Scene | None, fix_roll_pitch: bool, pose) -> str:
    """Cheap proofs that no configuration reaches ``pose`` ("" if none applies): an EE behind the
    panel plane, too deep for the seabed clearance, or an EE tilt outside the certified range."""
    if scene is not None:
        if pose[0] > scene.panel_x:
            return f"EE x = {pose[0]:g} m is behind the panel plane x = {scene.panel_x:g} m"
        z_max = scene.seabed_z - scene.seabed_clearance - hull_reach_bound(spec, fix_roll_pitch)
        if pose[2] > z_max + arm_reach(spec):
            return f"EE depth z = {pose[2]:g} m is out of reach above the seabed clearance"
    veh = spec.vehicle
    limits = ((0.0, 0.0), (0.0, 0.0)) if fix_roll_pitch else (veh.roll_limits, veh.pitch_limits)
    tilt = cached_tilt_range(spec, *limits)
    bad = tilt_violation(rpy_to_matrix(pose[3:6]), tilt)
    if bad is not None:
        j, v = bad
        lo, hi = tilt[j]
        return (
            f"EE orientation out of reach: R_d[2, {j}] = {v:.6g} is outside [{lo:.6g}, {hi:.6g}], "
            "its range over the joint limits and vehicle attitude"
        )
    return ""


def _z_row(roll, pitch) -> tuple:
    """``rpy_to_matrix([roll, pitch, yaw])[2, :]`` (equal for any yaw, up to the sign of a zero).

    Row 2 of Rz Ry Rx is [-sin p, cos p sin r, cos p cos r]: every other term of its matrix products
    is an exact zero, so each entry is the one product (or sine) the matrix holds.
    """
    cp = np.cos(pitch)
    return -np.sin(pitch), cp * np.sin(roll), cp * np.cos(roll)


class ReachCheck:
    """:func:`unreachable_reason` of one problem (spec, scene, attitude freedom) with its numbers
    computed once: the panel plane, the deepest EE the seabed clearance allows and the certified
    tilt range. :meth:`reason` tests a pose against them and words the proof only when one applies,
    so the test every solve runs first costs a few float comparisons."""

    def __init__(self, spec: UVMSSpec, scene: Scene | None, fix_roll_pitch: bool):
        self.spec, self.scene, self.fix_roll_pitch = spec, scene, bool(fix_roll_pitch)
        self.panel_x = self.depth = math.inf
        if scene is not None:
            self.panel_x = scene.panel_x
            z_max = scene.seabed_z - scene.seabed_clearance - hull_reach_bound(spec, self.fix_roll_pitch)
            self.depth = z_max + arm_reach(spec)  # (as unreachable_reason sums them)
        veh = spec.vehicle
        limits = ((0.0, 0.0), (0.0, 0.0)) if self.fix_roll_pitch else (veh.roll_limits, veh.pitch_limits)
        tilt = cached_tilt_range(spec, *limits)
        # tilt_violation's [lo, hi] per column of R_d[2, :]
        self.bounds = [(tilt[j, 0] - 1e-9, tilt[j, 1] + 1e-9) for j in range(3)]

    def reason(self, pose) -> str:
        """Why ``pose`` is provably infeasible ("" if no cheap proof applies): :func:`unreachable_reason`."""
        if pose[0] > self.panel_x or pose[2] > self.depth:
            return unreachable_reason(self.spec, self.scene, self.fix_roll_pitch, pose)
        for v, (lo, hi) in zip(_z_row(pose[3], pose[4]), self.bounds, strict=True):
            if v < lo or v > hi:  # (tilt_violation's test)
                return unreachable_reason(self.spec, self.scene, self.fix_roll_pitch, pose)
        return ""
