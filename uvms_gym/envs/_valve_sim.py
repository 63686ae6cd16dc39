"""The MuJoCo model behind ValveTurn: a valve-panel scene (any :class:`~uvms_gym.scene.Scene`) plus a grasp weld.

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

Stepping (``advance``, ``step``), hydrostatics, damping and the current are MujocoModel's own.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..errors import UserInputError
from ..models.mujoco_model import MujocoModel
from ..scene import Scene
from ..spec import UVMSSpec

__all__ = ["ValveSim", "HULL_GEOMS"]

HULL_GEOMS = ("hull_port", "hull_starboard", "hull_lower")


class ValveSim(MujocoModel):
    """Valve-panel MuJoCo model with a runtime grasp weld (see the module docstring)."""

    TIMESTEP = 0.002  # s, the default physics step (the envs' ``dt`` is ``frame_skip`` of them)
    scene: Scene  # never None: the constructor refuses a scene-less model

    @property
    def valve_angle(self) -> float:
        """The valve hinge angle, rad (the model always has the valve)."""
        return float(self.data.qpos[self.valve_qadr])

    def __init__(self, spec: UVMSSpec, timestep: float = TIMESTEP, scene: str | Scene = "valve_panel"):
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

        if scene is None:
            raise UserInputError("scene: ValveSim needs a valve panel scene, got None")
        super().__init__(spec, scene=scene, timestep=timestep, customize=add_grasp)
        model = self.model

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

    def reset_physics(self) -> None:
        """Zero the state, forces and grasp (the caller then sets the configuration)."""
        mujoco.mj_resetData(self.model, self.data)
        self.release()
        self.data.xfrc_applied[:] = 0.0
