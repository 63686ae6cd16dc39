"""Numeric UVMS model on Pinocchio: free-flyer vehicle plus the DH arm.

Pinocchio's free-flyer velocity is [linear, angular] in the body frame, which is exactly the
library's zeta = [v1, v2, qdot], and ``LOCAL_WORLD_ALIGNED`` frame Jacobians map zeta to
world-frame velocities: the geometric Jacobian of the wrench map comes out directly.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..spec import UVMSSpec
from ._checks import check_configuration

__all__ = ["PinocchioModel", "numeric_model"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _se3(R: np.ndarray, p) -> pin.SE3:
    return pin.SE3(np.asarray(R, dtype=float), np.asarray(p, dtype=float))


def _dh_constant(d: float, a: float, alpha: float) -> pin.SE3:
    """The joint-independent part Tz(d) Tx(a) Rx(alpha) of a standard DH transform."""
    return _se3(pin.utils.rotate("x", alpha), [a, 0.0, d])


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
        m.appendBodyToJoint(root, pin.Inertia(veh.mass, veh.cg, np.diag(veh.inertia)), pin.SE3.Identity())
        self._cg_frames = [m.addFrame(pin.Frame("cg0", root, _se3(np.eye(3), veh.cg), pin.FrameType.OP_FRAME))]
        self._cb_frames = [m.addFrame(pin.Frame("cb0", root, _se3(np.eye(3), veh.cb), pin.FrameType.OP_FRAME))]
        self._masses = [veh.mass]
        self._volumes = [veh.volume]

        mount = _se3(pin.rpy.rpyToMatrix(arm.mount_rpy), arm.mount_translation)
        parent, placement = root, mount
        for i in range(n):
            # DH frame {i}: the placement of the next joint, before its theta offset.
            m.addFrame(pin.Frame(f"frame{i}", parent, placement, pin.FrameType.OP_FRAME))
            d, theta0, a, alpha = arm.dh[i]
            placement = placement * _se3(pin.utils.rotate("z", theta0), np.zeros(3))
            jid = m.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
            m.lowerPositionLimit[m.idx_qs[jid]] = arm.joint_lower[i]
            m.upperPositionLimit[m.idx_qs[jid]] = arm.joint_upper[i]
            tip = np.array([a, 0.0, d])  # origin of DH frame {i+1} in this link's frame
            cg, cb = arm.cg_fraction[i] * tip, arm.cb_fraction[i] * tip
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
            parent, placement = jid, _dh_constant(d, a, alpha)
        m.addFrame(pin.Frame(f"frame{n}", parent, placement, pin.FrameType.OP_FRAME))
        ee = placement * _se3(pin.rpy.rpyToMatrix(arm.ee_rpy), arm.ee_translation)
        self._ee = m.addFrame(pin.Frame("ee", parent, ee, pin.FrameType.OP_FRAME))
        self.model = m
        self.data = m.createData()
        self.tcm = spec.thrusters.tcm.copy()
        self._g_vec = np.array([0.0, 0.0, spec.fluid.g])

    @property
    def nv(self) -> int:
        return self.model.nv

    def configuration(self, eta, q) -> np.ndarray:
        """Pinocchio configuration [x, y, z, quaternion (x, y, z, w), q] from (eta, q)."""
        eta, q = check_configuration(eta, q, self.spec.n_joints)
        quat = pin.Quaternion(pin.rpy.rpyToMatrix(eta[3:6])).coeffs()
        return np.concatenate([eta[:3], quat, q])

    def _update(self, eta, q) -> np.ndarray:
        qpin = self.configuration(eta, q)
        pin.framesForwardKinematics(self.model, self.data, qpin)
        return qpin

    def fk(self, eta, q) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position (3,) and rotation I_R_E (3, 3) in {I}."""
        self._update(eta, q)
        oMe = self.data.oMf[self._ee]
        return oMe.translation.copy(), oMe.rotation.copy()

    def jacobian(self, eta, q) -> np.ndarray:
        """Geometric Jacobian (6, 6+n): zeta -> [EE linear velocity; EE angular velocity] in {I}."""
        qpin = self.configuration(eta, q)
        return pin.computeFrameJacobian(self.model, self.data, qpin, self._ee, _LWA).copy()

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
        :meth:`frame_positions`, from two Pinocchio sweeps instead of five (verification calls
        this for every solve and every tracked step).
        """
        qpin = self.configuration(eta, q)
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, qpin)  # includes the forward kinematics
        pin.updateFramePlacements(m, d)
        oMe = d.oMf[self._ee]
        J = pin.getFrameJacobian(m, d, self._ee, _LWA).copy()
        rho = self.spec.fluid.rho
        buoyancy = sum(
            pin.getFrameJacobian(m, d, f, _LWA)[:3].T @ (rho * V * self._g_vec)
            for f, V in zip(self._cb_frames, self._volumes, strict=True)
        )
        positions = np.array([d.oMf[m.getFrameId(n)].translation for n in frames]).reshape(len(frames), 3)
        p_E, R_E = oMe.translation.copy(), oMe.rotation.copy()
        g = pin.computeGeneralizedGravity(m, d, qpin).copy() + buoyancy
        return {"p": p_E, "R": R_E, "J": J, "g": g, "frames": positions}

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
        return np.array([self.data.oMf[self.model.getFrameId(n)].translation for n in names])


def numeric_model(spec: UVMSSpec) -> PinocchioModel:
    """The numeric (Pinocchio) model of a spec: ``fk``, ``jacobian``, ``restoring``, ``tcm``."""
    return PinocchioModel(spec)
