"""Hydrodynamics of the UVMS in MuJoCo: buoyancy at every CB, vehicle damping relative to the current, added mass.

One subsystem: the forces of the water, which MuJoCo does not model, computed for one compiled
model (:mod:`.mujoco_build`) and applied by :class:`.mujoco_model.MujocoModel` before every
physics step.

* **Buoyancy** ``-rho V g_I`` (upward in NED) at the centre of buoyancy of the vehicle and of
  every arm link (sites ``cb0``, ``cb1``, ...). It goes into ``xfrc_applied`` as a force and a
  torque at each body's CoM: for the links the force row is constant, and a CB off the link's
  CoM adds a pose-dependent torque (:meth:`Hydrodynamics.apply_offset_links`).
* **Damping** ``-(D_l nu_r + D_NL(nu_r) nu_r)``, ``D_NL = D_q diag(|nu_r|)`` (Fossen's form; 6x6
  ``D_l`` and ``D_q``, per-DOF terms ``-(d_l + d_q |nu_k|) nu_k`` when both are diagonal) on the
  vehicle's body-frame velocity relative to the water current,
  ``nu_r = [R_IV^T (v_I - current); omega]`` (thesis eq. 2.27 with nu_r), acting at the {V} origin
  (:meth:`Hydrodynamics.vehicle_wrench`).
* **Added mass**: joint armature on the free joint's dofs (:func:`set_added_mass`): exact for an
  isotropic translational part and for the rotational mass-matrix terms; an anisotropic
  translational part is averaged and the rotational gyroscopic term is left out (see there).
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..spec import UVMSSpec

__all__ = ["Hydrodynamics", "set_added_mass"]


def set_added_mass(model: mujoco.MjModel, spec: UVMSSpec) -> None:
    """Put the vehicle's added mass diag(a_1..a_6) (body frame) on the free joint's dofs as armature.

    * Translational, isotropic (a_1 = a_2 = a_3 = a): exact. The added kinetic energy
      0.5 a |v1|^2 = 0.5 a |R_IV v1|^2 = 0.5 a |qvel[:3]|^2 (a rotation preserves length), which is
      what armature a on MuJoCo's world-frame linear dofs adds, with a constant mass-matrix term; the
      added-mass Coriolis terms come out of MuJoCo's own world-frame coordinates, and the added mass
      has no weight, as it should.
    * Translational, anisotropic: **approximated** by the isotropic mean (a_1 + a_2 + a_3) / 3.
      MuJoCo's free-joint linear dofs are world-frame velocities, and armature is one constant per
      dof, so a body-frame diag(a_1, a_2, a_3) cannot be expressed; the deviation
      diag(a_k - mean) is left out (with its Munk moment).
    * Rotational a_4..a_6: armature on the rotational dofs, which are body-frame angular
      velocities, so the mass-matrix term diag(a_4, a_5, a_6) is exact; **left out** is its
      gyroscopic term omega x (diag(a_4, a_5, a_6) omega), which armature does not produce.
    * Off-diagonal terms of a full 6x6 added mass (``spec.vehicle.added_mass_matrix``) are not yet
      applied in the dynamics: only its diagonal ``spec.vehicle.added_mass`` is used, as above.
    Statics (the NLP, verification, the static-hold test) do not depend on added mass.
    """
    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "vehicle")
    adr = model.jnt_dofadr[jid]
    a = spec.vehicle.added_mass
    translational = a[0] if a[0] == a[1] == a[2] else float(np.mean(a[:3]))
    model.dof_armature[adr : adr + 3] = translational
    model.dof_armature[adr + 3 : adr + 6] = a[3:6]


class Hydrodynamics:
    """Buoyancy and vehicle damping of one compiled UVMS model, as ``xfrc_applied`` rows at each CoM.

    The constant parts are computed once here; :meth:`apply` (or, on the fast path, the constant
    rows plus :meth:`apply_offset_links` and :meth:`vehicle_wrench`) writes the forces of a state.

    Attributes:
        xfrc_const: (nbody, 6) the constant rows: the links' buoyancy forces (the vehicle row is per step).
        offset_links: (body, CB - CoM in the body frame, buoyancy B) of the links whose CB is off their CoM.
    """

    def __init__(self, model: mujoco.MjModel, spec: UVMSSpec, vehicle: int, buoyant: list[tuple[int, float, int]]):
        """``vehicle``: the vehicle body id; ``buoyant``: (body id, displaced volume, CB site id), vehicle first."""
        self.model, self.spec = model, spec
        self.vehicle = vehicle
        self.buoyant = buoyant
        m = model
        rho_g = spec.fluid.rho * spec.fluid.g
        self.xfrc_const = np.zeros((m.nbody, 6))
        self.offset_links: list[tuple[int, np.ndarray, float]] = []
        for body, volume, site in buoyant:
            lever = m.site_pos[site] - m.body_ipos[body]  # CB relative to the CoM, body frame
            if body != vehicle:
                self.xfrc_const[body, 2] = -rho_g * volume  # upward in NED; the vehicle row is per step
                if np.abs(lever).max() > 1e-12:
                    self.offset_links.append((body, lever.copy(), rho_g * volume))
        v = spec.vehicle
        self._d_lin_list, self._d_quad_list = v.linear_damping.tolist(), v.quadratic_damping.tolist()
        # Full matrices only when a coupling term exists: the per-DOF float path stays as it was.
        diagonal = v.is_diagonal("linear_damping_matrix") and v.is_diagonal("quadratic_damping_matrix")
        self._d_full = None if diagonal else (v.linear_damping_matrix.copy(), v.quadratic_damping_matrix.copy())
        cg = m.body_ipos[vehicle]
        self._cg_list, self._cg_offset = cg.tolist(), bool(np.abs(cg).max() > 1e-12)
        self._cb_lever = (m.site_pos[buoyant[0][2]] - cg).tolist()  # vehicle CB relative to its CoM, {V}
        self._buoyancy_vehicle = rho_g * spec.vehicle.volume

    def buoyancy_qfrc(self, d: mujoco.MjData) -> np.ndarray:
        """Generalized (MuJoCo) force of buoyancy -rho V g_I at every CB, at d's kinematics."""
        qfrc = np.zeros(self.model.nv)
        rho_g = self.spec.fluid.rho * self.spec.fluid.g
        for body, vol, site in self.buoyant:
            force = np.array([0.0, 0.0, -rho_g * vol])  # upward in NED
            mujoco.mj_applyFT(self.model, d, force, np.zeros(3), d.site_xpos[site].copy(), body, qfrc)
        return qfrc

    def apply_offset_links(self, d: mujoco.MjData) -> None:
        """Buoyancy torques of the arm links whose CB is not at their CoM (none for the default spec)."""
        for body, lever, buoyancy in self.offset_links:
            r = d.xmat[body].reshape(3, 3) @ lever  # CB - CoM in {I}; torque r x [0, 0, -B]
            d.xfrc_applied[body, 3] = -buoyancy * r[1]
            d.xfrc_applied[body, 4] = buoyancy * r[0]

    def vehicle_wrench(self, xmat: list[float], qvel: list[float], current: list[float]) -> tuple[float, ...]:
        """The vehicle's xfrc_applied row (force, torque at its CoM, {I}): buoyancy at the CB plus damping.

        ``xmat``: the vehicle's R_IV (row-major), ``qvel``: its free-joint velocity, ``current``: the
        water current in {I}. Damping acts on the velocity relative to the current (thesis eq. 2.27
        with nu_r). Written in Python floats rather than numpy calls on 3-vectors: this runs every
        physics step.
        """
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = xmat
        vx, vy, vz, wx, wy, wz = qvel
        cx, cy, cz = current
        vx, vy, vz = vx - cx, vy - cy, vz - cz
        # Body-frame relative velocity nu = [R^T (v - current); w] and damping -(D_l nu + D_q |nu| nu).
        u = r00 * vx + r10 * vy + r20 * vz
        v = r01 * vx + r11 * vy + r21 * vz
        w = r02 * vx + r12 * vy + r22 * vz
        if self._d_full is None:
            (l0, l1, l2, l3, l4, l5), (k0, k1, k2, k3, k4, k5) = self._d_lin_list, self._d_quad_list
            fu, fv, fw = -(l0 + k0 * abs(u)) * u, -(l1 + k1 * abs(v)) * v, -(l2 + k2 * abs(w)) * w
            tu, tv, tw = -(l3 + k3 * abs(wx)) * wx, -(l4 + k4 * abs(wy)) * wy, -(l5 + k5 * abs(wz)) * wz
        else:
            fu, fv, fw, tu, tv, tw = self.coupled_damping([u, v, w, wx, wy, wz])
        fx = r00 * fu + r01 * fv + r02 * fw
        fy = r10 * fu + r11 * fv + r12 * fw
        fz = r20 * fu + r21 * fv + r22 * fw
        mx = r00 * tu + r01 * tv + r02 * tw
        my = r10 * tu + r11 * tv + r12 * tw
        mz = r20 * tu + r21 * tv + r22 * tw
        # Buoyancy at the CB: torque (R c) x [0, 0, -B] about the CoM, c = CB - CoM in {V}.
        c0, c1, c2 = self._cb_lever
        B = self._buoyancy_vehicle
        mx -= B * (r10 * c0 + r11 * c1 + r12 * c2)
        my += B * (r00 * c0 + r01 * c1 + r02 * c2)
        if self._cg_offset:  # the damping acts at the {V} origin: lever -R cg to the CoM
            g0, g1, g2 = self._cg_list
            ax = -(r00 * g0 + r01 * g1 + r02 * g2)
            ay = -(r10 * g0 + r11 * g1 + r12 * g2)
            az = -(r20 * g0 + r21 * g1 + r22 * g2)
            mx += ay * fz - az * fy
            my += az * fx - ax * fz
            mz += ax * fy - ay * fx
        return (fx, fy, fz - B, mx, my, mz)

    def coupled_damping(self, nu: list[float]) -> list[float]:
        """``-(D_l nu + D_q (|nu| * nu))``, the body-frame damping wrench of full 6x6 matrices."""
        assert self._d_full is not None, "coupled_damping needs the full matrices (a coupled spec)"
        D_l, D_q = self._d_full
        x = np.asarray(nu, dtype=float)
        return (-(D_l @ x + D_q @ (np.abs(x) * x))).tolist()

    def apply(self, d: mujoco.MjData, vehicle_dof: int, current: list[float]) -> None:
        """Write every body's ``xfrc_applied`` row (buoyancy, vehicle damping) at d's kinematics and velocities.

        ``vehicle_dof``: the first dof of the vehicle's free joint; ``current``: the water current in {I}.
        """
        d.xfrc_applied[:] = self.xfrc_const
        if self.offset_links:
            self.apply_offset_links(d)
        veh, vd = self.vehicle, vehicle_dof
        d.xfrc_applied[veh] = self.vehicle_wrench(d.xmat[veh].tolist(), d.qvel[vd : vd + 6].tolist(), current)
