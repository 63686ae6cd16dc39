"""MuJoCo model of the UVMS: the :class:`MujocoModel` queries (kinematics, forces) and stepping.

One subsystem: a simulation of the compiled model of :mod:`.mujoco_build` in the library's
coordinates, with the water's forces of :mod:`.hydrodynamics` applied before every physics step
and images from :mod:`.rendering`. (``build_mjspec`` and ``build_model`` are re-exported here.)

Frames and coordinates (as in the README):

* The MuJoCo world frame is {I} (NED, z down); gravity is ``[0, 0, +g]``. No other frame
  conversion takes place.
* Body ``vehicle`` (free joint) has frame {V}; body ``link{i}`` is frame {i-1} turned by
  ``q_i`` about joint i's axis (z for a DH arm); site ``ee`` is {E}.
* Every public quantity is in the library's coordinates: pose ``eta = [x y z roll pitch yaw]``
  with ``R_IV = Rz(yaw) Ry(pitch) Rx(roll)`` and body velocity ``zeta = [v1, v2, qdot]`` (v1: linear
  velocity of the {V} origin in {V}; v2: angular velocity in {V}). MuJoCo's free joint uses
  ``[linear velocity in {I}, angular velocity in {V}]``, so ``qvel[:3] = R_IV v1`` and, for
  generalized forces (the dual map), ``f_zeta[:3] = R_IV^T f_mj[:3]``.

MuJoCo applies no buoyancy and knows nothing of the vehicle's hydrodynamic damping, so
:class:`MujocoModel` adds both (and an optional EE wrench) as generalized forces computed at the
current state before every physics step.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from ..errors import UserInputError
from ..geometry import matrix_to_rpy, rpy_to_matrix
from ..scene import Scene, get_scene
from ..spec import UVMSSpec
from ..validation import check_vector
from .hydrodynamics import Hydrodynamics
from .mujoco_build import build_mjspec, build_model, mat2quat
from .rendering import CameraConfig, Renderer

__all__ = ["build_mjspec", "build_model", "MujocoModel"]

# The simulation state that copy/pickle carries (MuJoCo's own definition of everything a step
# reads): time, qpos, qvel, act, warmstart, plugin state, ctrl, qfrc_applied, xfrc_applied,
# eq_active, mocap pose and userdata.
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
# Attributes that __init__ derives from the compiled model: rebuilt, never copied.
_DERIVED = frozenset({"model", "data", "_scratch", "_g_data", "_g_bias", "_views", "_hydro"})


class MujocoModel:
    """The UVMS in MuJoCo with hydrostatics, hydrodynamic damping, a water current and an EE wrench.

    All inputs and outputs use the library's coordinates (``eta``, ``q``, ``zeta``; see the module
    docstring). ``data`` is the simulation state advanced by :meth:`step`; the kinematic queries
    (:meth:`fk`, :meth:`jacobian`, :meth:`restoring`, :attr:`tcm`) run on a private scratch
    ``MjData`` and never disturb it. The model owns ``data.qfrc_applied``: it is overwritten with
    the hydrostatic, damping and EE-wrench forces before every step.

    Copies and pickles are safe and step bit-identically to the original. A pickle holds the
    constructor call (class, arguments), the other plain attributes, the simulation state
    (``mj_getState`` with ``mjSTATE_INTEGRATION``: time, qpos, qvel, act, warmstart, ctrl,
    qfrc/xfrc_applied, eq_active, mocap, userdata) and the model parameters changed at run time
    (``eq_data``, e.g. the weld pose of ``ValveSim.attach``, and the offscreen buffer size), not
    the compiled model; unpickling runs the constructor again, restores the state and runs
    ``mj_forward`` (so the derived quantities are those of the current state). The constructor's
    arguments, a ``customize`` function too, must be picklable. ``copy.deepcopy`` copies the
    compiled model and the whole ``MjData`` (derived quantities included) and makes new views.

    Attributes:
        spec: the UVMS spec.
        scene: the resolved :class:`Scene` (or ``None``).
        model, data: the compiled ``MjModel`` and its simulation ``MjData``.
        current: water current velocity in {I}, m/s (settable, default zero).
    """

    def __init__(
        self,
        spec: UVMSSpec,
        scene: str | Scene | None = "valve_panel",
        timestep: float = 0.002,
        customize: Callable[[mujoco.MjSpec], None] | None = None,
    ):
        if not (np.isfinite(timestep) and timestep > 0):
            raise UserInputError(f"timestep: must be a positive number, got {timestep!r}")
        self.spec = spec
        self.scene = get_scene(scene)
        self.model = build_model(spec, self.scene, timestep, customize)
        self._current = np.zeros(3)
        m, n, p = self.model, spec.n_joints, spec.n_thrusters
        self.n, self.p = n, p

        def _id(obj, name: str) -> int:
            return mujoco.mj_name2id(m, obj, name)

        jveh = _id(mujoco.mjtObj.mjOBJ_JOINT, "vehicle")
        self._vq, self._vd = int(m.jnt_qposadr[jveh]), int(m.jnt_dofadr[jveh])
        joints = [_id(mujoco.mjtObj.mjOBJ_JOINT, f"joint{i + 1}") for i in range(n)]
        self._aq = np.array([m.jnt_qposadr[j] for j in joints], dtype=int)
        self._ad = np.array([m.jnt_dofadr[j] for j in joints], dtype=int)
        self._dofs = np.concatenate([np.arange(self._vd, self._vd + 6), self._ad])  # zeta order
        self._vehicle = _id(mujoco.mjtObj.mjOBJ_BODY, "vehicle")
        self._links = [_id(mujoco.mjtObj.mjOBJ_BODY, f"link{i + 1}") for i in range(n)]
        self._ee = _id(mujoco.mjtObj.mjOBJ_SITE, "ee")
        self._thrusters = np.array([_id(mujoco.mjtObj.mjOBJ_ACTUATOR, f"thruster{k}") for k in range(p)])
        self._motors = np.array([_id(mujoco.mjtObj.mjOBJ_ACTUATOR, f"motor{i + 1}") for i in range(n)])
        # Buoyancy: (body id, displaced volume, CB site id).
        vols = [spec.vehicle.volume, *spec.arm.link_volume]
        self._buoyant = [
            (b, float(vol), _id(mujoco.mjtObj.mjOBJ_SITE, f"cb{k}"))
            for k, (b, vol) in enumerate(zip([self._vehicle, *self._links], vols, strict=True))
        ]
        if spec.arm.chain.has_base:  # the arm's base body, welded to the vehicle
            base = _id(mujoco.mjtObj.mjOBJ_BODY, "arm_base")
            self._buoyant.append((base, float(spec.arm.chain.base_volume), _id(mujoco.mjtObj.mjOBJ_SITE, "cb_base")))
        valve = _id(mujoco.mjtObj.mjOBJ_JOINT, "valve")
        self._valve_q = int(m.jnt_qposadr[valve]) if valve >= 0 else None
        self._bind()
        mujoco.mj_forward(m, self.data)

    def _bind(self) -> None:
        """The MjData objects, the force model and the views of ``self.model`` (built or copied)."""
        m = self.model
        self.data = mujoco.MjData(m)
        self._scratch = mujoco.MjData(m)
        self._hydro = Hydrodynamics(m, self.spec, self._vehicle, self._buoyant)
        # Views into self.data (MjData keeps its buffers for life): no per-step array creation.
        self._views = (
            self.data.xmat[self._vehicle],
            self.data.qvel[self._vd : self._vd + 6],
            self.data.xfrc_applied[self._vehicle],
        )
        self._g_data = mujoco.MjData(m)  # zero-velocity scratch of restoring_now
        self._g_bias = np.zeros(m.nv)

    # ------------------------------------------------------------------------- copy and pickle
    def __new__(cls, *args, **kwargs):
        # The constructor call is the recipe of the model: unpickling runs it again.
        self = super().__new__(cls)
        self._init_call = (args, kwargs)
        return self

    def _own_attrs(self) -> dict[str, Any]:
        """The attributes that are not MuJoCo objects or derived from the compiled model."""
        return {
            k: v
            for k, v in self.__dict__.items()
            if k not in _DERIVED and not isinstance(v, (mujoco.MjModel, mujoco.MjData, Renderer))
        }

    def __getstate__(self) -> dict[str, Any]:
        m, d = self.model, self.data
        mj_state = np.empty(mujoco.mj_stateSize(m, _STATE))
        mujoco.mj_getState(m, d, mj_state, _STATE)
        vis = m.vis.global_
        return {
            "attrs": self._own_attrs(),  # with _init_call, the constructor's (args, kwargs)
            "eq_data": m.eq_data.copy(),  # run-time edits (a weld's pose: ValveSim.attach)
            "offscreen": (int(vis.offwidth), int(vis.offheight)),
            "mj_state": mj_state,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        args, kwargs = state["attrs"]["_init_call"]
        type(self).__init__(self, *args, **kwargs)  # rebuilds the model, the data and the views
        self.__dict__.update(state["attrs"])
        m, d = self.model, self.data
        m.eq_data[:] = state["eq_data"]
        m.vis.global_.offwidth, m.vis.global_.offheight = state["offscreen"]
        mujoco.mj_setState(m, d, state["mj_state"], _STATE)
        mujoco.mj_forward(m, d)

    def __deepcopy__(self, memo: dict) -> MujocoModel:
        # In process the compiled model and the whole MjData are copied (every run-time edit and the
        # derived quantities too); only the views and the scratch data are made anew.
        new = type(self).__new__(type(self))
        memo[id(self)] = new
        new.__dict__.update(copy.deepcopy(self._own_attrs(), memo))
        new.model = copy.deepcopy(self.model)
        new._bind()
        mujoco.mj_copyData(new.data, new.model, self.data)
        return new

    # ----------------------------------------------------------------------------- properties
    @property
    def nu(self) -> int:
        """Number of actuators: p thrusters then n joint motors (the order of ``ctrl``)."""
        return self.model.nu

    @property
    def current(self) -> np.ndarray:
        """Water current velocity in {I}, m/s; the vehicle damping acts on the velocity relative to it."""
        return self._current.copy()

    @current.setter
    def current(self, value) -> None:
        self._current = check_vector(value, 3, "current")

    @property
    def valve_angle(self) -> float | None:
        """The valve hinge angle, rad (``None`` without a scene)."""
        return None if self._valve_q is None else float(self.data.qpos[self._valve_q])

    @property
    def tcm(self) -> np.ndarray:
        """(6, p) generalized force of each thruster at unit ctrl, in zeta coordinates, from MuJoCo's actuator moments.

        Evaluated at the current vehicle pose; in zeta coordinates it is pose independent and should
        equal ``spec.thrusters.tcm`` (the tests check this).
        """
        d = self._scratch
        d.qpos[:] = self.data.qpos
        mujoco.mj_fwdPosition(self.model, d)
        moment = np.zeros((self.model.nu, self.model.nv))
        mujoco.mju_sparse2dense(moment, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind)
        R = d.xmat[self._vehicle].reshape(3, 3)
        cols = np.array([self._to_zeta(moment[k], R)[:6] for k in self._thrusters])
        return cols.T

    # ------------------------------------------------------------------------------- helpers
    def _to_zeta(self, f_mj: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Generalized force in MuJoCo dofs -> zeta coordinates (f[:3] = R^T f_mj[:3])."""
        f = np.asarray(f_mj, float)[self._dofs].copy()
        f[:3] = R.T @ f[:3]
        return f

    def _check_config(self, eta, q) -> tuple[np.ndarray, np.ndarray]:
        return check_vector(eta, 6, "eta"), check_vector(q, self.n, "q")

    def _check_ctrl(self, ctrl) -> np.ndarray:
        return check_vector(ctrl, self.nu, "ctrl")

    def _check_wrench(self, ee_wrench) -> np.ndarray | None:
        return None if ee_wrench is None else check_vector(ee_wrench, 6, "ee_wrench")

    def _write_config(self, d: mujoco.MjData, eta: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Write eta, q into ``d.qpos``; return R_IV."""
        R = rpy_to_matrix(eta[3:6])
        d.qpos[self._vq : self._vq + 3] = eta[:3]
        d.qpos[self._vq + 3 : self._vq + 7] = mat2quat(R)
        d.qpos[self._aq] = q
        return R

    def _at(self, eta, q) -> tuple[mujoco.MjData, np.ndarray]:
        """Scratch data at (eta, q), zero velocity, kinematics and COM quantities computed."""
        eta, q = self._check_config(eta, q)
        d = self._scratch
        d.qpos[:] = self.model.qpos0
        d.qvel[:] = 0.0
        R = self._write_config(d, eta, q)
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        return d, R

    def _apply_forces(self, d: mujoco.MjData, ee_wrench: np.ndarray | None, current: list[float]) -> None:
        """Hydrostatics, vehicle damping and the EE wrench at d's kinematics and velocities.

        Hydrostatics and damping go to ``xfrc_applied`` (:class:`Hydrodynamics`); h_e is the wrench
        the EE exerts ON the environment (statics: tau = g + J^T h_e), so the environment pushes
        back on the EE with -h_e at the EE point, through ``qfrc_applied``.
        """
        self._hydro.apply(d, self._vd, current)
        d.qfrc_applied[:] = 0.0
        if ee_wrench is not None:
            point = d.site_xpos[self._ee].copy()
            mujoco.mj_applyFT(self.model, d, -ee_wrench[:3], -ee_wrench[3:], point, self._links[-1], d.qfrc_applied)

    def _forward(self, ctrl, ee_wrench) -> None:
        """Set ctrl, apply the external forces at the current state and run mj_forward on ``data``."""
        ee = self._check_wrench(ee_wrench)
        if ctrl is not None:
            self.data.ctrl[:] = self._check_ctrl(ctrl)
        m, d = self.model, self.data
        mujoco.mj_fwdPosition(m, d)
        self._apply_forces(d, ee, self._current.tolist())
        mujoco.mj_forward(m, d)

    # ------------------------------------------------------------------------------ public API
    def set_state(self, eta, q, zeta=None) -> None:
        """Set the simulation state from library coordinates (zeta = 0 when omitted) and run mj_forward."""
        eta, q = self._check_config(eta, q)
        zeta = np.zeros(6 + self.n) if zeta is None else check_vector(zeta, 6 + self.n, "zeta")
        d = self.data
        R = self._write_config(d, eta, q)
        d.qvel[self._vd : self._vd + 3] = R @ zeta[:3]
        d.qvel[self._vd + 3 : self._vd + 6] = zeta[3:6]
        d.qvel[self._ad] = zeta[6:]
        mujoco.mj_forward(self.model, d)

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The simulation state as (eta, q, zeta)."""
        d = self.data
        flat = np.zeros(9)
        quat = d.qpos[self._vq + 3 : self._vq + 7].copy()
        mujoco.mju_quat2Mat(flat, quat / np.linalg.norm(quat))
        R = flat.reshape(3, 3)
        eta = np.concatenate([d.qpos[self._vq : self._vq + 3], matrix_to_rpy(R)])
        qvel = d.qvel
        zeta = np.concatenate([R.T @ qvel[self._vd : self._vd + 3], qvel[self._vd + 3 : self._vd + 6], qvel[self._ad]])
        return eta, d.qpos[self._aq].copy(), zeta

    def fk(self, eta, q) -> tuple[np.ndarray, np.ndarray]:
        """EE position (3,) and rotation R_IE (3, 3) in {I}."""
        d, _ = self._at(eta, q)
        return d.site_xpos[self._ee].copy(), d.site_xmat[self._ee].reshape(3, 3).copy()

    def jacobian(self, eta, q) -> np.ndarray:
        """(6, 6+n) geometric Jacobian: zeta -> [EE linear velocity in {I}; EE angular velocity in {I}]."""
        d, R = self._at(eta, q)
        jacp, jacr = np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, d, jacp, jacr, self._ee)
        J = np.vstack([jacp, jacr])[:, self._dofs]
        J[:, :3] = J[:, :3] @ R  # qvel[:3] = R v1
        return J

    def restoring(self, eta, q) -> np.ndarray:
        """(6+n,) restoring vector g(eta2, q) in zeta coordinates, as on the left of M zdot + ... + g = tau.

        It is MuJoCo's gravity (``qfrc_bias`` at zero velocity) minus the generalized buoyancy forces.
        """
        d, R = self._at(eta, q)
        d.ctrl[:] = 0.0
        d.qfrc_applied[:] = 0.0
        mujoco.mj_fwdVelocity(self.model, d)  # qfrc_bias (RNE at qvel = 0: gravity only)
        return self._to_zeta(d.qfrc_bias - self._hydro.buoyancy_qfrc(d), R)

    def generalized_forces(self, ctrl=None, ee_wrench=None) -> np.ndarray:
        """(6+n,) every generalized force at the current state except inertia, in zeta coordinates.

        Actuators + buoyancy + damping + EE wrench + joint damping + constraints - MuJoCo bias
        (gravity and Coriolis). At zero velocity, ``M_zeta zeta_dot`` equals this. ``ctrl`` (if given)
        is written to ``data.ctrl``.
        """
        self._forward(ctrl, ee_wrench)
        d = self.data
        return self._to_zeta(d.qfrc_smooth + d.qfrc_constraint, d.xmat[self._vehicle].reshape(3, 3))

    def accelerations(self, ctrl, ee_wrench=None) -> np.ndarray:
        """(6+n,) zeta-dot at the current state under ``ctrl`` (p thrusts, then n joint torques) and h_e.

        MuJoCo's free-joint qacc[:3] is the world-frame acceleration of the {V} origin, a = d/dt (R v1)
        = R (v2 x v1 + dv1/dt), so dv1/dt = R^T a - v2 x v1.
        """
        self._forward(self._check_ctrl(ctrl), ee_wrench)
        d = self.data
        R = d.xmat[self._vehicle].reshape(3, 3)
        qacc, qvel = d.qacc[self._dofs].copy(), d.qvel[self._dofs]
        v1, v2 = R.T @ qvel[:3], qvel[3:6]
        qacc[:3] = R.T @ qacc[:3] - np.cross(v2, v1)
        return qacc

    def step(self, ctrl, ee_wrench=None, n_steps: int = 1) -> None:
        """Advance ``n_steps`` physics steps, applying hydrostatics, damping and h_e at each step's state."""
        ctrl = self._check_ctrl(ctrl)
        ee = self._check_wrench(ee_wrench)
        if int(n_steps) != n_steps or n_steps < 0:
            raise UserInputError(f"n_steps: expected a non-negative integer, got {n_steps!r}")
        if ee is None:
            self.advance(ctrl, int(n_steps))
            return
        m, d = self.model, self.data
        d.ctrl[:] = ctrl
        current = self._current.tolist()
        for _ in range(int(n_steps)):
            mujoco.mj_step1(m, d)  # kinematics and velocities of the current state
            self._apply_forces(d, ee, current)
            mujoco.mj_step2(m, d)

    def advance(self, ctrl: np.ndarray, n_steps: int) -> None:
        """``n_steps`` physics steps under ``ctrl`` (already validated) without an EE wrench: the fast path.

        Per step only the vehicle's force row (and offset link CBs) is rewritten; everything else
        MuJoCo keeps between steps.
        """
        m, d, hydro = self.model, self.data, self._hydro
        d.ctrl[:] = ctrl
        d.qfrc_applied[:] = 0.0
        d.xfrc_applied[:] = hydro.xfrc_const
        current = self._current.tolist()
        xmat, qvel, row = self._views
        step1, step2, wrench = mujoco.mj_step1, mujoco.mj_step2, hydro.vehicle_wrench
        others = hydro.apply_offset_links if hydro.offset_links else None
        for _ in range(n_steps):
            step1(m, d)
            if others is not None:
                others(d)
            row[:] = wrench(xmat.tolist(), qvel.tolist(), current)
            step2(m, d)

    def set_current_unchecked(self, value: np.ndarray) -> None:
        """Set the water current (3,) m/s in {I} without validation (an env's per-step update)."""
        self._current = value

    def restoring_now(self) -> tuple[np.ndarray, np.ndarray]:
        """(g, R_IV): :meth:`restoring` at the simulation's current configuration, and the vehicle rotation.

        Computed on a private zero-velocity scratch ``MjData`` without converting to (eta, q) and back.
        """
        m, s = self.model, self._g_data
        s.qpos[:] = self.data.qpos
        mujoco.mj_kinematics(m, s)
        mujoco.mj_comPos(m, s)
        mujoco.mj_rne(m, s, 0, self._g_bias)  # qvel = 0 in this scratch: gravity only
        R = s.xmat[self._vehicle].reshape(3, 3).copy()
        return self._to_zeta(self._g_bias - self._hydro.buoyancy_qfrc(s), R), R

    def render(self, width: int = 640, height: int = 480, camera: str = "overview") -> np.ndarray:
        """An RGB image (height, width, 3) uint8 of the current state from a named camera.

        Opens and closes a :class:`Renderer` per call; for many frames keep one ``Renderer``.
        Needs an OpenGL backend: on a headless machine set ``MUJOCO_GL=osmesa`` (or ``egl``) before
        importing mujoco.
        """
        with Renderer(self.model, CameraConfig(camera, width, height)) as renderer:
            return renderer.render(self.data)
