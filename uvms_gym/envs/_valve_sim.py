"""The MuJoCo model behind ValveTurn-v0: the valve-panel scene plus a grasp weld and a fast force path.

:class:`ValveSim` is a :class:`~uvms_gym.models.mujoco_model.MujocoModel` (same bodies, joints,
actuators, hydrostatics, damping and current; all its queries work) compiled from
:func:`~uvms_gym.models.mujoco_model.build_mjspec` with two additions:

* **grasp**: a weld equality ``"grasp"`` between the last arm link (the gripper's body) and the
  valve body, inactive at compile time. :meth:`ValveSim.attach` writes the *current* relative
  pose into ``model.eq_data`` and sets ``data.eq_active``, so the gripper is glued to the
  T-bar where it is (no snap); :meth:`release` switches it off. The weld is soft like every
  MuJoCo constraint (default solref/solimp).
* **contact exclusion** between the last link and the valve: the fingers do not collide with the
  T-bar (reaching the handle centre is not blocked by the finger geometry; the weld does the
  holding). Hull, gripper and last link still collide with the panel and the seabed.

:meth:`ValveSim.advance` applies the same hydrostatic and damping forces as
:meth:`MujocoModel.step`, but through ``data.xfrc_applied`` at each body's centre of mass with the
constant parts precomputed, which cuts the Python work per physics step to a few small numpy
operations (tests check both paths give the same accelerations).
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..models.mujoco_model import MujocoModel
from ..spec import UVMSSpec

__all__ = ["ValveSim", "HULL_GEOMS"]

HULL_GEOMS = ("hull_port", "hull_starboard", "hull_lower")


class ValveSim(MujocoModel):
    """Valve-panel MuJoCo model with a runtime grasp weld (see the module docstring)."""

    def __init__(self, spec: UVMSSpec, timestep: float = 0.002):
        n = spec.n_joints

        def add_grasp(ms: mujoco.MjSpec) -> None:
            weld = ms.add_equality(
                type=mujoco.mjtEq.mjEQ_WELD,
                name="grasp",
                name1=f"link{n}",
                name2="valve",
                objtype=mujoco.mjtObj.mjOBJ_BODY,
            )
            weld.active = False
            data = np.zeros(mujoco.mjNEQDATA)
            data[6] = 1.0  # a non-zero relative quaternion: the pose is set at runtime, not from qpos0
            data[10] = 1.0  # torquescale
            weld.data = data
            ms.add_exclude(bodyname1=f"link{n}", bodyname2="valve")

        super().__init__(spec, scene="valve_panel", timestep=timestep, customize=add_grasp)
        model = self.model
        self._views = (
            self.data.xmat[self._vehicle],
            self.data.qvel[self._vd : self._vd + 6],
            self.data.xfrc_applied[self._vehicle],
        )

        def _id(obj, name: str) -> int:
            i = mujoco.mj_name2id(model, obj, name)
            if i < 0:
                raise RuntimeError(f"ValveSim: no {obj.name} named '{name}'")
            return i

        self.eq_grasp = _id(mujoco.mjtObj.mjOBJ_EQUALITY, "grasp")
        self.body_gripper = _id(mujoco.mjtObj.mjOBJ_BODY, f"link{n}")
        self.body_valve = _id(mujoco.mjtObj.mjOBJ_BODY, "valve")
        self.site_ee = _id(mujoco.mjtObj.mjOBJ_SITE, "ee")
        self.hull_geoms = np.array([_id(mujoco.mjtObj.mjOBJ_GEOM, g) for g in HULL_GEOMS])
        self.thruster_ids, self.motor_ids = self._thrusters.copy(), self._motors.copy()
        self.ctrl_lo = model.actuator_ctrlrange[:, 0].copy()
        self.ctrl_hi = model.actuator_ctrlrange[:, 1].copy()
        valve_joint = _id(mujoco.mjtObj.mjOBJ_JOINT, "valve")
        self.valve_qadr = int(model.jnt_qposadr[valve_joint])
        self.valve_dadr = int(model.jnt_dofadr[valve_joint])
        self.qpos_joints, self.dof_joints = self._aq.copy(), self._ad.copy()
        self.qpos_vehicle, self.dof_vehicle = self._vq, self._vd
        self.body_vehicle = self._vehicle

        # Constant parts of the applied forces (world frame, at each body's CoM).
        rho_g = spec.fluid.rho * spec.fluid.g
        self._xfrc_const = np.zeros((model.nbody, 6))
        self._offset_bodies: list[tuple[int, np.ndarray, float]] = []  # (body, CB - CoM in the body frame, B)
        for body, volume, site in self._buoyant:
            buoyancy = rho_g * volume
            self._xfrc_const[body, 2] = -buoyancy  # upward in NED
            lever = model.site_pos[site] - model.body_ipos[body]  # CB relative to the CoM, body frame
            if np.abs(lever).max() > 1e-12:
                self._offset_bodies.append((body, lever.copy(), buoyancy))
        v = spec.vehicle
        self._d_lin_list, self._d_quad_list = v.linear_damping.tolist(), v.quadratic_damping.tolist()
        cg = model.body_ipos[self._vehicle]
        self._cg_list, self._cg_offset = cg.tolist(), bool(np.abs(cg).max() > 1e-12)
        cb_site = self._buoyant[0][2]
        self._cb_lever = (model.site_pos[cb_site] - cg).tolist()  # vehicle CB relative to its CoM, {V}
        self._buoyancy_vehicle = float(-self._xfrc_const[self._vehicle, 2])
        self._xfrc_const[self._vehicle] = 0.0  # the vehicle row is rewritten every step
        self._offset_links = [entry for entry in self._offset_bodies if entry[0] != self._vehicle]
        self._current_list = [0.0, 0.0, 0.0]
        # Scratch for restoring_now: zero velocity always.
        self._g_data = mujoco.MjData(model)
        self._g_bias, self._g_buoy = np.zeros(model.nv), np.zeros(model.nv)
        self._zero3 = np.zeros(3)
        self._buoy_forces = [(b, np.array([0.0, 0.0, -rho_g * vol]), site) for b, vol, site in self._buoyant]

    # ------------------------------------------------------------------------------ grasp
    @property
    def grasped(self) -> bool:
        return bool(self.data.eq_active[self.eq_grasp])

    def attach(self) -> None:
        """Weld the gripper to the valve at their current relative pose (the weld point is the EE site)."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        b1, b2 = self.body_gripper, self.body_valve
        p_ee = d.site_xpos[self.site_ee]
        R1, R2 = d.xmat[b1].reshape(3, 3), d.xmat[b2].reshape(3, 3)
        q1_inv = np.zeros(4)
        mujoco.mju_negQuat(q1_inv, d.xquat[b1])
        rel = np.zeros(4)
        mujoco.mju_mulQuat(rel, q1_inv, d.xquat[b2])  # valve orientation relative to the gripper
        data = m.eq_data[self.eq_grasp]
        data[0:3] = R2.T @ (p_ee - d.xpos[b2])  # anchor in the valve frame
        data[3:6] = R1.T @ (p_ee - d.xpos[b1])  # the same point in the gripper frame
        data[6:10] = rel
        data[10] = 1.0
        data[11] = 0.0  # keep mj_setConst from recomputing the pose
        d.eq_active[self.eq_grasp] = 1

    def release(self) -> None:
        self.data.eq_active[self.eq_grasp] = 0

    def hull_contact(self) -> bool:
        """True when a vehicle hull touches the scene (panel, valve or seabed)."""
        d = self.data
        if d.ncon == 0:
            return False
        geoms = d.contact.geom[: d.ncon]
        return bool(np.isin(geoms, self.hull_geoms).any())

    # ------------------------------------------------------------------------------ physics
    def _apply_forces(self, d: mujoco.MjData, constant: bool = True) -> None:
        """Hydrostatics and vehicle damping (relative to the current) as xfrc_applied, at d's kinematics.

        ``constant=False`` skips rewriting the pose-independent rows (the links' buoyancy), which
        MuJoCo keeps from one step to the next.
        """
        xfrc = d.xfrc_applied
        if constant:
            xfrc[:] = self._xfrc_const
        self._apply_offset_bodies(d)
        veh, vd = self._vehicle, self._vd
        xfrc[veh] = self._vehicle_wrench(d.xmat[veh].tolist(), d.qvel[vd : vd + 6].tolist())

    def _apply_offset_bodies(self, d: mujoco.MjData) -> None:
        """Buoyancy torques of the arm links whose CB is not at their CoM (none for the default spec)."""
        for body, lever, buoyancy in self._offset_links:
            r = d.xmat[body].reshape(3, 3) @ lever  # CB - CoM in {I}; torque r x [0, 0, -B]
            d.xfrc_applied[body, 3] = -buoyancy * r[1]
            d.xfrc_applied[body, 4] = buoyancy * r[0]

    def _vehicle_wrench(self, xmat: list[float], qvel: list[float]) -> tuple[float, ...]:
        """The vehicle's xfrc_applied row (force, torque at its CoM, {I}): buoyancy at the CB plus damping.

        Python floats: for 3-vectors several times faster than numpy calls.
        """
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = xmat
        vx, vy, vz, wx, wy, wz = qvel
        cx, cy, cz = self._current_list
        vx, vy, vz = vx - cx, vy - cy, vz - cz
        # Body-frame relative velocity nu = [R^T (v - current); w] and damping -(D_l + D_q |nu|) nu.
        u = r00 * vx + r10 * vy + r20 * vz
        v = r01 * vx + r11 * vy + r21 * vz
        w = r02 * vx + r12 * vy + r22 * vz
        (l0, l1, l2, l3, l4, l5), (k0, k1, k2, k3, k4, k5) = self._d_lin_list, self._d_quad_list
        fu, fv, fw = -(l0 + k0 * abs(u)) * u, -(l1 + k1 * abs(v)) * v, -(l2 + k2 * abs(w)) * w
        tu, tv, tw = -(l3 + k3 * abs(wx)) * wx, -(l4 + k4 * abs(wy)) * wy, -(l5 + k5 * abs(wz)) * wz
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

    def _current_list_now(self) -> list[float]:
        return self._current.tolist()

    def set_current_unchecked(self, value: np.ndarray) -> None:
        """Set the water current (3,) m/s in {I} without validation (the env's per-step update)."""
        self._current = value

    def advance(self, ctrl: np.ndarray, n_steps: int) -> None:
        """``n_steps`` physics steps under ``ctrl`` (already validated and within ctrlrange)."""
        m, d = self.model, self.data
        d.ctrl[:] = ctrl
        d.qfrc_applied[:] = 0.0
        d.xfrc_applied[:] = self._xfrc_const
        self._current_list = self._current.tolist()
        # Views into self.data (MjData keeps its buffers for life): no per-step array creation.
        xmat, qvel, row = self._views
        step1, step2, wrench = mujoco.mj_step1, mujoco.mj_step2, self._vehicle_wrench
        others = self._apply_offset_bodies if self._offset_links else None
        for _ in range(n_steps):
            step1(m, d)
            if others is not None:
                others(d)
            row[:] = wrench(xmat.tolist(), qvel.tolist())
            step2(m, d)

    def restoring_now(self) -> tuple[np.ndarray, np.ndarray]:
        """(g, R_IV): the restoring vector at the simulation's current configuration, and the vehicle rotation.

        The same quantity as ``self.restoring(*self.state()[:2])`` (gravity at zero velocity minus the
        generalized buoyancy, in zeta coordinates), computed on a private scratch ``MjData`` with
        fewer conversions; the controller of ValveTurn-v0 calls it once per env step.
        """
        m, s = self.model, self._g_data
        s.qpos[:] = self.data.qpos
        mujoco.mj_kinematics(m, s)
        mujoco.mj_comPos(m, s)
        bias = self._g_bias
        mujoco.mj_rne(m, s, 0, bias)  # qvel = 0 in this scratch: gravity only
        buoy = self._g_buoy
        buoy[:] = 0.0
        zero = self._zero3
        for body, force, site in self._buoy_forces:
            mujoco.mj_applyFT(m, s, force, zero, s.site_xpos[site], body, buoy)
        g = (bias - buoy)[self._dofs]
        R = s.xmat[self._vehicle].reshape(3, 3).copy()
        g[:3] = g[:3] @ R  # f_zeta[:3] = R^T f_mj[:3]
        return g, R

    # MujocoModel's own stepping applies the forces through qfrc_applied: clear what advance() left in
    # xfrc_applied first, so that the two paths can be mixed without counting buoyancy twice.
    def _forward(self, ctrl, ee_wrench) -> None:
        self.data.xfrc_applied[:] = 0.0
        super()._forward(ctrl, ee_wrench)

    def step(self, ctrl, ee_wrench=None, n_steps: int = 1) -> None:
        self.data.xfrc_applied[:] = 0.0
        super().step(ctrl, ee_wrench=ee_wrench, n_steps=n_steps)

    def reset_physics(self) -> None:
        """Zero the state, forces and grasp (the caller then sets the configuration)."""
        mujoco.mj_resetData(self.model, self.data)
        self.release()
        self.data.xfrc_applied[:] = 0.0
