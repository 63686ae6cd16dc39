"""Symbolic UVMS model in CasADi, written from the thesis equations for use inside NLPs.

``pinocchio.casadi`` is not in the PyPI build of Pinocchio, so the expressions are built here
from the spec's general revolute chain (:class:`uvms_gym.spec.Chain`: joint origin, axis, offset;
a DH row is the special case axis z, where the joint transform is the closed-form DH matrix) and
cross-checked numerically against Pinocchio and MuJoCo in the tests.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..geometry import ee_transform, mount_transform
from ..spec import UVMSSpec
from ..validation import check_configuration

__all__ = ["CasadiModel", "rpy_to_matrix_sx", "skew_sx"]


def _rot(axis: str, a):
    c, s = ca.cos(a), ca.sin(a)
    rows = {
        "x": [[1, 0, 0], [0, c, -s], [0, s, c]],
        "y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
        "z": [[c, -s, 0], [s, c, 0], [0, 0, 1]],
    }[axis]
    return ca.vertcat(*[ca.horzcat(*r) for r in rows])


def rpy_to_matrix_sx(rpy):
    """I_R_V = Rz(psi) Ry(theta) Rx(phi) (thesis eq. 2.2), symbolic."""
    return _rot("z", rpy[2]) @ _rot("y", rpy[1]) @ _rot("x", rpy[0])


def skew_sx(a):
    return ca.vertcat(ca.horzcat(0, -a[2], a[1]), ca.horzcat(a[2], 0, -a[0]), ca.horzcat(-a[1], a[0], 0))


def _axis_rot(axis: np.ndarray, angle):
    """Rotation about a constant unit axis: elementary for +-e_k, Rodrigues' formula otherwise."""
    k = int(np.argmax(np.abs(axis)))
    if abs(axis[k]) == 1.0 and np.count_nonzero(axis) == 1:
        return _rot("xyz"[k], angle if axis[k] > 0 else -angle)
    c, s = ca.cos(angle), ca.sin(angle)
    a = ca.DM(axis)
    return c * ca.DM.eye(3) + s * skew_sx(a) + (1 - c) * (a @ a.T)


def _joint(chain, i: int, angle):
    """Frame {i} in frame {i-1}: the joint's turn about its axis, then the constant ``after`` transform."""
    if chain.dh is not None:
        d, _, a, alpha = chain.dh[i]
        return _dh(d, angle, a, alpha)
    R = _axis_rot(chain.axis[i], angle)
    turn = ca.vertcat(ca.horzcat(R, ca.DM.zeros(3, 1)), ca.horzcat(0, 0, 0, 1))
    return turn @ ca.DM(chain.after[i])


def _dh(d, theta, a, alpha):
    """Standard DH transform (thesis eq. 4.3)."""
    ct, st, ca_, sa = ca.cos(theta), ca.sin(theta), np.cos(alpha), np.sin(alpha)
    return ca.vertcat(
        ca.horzcat(ct, -st * ca_, st * sa, a * ct),
        ca.horzcat(st, ct * ca_, -ct * sa, a * st),
        ca.horzcat(0, sa, ca_, d),
        ca.horzcat(0, 0, 0, 1),
    )


class CasadiModel:
    """EE pose, geometric Jacobian, restoring vector and collision points as CasADi Functions.

    Every Function takes ``(eta, q)``; they accept SX/MX (inside an NLP) or numbers.
    The numeric methods ``fk``, ``jacobian``, ``restoring`` mirror the Pinocchio model.

    Attributes:
        fk_fun: (eta, q) -> (p_E (3), I_R_E (3x3)).
        jacobian_fun: (eta, q) -> J (6 x 6+n), geometric, zeta -> EE twist in {I}.
        restoring_fun: (eta, q) -> g (6+n), thesis eqs. 2.63, 2.64, 2.77.
        points_fun: (eta, q) -> (hull corners (8x3), arm frame origins (n+1 x 3)) in {I}.
        tcm: thruster configuration matrix S_v (6, p).
    """

    def __init__(self, spec: UVMSSpec):
        self.spec = spec
        n, arm, veh = spec.n_joints, spec.arm, spec.vehicle
        ch = arm.chain
        eta, q = ca.SX.sym("eta", 6), ca.SX.sym("q", n)
        R = rpy_to_matrix_sx(eta[3:6])
        T_base = ca.vertcat(ca.horzcat(R, eta[:3]), ca.horzcat(0, 0, 0, 1)) @ ca.DM(mount_transform(spec))
        T = T_base if ch.dh is not None else T_base @ ca.DM(ch.origin0)
        origins, axes, links = [T[:3, 3]], [], []  # joint frame origins, joint axes, link frames in {I}
        for i in range(n):
            principal = ch.principal_axis(i)
            if principal is None:
                axes.append(T[:3, :3] @ ca.DM(ch.axis[i]))
            else:
                k, sign = principal
                axes.append(T[:3, k] if sign > 0 else -T[:3, k])
            if ch.cg_fraction is None or ch.cb_fraction is None:
                turn = _axis_rot(ch.axis[i], q[i] + ch.offset[i])
                links.append((T[:3, :3] @ turn, T[:3, 3]))
            T = T @ _joint(ch, i, q[i] + ch.offset[i])
            origins.append(T[:3, 3])
        T_E = T @ ca.DM(ee_transform(spec))
        p_E, R_E = T_E[:3, 3], T_E[:3, :3]

        # Geometric Jacobian (thesis eq. 2.24, with geometric angular rows in {I}).
        p1 = R.T @ (p_E - eta[:3])  # EE position in {V}
        J_arm_lin = ca.horzcat(*[ca.cross(axes[j], p_E - origins[j]) for j in range(n)])
        J_arm_ang = ca.horzcat(*axes)
        J = ca.vertcat(
            ca.horzcat(R, -R @ skew_sx(p1), J_arm_lin),
            ca.horzcat(ca.SX.zeros(3, 3), R, J_arm_ang),
        )

        # Restoring vector. Vehicle rows: minus the sum of forces and moments about {V}'s origin,
        # in {V} (eqs. 2.63-2.64); arm rows: dU/dq_i from axis_i x (p - p_i) (eqs. 2.71-2.77).
        g_I = ca.DM([0.0, 0.0, spec.fluid.g])
        rho = spec.fluid.rho
        W = [veh.mass] + list(arm.link_mass)
        Bv = [rho * veh.volume] + [rho * V for V in arm.link_volume]  # buoyant "mass" rho V
        r_G = [eta[:3] + R @ ca.DM(veh.cg)]
        r_B = [eta[:3] + R @ ca.DM(veh.cb)]
        for i in range(n):
            seg = origins[i + 1] - origins[i]
            if ch.cg_fraction is not None:  # the DH form (thesis eqs. 2.60-2.61)
                r_G.append(origins[i] + ch.cg_fraction[i] * seg)
            else:
                r_G.append(links[i][1] + links[i][0] @ ca.DM(ch.com[i]))
            if ch.cb_fraction is not None:
                r_B.append(origins[i] + ch.cb_fraction[i] * seg)
            else:
                r_B.append(links[i][1] + links[i][0] @ ca.DM(ch.cob[i]))
        fixed = n + 1  # bodies 0..n: vehicle and links; a base body (fixed to the vehicle) comes last
        if ch.has_base:
            W.append(ch.base_mass)
            Bv.append(rho * ch.base_volume)
            r_G.append(T_base[:3, 3] + T_base[:3, :3] @ ca.DM(ch.base_com))
            r_B.append(T_base[:3, 3] + T_base[:3, :3] @ ca.DM(ch.base_cob))
            fixed += 1
        f_V = ca.SX.zeros(3)
        m_V = ca.SX.zeros(3)
        for k in range(fixed):
            for r, force in ((r_G[k], W[k] * g_I), (r_B[k], -Bv[k] * g_I)):
                f_body = R.T @ force
                f_V += f_body
                m_V += ca.cross(R.T @ (r - eta[:3]), f_body)
        g_arm = []
        for i in range(n):
            gi = 0
            for j in range(i, n):  # links i..n move with joint i
                gi += -W[j + 1] * ca.dot(g_I, ca.cross(axes[i], r_G[j + 1] - origins[i]))
                gi += Bv[j + 1] * ca.dot(g_I, ca.cross(axes[i], r_B[j + 1] - origins[i]))
            g_arm.append(gi)
        g = ca.vertcat(-f_V, -m_V, *g_arm)

        hull = ca.horzcat(*[eta[:3] + R @ ca.DM(c) for c in veh.hull_corners]).T
        link_points = ca.horzcat(*origins).T

        self.eta, self.q = eta, q
        self.fk_fun = ca.Function("fk", [eta, q], [p_E, R_E], ["eta", "q"], ["p", "R"])
        self.jacobian_fun = ca.Function("jacobian", [eta, q], [J], ["eta", "q"], ["J"])
        self.restoring_fun = ca.Function("restoring", [eta, q], [g], ["eta", "q"], ["g"])
        self.points_fun = ca.Function("points", [eta, q], [hull, link_points], ["eta", "q"], ["hull", "links"])
        self.tcm = spec.thrusters.tcm.copy()

    def fk(self, eta, q) -> tuple[np.ndarray, np.ndarray]:
        eta, q = check_configuration(eta, q, self.spec.n_joints)
        p, R = self.fk_fun(eta, q)
        return np.asarray(p).ravel(), np.asarray(R)

    def jacobian(self, eta, q) -> np.ndarray:
        eta, q = check_configuration(eta, q, self.spec.n_joints)
        return np.asarray(self.jacobian_fun(eta, q))

    def restoring(self, eta, q) -> np.ndarray:
        eta, q = check_configuration(eta, q, self.spec.n_joints)
        return np.asarray(self.restoring_fun(eta, q)).ravel()
