"""MuJoCo model of the UVMS: dynamics, hydrostatics and rendering built from one :class:`UVMSSpec`.

The model is built in memory with :class:`mujoco.MjSpec` (no XML with numbers in it), so the
MuJoCo, CasADi and Pinocchio models can never disagree about the vehicle.

Frames and coordinates (as in the README):

* The MuJoCo world frame is {I} (NED, z down); gravity is ``[0, 0, +g]``. No other frame
  conversion takes place.
* Body ``vehicle`` (free joint) has frame {V}; body ``link{i}`` is DH frame {i-1} turned by
  ``q_i`` about its z axis; site ``ee`` is {E}.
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

from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from ..geometry import dh_transform, ee_transform, link_offset, matrix_to_rpy, mount_transform, rot_z, rpy_to_matrix
from ..scene import Scene, get_scene
from ..spec import UVMSSpec
from ._checks import check_vector

__all__ = ["build_mjspec", "build_model", "MujocoModel"]

# Contact bits: robot geoms have contype ROBOT and conaffinity SCENE, scene geoms the reverse, so
# robot-robot and scene-scene pairs never collide (contact needs contype_a & conaffinity_b != 0 or
# the other way round) while robot-scene pairs do. Visual-only geoms have both set to 0.
_ROBOT_BIT = 2
_SCENE_BIT = 1

_YELLOW = [0.98, 0.78, 0.10, 1.0]
_ORANGE = [0.90, 0.35, 0.08, 1.0]
_DARK = [0.15, 0.16, 0.18, 1.0]
_STEEL = [0.62, 0.65, 0.70, 1.0]
_JOINT_GREY = [0.30, 0.32, 0.36, 1.0]
_GRIPPER = [0.20, 0.22, 0.25, 1.0]
_PANEL = [0.45, 0.52, 0.56, 1.0]
_VALVE_RED = [0.85, 0.10, 0.10, 1.0]
_CB_SITE = [0.1, 0.5, 1.0, 0.6]


def _quat(R: np.ndarray) -> np.ndarray:
    """MuJoCo quaternion [w x y z] of a rotation matrix."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=float).reshape(9))
    return quat


def _set_pose(element, T: np.ndarray) -> None:
    """Place a spec element (body, site, geom) at the homogeneous transform T in its parent."""
    element.pos = T[:3, 3].copy()
    element.quat = _quat(T[:3, :3])


def _rz_transform(theta: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot_z(theta)
    return T


def _cylinder_inertia(mass: float, radius: float, offset: np.ndarray) -> np.ndarray:
    """Full inertia [ixx iyy izz ixy ixz iyz] about the CG of a solid cylinder along ``offset``.

    A link of (nearly) zero length gets the inertia of a solid sphere of the link radius so that
    the body stays physical.
    """
    length = float(np.linalg.norm(offset))
    if length < 1e-9:
        inertia = 0.4 * mass * radius**2 * np.eye(3)
    else:
        u = offset / length
        i_axis = 0.5 * mass * radius**2
        i_perp = mass * (3.0 * radius**2 + length**2) / 12.0
        inertia = i_perp * (np.eye(3) - np.outer(u, u)) + i_axis * np.outer(u, u)
    return np.array([inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]])


def _add_geom(body, name: str | None = None, *, collide: bool = False, scene: bool = False, **kwargs):
    """Add a geom that never carries mass (inertia is explicit everywhere) with the right contact bits."""
    geom = body.add_geom(**kwargs)
    if name is not None:
        geom.name = name
    geom.mass = 0.0
    geom.density = 0.0
    if collide:
        geom.contype, geom.conaffinity = (_SCENE_BIT, _ROBOT_BIT) if scene else (_ROBOT_BIT, _SCENE_BIT)
    else:
        geom.contype, geom.conaffinity = 0, 0
    return geom


def _camera(worldbody, name: str, pos: Sequence[float], target: Sequence[float], fovy: float = 45.0) -> None:
    """A fixed camera at ``pos`` looking at ``target`` with image "up" = world -z (NED up).

    The orientation is given as explicit xyaxes: x (image right) = forward x up, y (image up) =
    z_cam x x_cam, where the camera looks along its -z axis.
    """
    pos, target = np.asarray(pos, float), np.asarray(target, float)
    forward = (target - pos) / np.linalg.norm(target - pos)
    up = np.array([0.0, 0.0, -1.0])
    x_axis = np.cross(forward, up)
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(-forward, x_axis)
    cam = worldbody.add_camera(name=name, pos=pos.tolist())
    cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    cam.alt.xyaxes = np.concatenate([x_axis, y_axis]).tolist()
    cam.fovy = fovy


def _add_vehicle_visuals(vehicle, spec: UVMSSpec) -> None:
    """Girona500 look: two upper (buoyant) and one lower (heavy) torpedo hull plus a frame and thrusters."""
    lo, hi = spec.vehicle.hull_min, spec.vehicle.hull_max
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    radius = min(0.15, 0.3 * half[1], 0.3 * half[2])
    half_len = 0.5 * min(1.5, 2.0 * half[0])
    y_off = min(0.3, half[1] - radius)
    z_off = max(half[2] - radius - 0.05, radius)
    hulls = {
        "hull_port": ([centre[0], centre[1] - y_off, centre[2] - z_off], _YELLOW),
        "hull_starboard": ([centre[0], centre[1] + y_off, centre[2] - z_off], _YELLOW),
        "hull_lower": ([centre[0], centre[1], centre[2] + z_off], _ORANGE),
    }
    for name, (c, rgba) in hulls.items():
        # A capsule of total length 2 * half_len: the rounded ends look like torpedo noses.
        a, b = c[0] - (half_len - radius), c[0] + (half_len - radius)
        _add_geom(
            vehicle,
            name,
            collide=True,
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[a, c[1], c[2], b, c[1], c[2]],
            size=[radius, 0, 0],
            rgba=rgba,
        )
    # Frame: two vertical plates joining the hulls, and a keel bar between the upper hulls.
    plate_h = z_off
    for k, x in enumerate((centre[0] - 0.45 * half_len, centre[0] + 0.45 * half_len)):
        _add_geom(
            vehicle,
            f"frame{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[x, centre[1], centre[2]],
            size=[0.02, y_off, plate_h],
            rgba=_DARK,
        )
    _add_geom(
        vehicle,
        "frame_top",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[centre[0], centre[1], centre[2] - z_off],
        size=[0.45 * half_len, y_off, 0.015],
        rgba=_DARK,
    )
    t = spec.thrusters
    if t.positions is not None:
        for k, (p, d) in enumerate(zip(t.positions, t.directions, strict=True)):
            _add_geom(
                vehicle,
                f"thruster{k}_visual",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                fromto=np.concatenate([p - 0.07 * d, p + 0.07 * d]).tolist(),
                size=[0.055, 0, 0],
                rgba=_DARK,
            )


def _add_gripper(body, T_nE: np.ndarray) -> None:
    """A small two-finger gripper around the EE point, fingers along the EE x axis (the approach)."""

    def at(offset) -> np.ndarray:
        T = T_nE.copy()
        T[:3, 3] = T_nE[:3, 3] + T_nE[:3, :3] @ np.asarray(offset, float)
        return T

    palm = _add_geom(
        body, "gripper_palm", collide=True, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.015, 0.045, 0.025], rgba=_GRIPPER
    )
    _set_pose(palm, at([-0.01, 0.0, 0.0]))
    for side, y in (("left", 0.033), ("right", -0.033)):
        finger = _add_geom(
            body,
            f"gripper_{side}",
            collide=True,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.035, 0.007, 0.015],
            rgba=_GRIPPER,
        )
        _set_pose(finger, at([0.04, y, 0.0]))


def _add_scene(ms: mujoco.MjSpec, scene: Scene) -> None:
    """Valve panel (plane x = panel_x facing -x), seabed (z = seabed_z, facing up = -z) and the T-bar valve."""
    world = ms.worldbody
    tex = ms.add_texture(name="sand", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER)
    tex.width, tex.height = 256, 256
    tex.rgb1, tex.rgb2 = [0.76, 0.68, 0.50], [0.66, 0.58, 0.42]
    sand = ms.add_material(name="sand")
    sand.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "sand"
    sand.texrepeat = [8, 8]
    sand.reflectance = 0.05

    thickness = 0.1
    hs = scene.panel_half_size
    _add_geom(
        world,
        "panel",
        collide=True,
        scene=True,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[scene.panel_x + 0.5 * thickness, 0.0, 0.0],
        size=[0.5 * thickness, hs, hs],
        rgba=_PANEL,
    )
    if scene.seabed_z > hs:  # two legs holding the panel on the seabed (visual only)
        leg_half = 0.5 * (scene.seabed_z - hs)
        for k, y in enumerate((-0.8 * hs, 0.8 * hs)):
            _add_geom(
                world,
                f"panel_leg{k}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=[scene.panel_x + 0.5 * thickness, y, hs + leg_half],
                size=[0.5 * thickness, 0.06, leg_half],
                rgba=_DARK,
            )
    # A MuJoCo plane's solid side is below its local +z normal; turn it over (pi about x) so the
    # normal points to world -z, i.e. up into the water in NED.
    seabed = _add_geom(
        world,
        "seabed",
        collide=True,
        scene=True,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        pos=[-3.0, 0.0, scene.seabed_z],
        size=[8.0, 8.0, 0.5],
    )
    seabed.quat = [0.0, 1.0, 0.0, 0.0]
    seabed.material = "sand"

    valve = world.add_body(name="valve", pos=[0.0, 0.0, 0.0])
    # Small explicit inertia with the CG on the hinge axis: gravity exerts no torque on the valve.
    valve.explicitinertial = True
    valve.mass = 0.5
    valve.ipos = [0.5 * scene.panel_x, 0.0, 0.0]
    valve.inertia = [2e-3, 2e-3, 2e-3]
    valve.add_joint(
        name="valve",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[1.0, 0.0, 0.0],
        pos=[0.0, 0.0, 0.0],
        frictionloss=scene.valve_friction,
        damping=scene.valve_damping,
    )
    _add_geom(
        valve,
        "valve_stem",
        collide=True,
        scene=True,
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        fromto=[0.0, 0.0, 0.0, scene.panel_x, 0.0, 0.0],
        size=[scene.valve_stem_radius, 0, 0],
        rgba=_STEEL,
    )
    L = scene.valve_bar_half_length
    _add_geom(
        valve,
        "valve_bar",
        collide=True,
        scene=True,
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[0.0, -L, 0.0, 0.0, L, 0.0],
        size=[scene.valve_bar_radius, 0, 0],
        rgba=_VALVE_RED,
    )


def build_mjspec(spec: UVMSSpec, scene: str | Scene | None = "valve_panel") -> mujoco.MjSpec:
    """Build the MuJoCo description of the UVMS (and optionally the valve-panel scene) in memory.

    The added mass is *not* in the returned spec: MuJoCo's joint armature is one number per joint,
    while the vehicle needs it on the three translational free-joint dofs only. Use
    :func:`build_model` (or :class:`MujocoModel`) to get a compiled model that has it.

    Args:
        spec: the UVMS.
        scene: ``"valve_panel"``, a :class:`Scene`, or ``None`` for open water (no panel, seabed, valve).
    """
    scn = get_scene(scene)
    v, arm, thr = spec.vehicle, spec.arm, spec.thrusters
    ms = mujoco.MjSpec()
    ms.modelname = f"uvms_{spec.name}"
    ms.compiler.degree = False
    # Every body carries an explicit inertial; geoms are visual/collision shapes only.
    ms.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    ms.compiler.alignfree = False  # keep the free joint at the {V} origin (not at the CG frame)
    ms.option.gravity = [0.0, 0.0, spec.fluid.g]  # NED: gravity points along +z
    ms.option.timestep = 0.002
    ms.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    ms.visual.global_.offwidth = 1920
    ms.visual.global_.offheight = 1080
    ms.visual.headlight.ambient = [0.35, 0.35, 0.38]
    ms.visual.headlight.diffuse = [0.45, 0.45, 0.45]
    ms.visual.rgba.haze = [0.05, 0.25, 0.40, 1.0]

    # Water-coloured sky: lighter towards the surface (world -z in NED).
    sky = ms.add_texture(
        name="water", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT
    )
    sky.width, sky.height = 512, 3072
    sky.rgb1, sky.rgb2 = [0.02, 0.12, 0.22], [0.25, 0.55, 0.75]

    world = ms.worldbody
    world.add_light(name="sun", pos=[-2.0, 0.0, -8.0], dir=[0.2, 0.0, 1.0], diffuse=[0.7, 0.7, 0.7])

    # --- vehicle ------------------------------------------------------------------------------
    vehicle = world.add_body(name="vehicle")
    vehicle.add_freejoint(name="vehicle")
    vehicle.explicitinertial = True
    vehicle.mass = v.mass
    vehicle.ipos = v.cg.copy()
    vehicle.inertia = v.inertia.copy()
    vehicle.add_site(name="cb0", pos=v.cb.copy(), size=[0.03, 0, 0], rgba=_CB_SITE, group=4)
    _add_vehicle_visuals(vehicle, spec)

    # Thrusters: site-based motors, so that their generalized forces are [d; r x d] (or the TCM column).
    for k in range(thr.count):
        if thr.positions is not None:
            vehicle.add_site(name=f"thruster{k}", pos=thr.positions[k].copy(), size=[0.02, 0, 0], group=4)
            gear = np.concatenate([thr.directions[k], np.zeros(3)])
        else:
            vehicle.add_site(name=f"thruster{k}", pos=[0.0, 0.0, 0.0], size=[0.02, 0, 0], group=4)
            gear = thr.tcm[:, k].copy()
        ms.add_actuator(
            name=f"thruster{k}",
            trntype=mujoco.mjtTrn.mjTRN_SITE,
            target=f"thruster{k}",
            gear=gear.tolist(),
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            ctrlrange=[thr.u_min[k], thr.u_max[k]],
        )

    # --- arm ----------------------------------------------------------------------------------
    n = arm.n
    parent, T_parent = vehicle, mount_transform(spec)
    for i in range(n):
        d, theta0, a, alpha = arm.dh[i]
        link = parent.add_body(name=f"link{i + 1}")
        _set_pose(link, T_parent @ _rz_transform(theta0))
        link.add_joint(
            name=f"joint{i + 1}",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0.0, 0.0, 1.0],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            range=[arm.joint_lower[i], arm.joint_upper[i]],
            damping=arm.joint_damping[i],
        )
        offset = link_offset(spec, i)
        link.explicitinertial = True
        link.mass = arm.link_mass[i]
        link.ipos = arm.cg_fraction[i] * offset
        link.fullinertia = _cylinder_inertia(arm.link_mass[i], arm.link_radius[i], offset)
        link.add_site(name=f"cb{i + 1}", pos=arm.cb_fraction[i] * offset, size=[0.02, 0, 0], rgba=_CB_SITE, group=4)
        r = arm.link_radius[i]
        last = i == n - 1
        _add_geom(
            link,
            f"joint{i + 1}_housing",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            pos=[0.0, 0.0, 0.0],
            size=[1.15 * r, 1.1 * r, 0],
            rgba=_JOINT_GREY,
        )
        if np.linalg.norm(offset) > 1e-6:
            _add_geom(
                link,
                f"link{i + 1}",
                collide=last,
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=[0.0, 0.0, 0.0, *offset.tolist()],
                size=[r, 0, 0],
                rgba=_STEEL,
            )
        else:
            _add_geom(
                link, f"link{i + 1}", collide=last, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0, 0], rgba=_STEEL
            )
        ms.add_actuator(
            name=f"motor{i + 1}",
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            target=f"joint{i + 1}",
            gear=[1.0, 0, 0, 0, 0, 0],
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            ctrlrange=[-arm.torque_limits[i], arm.torque_limits[i]],
        )
        T_next = dh_transform(d, 0.0, a, alpha)
        if last:
            T_nE = T_next @ ee_transform(spec)
            ee = link.add_site(name="ee", size=[0.015, 0, 0], rgba=[0.1, 0.9, 0.2, 1.0])
            _set_pose(ee, T_nE)
            _add_gripper(link, T_nE)
        else:
            parent, T_parent = link, T_next  # the next body composes its own Rz(theta_offset)

    if scn is not None:
        _add_scene(ms, scn)
        _camera(world, "side", pos=[-1.0, 5.0, -0.2], target=[-1.0, 0.0, 0.2])
        _camera(world, "overview", pos=[-4.2, 3.6, -2.6], target=[-0.9, 0.0, 0.3])
        # The whole approach region of the thesis case studies (start poses near x = -4.5, |y| <= 3).
        _camera(world, "wide", pos=[-7.5, 7.5, -4.5], target=[-2.4, 0.0, 0.4], fovy=50.0)
    else:
        _camera(world, "side", pos=[0.0, 5.0, -0.2], target=[0.0, 0.0, 0.2])
        _camera(world, "overview", pos=[-3.0, 3.6, -2.6], target=[0.3, 0.0, 0.3])
        _camera(world, "wide", pos=[-5.0, 7.5, -4.5], target=[0.0, 0.0, 0.4], fovy=50.0)
    return ms


def _set_added_mass(model: mujoco.MjModel, spec: UVMSSpec) -> None:
    """Put the isotropic translational added mass on the free joint's translational dofs.

    This is exact: with M_A = diag(a, a, a, 0, 0, 0) the added kinetic energy is
    0.5 a |v1|^2 = 0.5 a |R_IV v1|^2 = 0.5 a |qvel[:3]|^2, because a rotation preserves length.
    MuJoCo's armature adds exactly 0.5 a |qvel[:3]|^2 with a constant (pose-independent) mass matrix
    term, so the added-mass Coriolis terms of the body-frame formulation come out of MuJoCo's own
    world-frame linear coordinates (and the added mass has no weight, as it should).
    """
    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "vehicle")
    adr = model.jnt_dofadr[jid]
    model.dof_armature[adr : adr + 3] = spec.vehicle.added_mass[0]
    model.dof_armature[adr + 3 : adr + 6] = 0.0


def build_model(
    spec: UVMSSpec,
    scene: str | Scene | None = "valve_panel",
    timestep: float = 0.002,
    customize: Callable[[mujoco.MjSpec], None] | None = None,
) -> mujoco.MjModel:
    """Compile :func:`build_mjspec` and add the added mass (which MjSpec cannot express per dof).

    ``customize`` may edit the MjSpec before it is compiled (e.g. add an equality constraint).
    """
    ms = build_mjspec(spec, scene)
    ms.option.timestep = timestep
    if customize is not None:
        customize(ms)
    model = ms.compile()
    _set_added_mass(model, spec)
    return model


class MujocoModel:
    """The UVMS in MuJoCo with hydrostatics, hydrodynamic damping, a water current and an EE wrench.

    All inputs and outputs use the library's coordinates (``eta``, ``q``, ``zeta``; see the module
    docstring). ``data`` is the simulation state advanced by :meth:`step`; the kinematic queries
    (:meth:`fk`, :meth:`jacobian`, :meth:`restoring`, :attr:`tcm`) run on a private scratch
    ``MjData`` and never disturb it. The model owns ``data.qfrc_applied``: it is overwritten with
    the hydrostatic, damping and EE-wrench forces before every step.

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
            raise ValueError(f"timestep: must be a positive number, got {timestep!r}")
        self.spec = spec
        self.scene = get_scene(scene)
        self.model = build_model(spec, self.scene, timestep, customize)
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)
        self._current = np.zeros(3)
        self._current_list = [0.0, 0.0, 0.0]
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
        valve = _id(mujoco.mjtObj.mjOBJ_JOINT, "valve")
        self._valve_q = int(m.jnt_qposadr[valve]) if valve >= 0 else None
        self._init_applied_forces()
        mujoco.mj_forward(m, self.data)

    def _init_applied_forces(self) -> None:
        """Constant parts of the hydrostatic and damping forces, applied as ``xfrc_applied`` at each CoM."""
        m, spec = self.model, self.spec
        rho_g = spec.fluid.rho * spec.fluid.g
        self._xfrc_const = np.zeros((m.nbody, 6))
        self._offset_links: list[tuple[int, np.ndarray, float]] = []  # (body, CB - CoM in the body frame, B)
        for body, volume, site in self._buoyant:
            lever = m.site_pos[site] - m.body_ipos[body]  # CB relative to the CoM, body frame
            if body != self._vehicle:
                self._xfrc_const[body, 2] = -rho_g * volume  # upward in NED; the vehicle row is per step
                if np.abs(lever).max() > 1e-12:
                    self._offset_links.append((body, lever.copy(), rho_g * volume))
        v = spec.vehicle
        self._d_lin_list, self._d_quad_list = v.linear_damping.tolist(), v.quadratic_damping.tolist()
        cg = m.body_ipos[self._vehicle]
        self._cg_list, self._cg_offset = cg.tolist(), bool(np.abs(cg).max() > 1e-12)
        self._cb_lever = (m.site_pos[self._buoyant[0][2]] - cg).tolist()  # vehicle CB relative to its CoM, {V}
        self._buoyancy_vehicle = rho_g * spec.vehicle.volume
        # Views into self.data (MjData keeps its buffers for life): no per-step array creation.
        self._views = (
            self.data.xmat[self._vehicle],
            self.data.qvel[self._vd : self._vd + 6],
            self.data.xfrc_applied[self._vehicle],
        )
        self._g_data = mujoco.MjData(m)  # zero-velocity scratch of restoring_now
        self._g_bias = np.zeros(m.nv)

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
        d.qpos[self._vq + 3 : self._vq + 7] = _quat(R)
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

    def _buoyancy_qfrc(self, d: mujoco.MjData) -> np.ndarray:
        """Generalized (MuJoCo) force of buoyancy -rho V g_I at every CB, at d's kinematics."""
        qfrc = np.zeros(self.model.nv)
        rho_g = self.spec.fluid.rho * self.spec.fluid.g
        for body, vol, site in self._buoyant:
            force = np.array([0.0, 0.0, -rho_g * vol])  # upward in NED
            mujoco.mj_applyFT(self.model, d, force, np.zeros(3), d.site_xpos[site].copy(), body, qfrc)
        return qfrc

    def _apply_offset_links(self, d: mujoco.MjData) -> None:
        """Buoyancy torques of the arm links whose CB is not at their CoM (none for the default spec)."""
        for body, lever, buoyancy in self._offset_links:
            r = d.xmat[body].reshape(3, 3) @ lever  # CB - CoM in {I}; torque r x [0, 0, -B]
            d.xfrc_applied[body, 3] = -buoyancy * r[1]
            d.xfrc_applied[body, 4] = buoyancy * r[0]

    def _vehicle_wrench(self, xmat: list[float], qvel: list[float]) -> tuple[float, ...]:
        """The vehicle's xfrc_applied row (force, torque at its CoM, {I}): buoyancy at the CB plus damping.

        Damping acts on the velocity relative to the current (thesis eq. 2.27 with nu_r). Python
        floats: for 3-vectors several times faster than numpy calls, and this runs every physics step.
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

    def _apply_forces(self, d: mujoco.MjData, ee_wrench: np.ndarray | None) -> None:
        """Hydrostatics, vehicle damping and the EE wrench at d's kinematics and velocities.

        Hydrostatics and damping go to ``xfrc_applied`` (the links' buoyancy rows are constant);
        h_e is the wrench the EE exerts ON the environment (statics: tau = g + J^T h_e), so the
        environment pushes back on the EE with -h_e at the EE point, through ``qfrc_applied``.
        """
        d.xfrc_applied[:] = self._xfrc_const
        if self._offset_links:
            self._apply_offset_links(d)
        veh, vd = self._vehicle, self._vd
        d.xfrc_applied[veh] = self._vehicle_wrench(d.xmat[veh].tolist(), d.qvel[vd : vd + 6].tolist())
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
        self._current_list = self._current.tolist()
        mujoco.mj_fwdPosition(m, d)
        self._apply_forces(d, ee)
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
        R = np.zeros(9)
        quat = d.qpos[self._vq + 3 : self._vq + 7].copy()
        mujoco.mju_quat2Mat(R, quat / np.linalg.norm(quat))
        R = R.reshape(3, 3)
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
        return self._to_zeta(d.qfrc_bias - self._buoyancy_qfrc(d), R)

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
            raise ValueError(f"n_steps: expected a non-negative integer, got {n_steps!r}")
        if ee is None:
            self.advance(ctrl, int(n_steps))
            return
        m, d = self.model, self.data
        d.ctrl[:] = ctrl
        self._current_list = self._current.tolist()
        for _ in range(int(n_steps)):
            mujoco.mj_step1(m, d)  # kinematics and velocities of the current state
            self._apply_forces(d, ee)
            mujoco.mj_step2(m, d)

    def advance(self, ctrl: np.ndarray, n_steps: int) -> None:
        """``n_steps`` physics steps under ``ctrl`` (already validated) without an EE wrench: the fast path.

        Per step only the vehicle's force row (and offset link CBs) is rewritten; everything else
        MuJoCo keeps between steps.
        """
        m, d = self.model, self.data
        d.ctrl[:] = ctrl
        d.qfrc_applied[:] = 0.0
        d.xfrc_applied[:] = self._xfrc_const
        self._current_list = self._current.tolist()
        xmat, qvel, row = self._views
        step1, step2, wrench = mujoco.mj_step1, mujoco.mj_step2, self._vehicle_wrench
        others = self._apply_offset_links if self._offset_links else None
        for _ in range(n_steps):
            step1(m, d)
            if others is not None:
                others(d)
            row[:] = wrench(xmat.tolist(), qvel.tolist())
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
        return self._to_zeta(self._g_bias - self._buoyancy_qfrc(s), R), R

    def render(self, width: int = 640, height: int = 480, camera: str = "overview") -> np.ndarray:
        """An RGB image (height, width, 3) uint8 of the current state from a named camera.

        Needs an OpenGL backend: on a headless machine set ``MUJOCO_GL=osmesa`` (or ``egl``) before
        importing mujoco.
        """
        if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise ValueError(f"camera: unknown camera '{camera}'")
        width, height = int(width), int(height)
        if width <= 0 or height <= 0:
            raise ValueError(f"width, height: must be positive, got {width} x {height}")
        vis = self.model.vis.global_
        vis.offwidth, vis.offheight = max(vis.offwidth, width), max(vis.offheight, height)
        d = self._scratch
        d.qpos[:], d.qvel[:] = self.data.qpos, self.data.qvel
        mujoco.mj_fwdPosition(self.model, d)  # kinematics of the current qpos (mj_step leaves them stale)
        renderer = mujoco.Renderer(self.model, height=height, width=width)
        try:
            renderer.update_scene(d, camera=camera)
            return renderer.render().copy()
        finally:
            # Close explicitly: an OSMesa context left to the garbage collector at exit prints a traceback.
            renderer.close()
