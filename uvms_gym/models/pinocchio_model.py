"""Numeric UVMS model on Pinocchio: free-flyer vehicle plus the arm's revolute chain (DH or URDF).

Pinocchio's free-flyer velocity is [linear, angular] in the body frame, which is exactly the
library's zeta = [v1, v2, qdot], and ``LOCAL_WORLD_ALIGNED`` frame Jacobians map zeta to
world-frame velocities: the geometric Jacobian of the wrench map comes out directly.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import UserInputError
from ..geometry import rpy_to_quaternion
from ..spec import UVMSSpec
from ..validation import check_vector

__all__ = ["PinocchioModel", "numeric_model"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _se3(R: np.ndarray, p) -> pin.SE3:
    return pin.SE3(np.asarray(R, dtype=float), np.asarray(p, dtype=float))


def _dh_constant(d: float, a: float, alpha: float) -> pin.SE3:
    """The joint-independent part Tz(d) Tx(a) Rx(alpha) of a standard DH transform."""
    return _se3(pin.utils.rotate("x", alpha), [a, 0.0, d])


def _joint_model(axis: np.ndarray):
    """Pinocchio's revolute joint about a constant unit axis (RX/RY/RZ for +e_k)."""
    for k, model in enumerate((pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ)):
        if axis[k] == 1.0 and np.count_nonzero(axis) == 1:
            return model()
    return pin.JointModelRevoluteUnaligned(np.asarray(axis, dtype=float))


def _turn(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by a constant angle about a joint axis (``pin.utils.rotate`` for +-e_k)."""
    k = int(np.argmax(np.abs(axis)))
    if abs(axis[k]) == 1.0 and np.count_nonzero(axis) == 1:
        return pin.utils.rotate("xyz"[k], angle if axis[k] > 0 else -angle)
    return pin.AngleAxis(angle, np.asarray(axis, dtype=float)).matrix()


def _rod_inertia(mass: float, axis: np.ndarray, radius: float) -> np.ndarray:
    """Rotational inertia about the centre of a solid cylinder along ``axis`` (dynamics only)."""
    length = float(np.linalg.norm(axis))
    u = axis / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    i_axial = 0.5 * mass * radius**2
    i_trans = mass * (3 * radius**2 + length**2) / 12.0
    return i_trans * np.eye(3) + (i_axial - i_trans) * np.outer(u, u)


class PinocchioModel:
    """Kinematics and statics of a UVMS from a :class:`UVMSSpec`.

    Attributes:
        model, data: the Pinocchio model (root free-flyer "vehicle", revolute joints
            "joint1".."jointn") and its data.
        tcm: the thruster configuration matrix S_v, shape (6, p).
    """

    def __init__(self, spec: UVMSSpec):
        self.spec = spec
        n, arm, veh = spec.n_joints, spec.arm, spec.vehicle
        m = pin.Model()
        m.name = spec.name
        m.gravity.linear = np.array([0.0, 0.0, spec.fluid.g])  # NED: gravity along +z
        root = m.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "vehicle")
        m.appendBodyToJoint(root, pin.Inertia(veh.mass, veh.cg, veh.inertia_tensor), pin.SE3.Identity())
        self._cg_frames = [m.addFrame(pin.Frame("cg0", root, _se3(np.eye(3), veh.cg), pin.FrameType.OP_FRAME))]
        self._cb_frames = [m.addFrame(pin.Frame("cb0", root, _se3(np.eye(3), veh.cb), pin.FrameType.OP_FRAME))]
        self._masses = [veh.mass]
        self._volumes = [veh.volume]
        cb_points = [(root, veh.cb)]  # (joint, CB in its frame) of each body, for the buoyancy model

        ch = arm.chain
        mount = _se3(pin.rpy.rpyToMatrix(arm.mount_rpy), arm.mount_translation)
        parent, placement = root, mount if ch.dh is not None else mount * _se3(ch.origin0[:3, :3], ch.origin0[:3, 3])
        for i in range(n):
            # Frame {i}: the placement of the next joint, before its angle offset.
            m.addFrame(pin.Frame(f"frame{i}", parent, placement, pin.FrameType.OP_FRAME))
            placement = placement * _se3(_turn(ch.axis[i], ch.offset[i]), np.zeros(3))
            jid = m.addJoint(parent, _joint_model(ch.axis[i]), placement, f"joint{i + 1}")
            m.lowerPositionLimit[m.idx_qs[jid]] = arm.joint_lower[i]
            m.upperPositionLimit[m.idx_qs[jid]] = arm.joint_upper[i]
            after = ch.after[i]
            tip = after[:3, 3].copy()  # origin of frame {i+1} in this link's frame
            cg, cb = ch.com[i], ch.cob[i]
            if ch.inertia is not None:
                inertia = ch.inertia[i]
            else:
                inertia = _rod_inertia(arm.link_mass[i], tip, arm.link_radius[i])
            m.appendBodyToJoint(jid, pin.Inertia(arm.link_mass[i], cg, inertia), pin.SE3.Identity())
            self._cg_frames.append(
                m.addFrame(pin.Frame(f"cg{i + 1}", jid, _se3(np.eye(3), cg), pin.FrameType.OP_FRAME))
            )
            self._cb_frames.append(
                m.addFrame(pin.Frame(f"cb{i + 1}", jid, _se3(np.eye(3), cb), pin.FrameType.OP_FRAME))
            )
            self._masses.append(arm.link_mass[i])
            self._volumes.append(arm.link_volume[i])
            cb_points.append((jid, cb))
            if ch.dh is not None:
                d, _, a, alpha = ch.dh[i]
                placement = _dh_constant(d, a, alpha)
            else:
                placement = _se3(after[:3, :3], after[:3, 3])
            parent = jid
        m.addFrame(pin.Frame(f"frame{n}", parent, placement, pin.FrameType.OP_FRAME))
        ee = placement * _se3(pin.rpy.rpyToMatrix(arm.ee_rpy), arm.ee_translation)
        self.ee_frame = m.addFrame(pin.Frame("ee", parent, ee, pin.FrameType.OP_FRAME))
        if ch.has_base:  # a body fixed to the arm base: part of the vehicle's rigid body
            base_cg, base_cb = mount.act(ch.base_com), mount.act(ch.base_cob)
            R0 = mount.rotation
            m.appendBodyToJoint(
                root, pin.Inertia(ch.base_mass, base_cg, R0 @ ch.base_inertia @ R0.T), pin.SE3.Identity()
            )
            self._cg_frames.append(
                m.addFrame(pin.Frame("cg_base", root, _se3(np.eye(3), base_cg), pin.FrameType.OP_FRAME))
            )
            self._cb_frames.append(
                m.addFrame(pin.Frame("cb_base", root, _se3(np.eye(3), base_cb), pin.FrameType.OP_FRAME))
            )
            self._masses.append(ch.base_mass)
            self._volumes.append(ch.base_volume)
            cb_points.append((root, base_cb))
        self.model = m
        self.data = m.createData()
        self.tcm = spec.thrusters.tcm.copy()
        self._g_vec = np.array([0.0, 0.0, spec.fluid.g])
        self.buoyancy_model = self._make_buoyancy_model(cb_points)
        self.buoyancy_data = self.buoyancy_model.createData()
        self._frame_id_cache: dict[tuple[str, ...], tuple[int, ...]] = {}

    def _make_buoyancy_model(self, cb_points: list[tuple[int, np.ndarray]]) -> pin.Model:
        """The same kinematic tree with point masses rho V_k at the CBs and gravity reversed.

        Its generalized gravity -sum_k J_CBk^T (rho V_k) (-g_I) is the buoyancy term
        +sum_k J_CBk^T (rho V_k g_I) of :meth:`restoring` (equal to rounding), in one recursive
        pass instead of one frame Jacobian per body. Gravity and buoyancy stay two models: one
        with net masses m_k - rho V_k could not hold a neutrally buoyant link's pure moment.
        """
        b = pin.Model(self.model)
        b.gravity.linear = -self._g_vec
        rho = self.spec.fluid.rho
        seen: set[int] = set()
        for (jid, cb), V in zip(cb_points, self._volumes, strict=True):
            point = pin.Inertia(rho * V, np.asarray(cb, dtype=float), np.zeros((3, 3)))
            b.inertias[jid] = b.inertias[jid] + point if jid in seen else point  # the base shares the root
            seen.add(jid)
        return b

    def frame_ids(self, names) -> tuple[int, ...]:
        """Pinocchio ids of named frames, cached per tuple of names (the lookup is by string).

        Raises:
            ValueError: an unknown name (Pinocchio would return an id past the end, which
                ``updateFramePlacement`` does not bounds-check).
        """
        key = tuple(names)
        ids = self._frame_id_cache.get(key)
        if ids is None:
            ids = tuple(self.model.getFrameId(n) for n in key)
            for name, i in zip(key, ids, strict=True):
                if i >= self.model.nframes:
                    raise UserInputError(f"frames: unknown frame {name!r}")
            self._frame_id_cache[key] = ids
        return ids

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def buoyancy_frames(self) -> list[tuple[str, float]]:
        """(CB frame name, displaced volume) of every body: vehicle, links, then the arm base body if any."""
        return [(self.model.frames[f].name, float(V)) for f, V in zip(self._cb_frames, self._volumes, strict=True)]

    def configuration(self, eta, q) -> np.ndarray:
        """Pinocchio configuration [x, y, z, quaternion (x, y, z, w), q] from (eta, q)."""
        eta, q = check_vector(eta, 6, "eta"), check_vector(q, self.spec.n_joints, "q")
        x, y, z, roll, pitch, yaw = eta.tolist()
        return np.array([x, y, z, *rpy_to_quaternion(roll, pitch, yaw), *q.tolist()])

    def _update(self, eta, q) -> np.ndarray:
        qpin = self.configuration(eta, q)
        pin.framesForwardKinematics(self.model, self.data, qpin)
        return qpin

    def fk(self, eta, q) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position (3,) and rotation I_R_E (3, 3) in {I}."""
        self._update(eta, q)
        oMe = self.data.oMf[self.ee_frame]
        return oMe.translation.copy(), oMe.rotation.copy()

    def jacobian(self, eta, q) -> np.ndarray:
        """Geometric Jacobian (6, 6+n): zeta -> [EE linear velocity; EE angular velocity] in {I}."""
        qpin = self.configuration(eta, q)
        return pin.computeFrameJacobian(self.model, self.data, qpin, self.ee_frame, _LWA).copy()

    def point_jacobians(self, eta, q, which: str = "cb") -> list[np.ndarray]:
        """Linear (3, 6+n) Jacobians of every body's CG ("cg") or CB ("cb") point in {I}."""
        qpin = self.configuration(eta, q)
        pin.computeJointJacobians(self.model, self.data, qpin)
        pin.updateFramePlacements(self.model, self.data)
        frames = self._cb_frames if which == "cb" else self._cg_frames
        return [pin.getFrameJacobian(self.model, self.data, f, _LWA)[:3].copy() for f in frames]

    def restoring(self, eta, q) -> np.ndarray:
        """Restoring vector g(eta2, q) (6+n,), the gravity-buoyancy term on the left of eq. 2.25.

        Gravity comes from Pinocchio's own generalized gravity; buoyancy -rho V g_I at each CB
        enters the left-hand side as +J_CB^T (rho V g_I) (thesis eqs. 2.63-2.78).
        """
        qpin = self.configuration(eta, q)
        gravity = pin.computeGeneralizedGravity(self.model, self.data, qpin).copy()
        rho = self.spec.fluid.rho
        jacobians = self.point_jacobians(eta, q, "cb")
        buoyancy = sum(J.T @ (rho * V * self._g_vec) for J, V in zip(jacobians, self._volumes, strict=True))
        return gravity + buoyancy

    def statics(self, eta, q, frames: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
        """EE pose, geometric Jacobian, restoring vector and named frame positions in one pass.

        The same quantities as :meth:`fk`, :meth:`jacobian`, :meth:`restoring` and
        :meth:`frame_positions` (equal to rounding: buoyancy comes from the buoyancy model's
        generalized gravity), from a few Pinocchio sweeps (verification calls this for every solve
        and every tracked step). Of ``data.oMf`` only the EE and the named frames are updated.

        Raises:
            ValueError: a bad ``eta`` or ``q``, or an unknown frame name.
        """
        qpin = self.configuration(eta, q)
        m, d = self.model, self.data
        # The EE Jacobian as jacobian() computes it, with the forward kinematics.
        J = pin.computeFrameJacobian(m, d, qpin, self.ee_frame, _LWA)  # a new array
        # Only the frames asked for: one updateFramePlacement call each is also cheaper than
        # indexing data.oMf.
        oMe = pin.updateFramePlacement(m, d, self.ee_frame)
        ids = self.frame_ids(frames)
        positions = np.array([pin.updateFramePlacement(m, d, i).translation for i in ids]).reshape(len(ids), 3)
        g = pin.computeGeneralizedGravity(m, d, qpin) + pin.computeGeneralizedGravity(
            self.buoyancy_model, self.buoyancy_data, qpin
        )  # a new array (computeGeneralizedGravity returns copies of data.g)
        return {
            "p": oMe.translation.copy(),
            "R": oMe.rotation.copy(),
            "J": J,
            "g": g,
            "frames": positions,
        }

    def potential(self, eta, q) -> float:
        """Hydrostatic potential U = sum_k (-m_k g_I . r_CGk + rho V_k g_I . r_CBk) (thesis eq. 2.70)."""
        self._update(eta, q)
        rho = self.spec.fluid.rho
        u = 0.0
        for fg, fb, m, V in zip(self._cg_frames, self._cb_frames, self._masses, self._volumes, strict=True):
            u -= m * self._g_vec @ self.data.oMf[fg].translation
            u += rho * V * self._g_vec @ self.data.oMf[fb].translation
        return float(u)

    def frame_positions(self, eta, q, names: list[str]) -> np.ndarray:
        """World positions of named frames (e.g. "ee", "cg2"), shape (len(names), 3)."""
        self._update(eta, q)
        return np.array([self.data.oMf[i].translation for i in self.frame_ids(names)])


def numeric_model(spec: UVMSSpec) -> PinocchioModel:
    """The numeric (Pinocchio) model of a spec: ``fk``, ``jacobian``, ``restoring``, ``tcm``."""
    return PinocchioModel(spec)
