"""MjSpec building: the UVMS, its visuals and the valve-panel scene as one in-memory MuJoCo description.

One subsystem: turning a :class:`UVMSSpec` (and a :class:`Scene`) into a :class:`mujoco.MjSpec` and a
compiled :class:`mujoco.MjModel`. Bodies, joints, explicit inertials, thruster and motor
actuators, the CB sites, contact bits, the visual geometry (Girona500 hulls, frame, thrusters,
gripper), the scene (panel, seabed, T-bar valve), lights, the water-coloured sky and the named
cameras ``side``, ``overview`` and ``wide``. No XML with numbers in it: the MuJoCo, CasADi and
Pinocchio models can never disagree about the vehicle.

The forces MuJoCo does not model (buoyancy, damping) are :mod:`.hydrodynamics`; the added mass is
put on the compiled model by :func:`.hydrodynamics.set_added_mass` inside :func:`build_model`.
Frames are those of :mod:`.mujoco_model`: the world is {I} (NED, gravity ``[0, 0, +g]``), body
``vehicle`` is {V}, body ``link{i}`` is frame {i-1} turned by ``q_i`` about joint i's axis (a DH
frame, or the URDF link's frame), body ``arm_base`` (only when the arm has a base body) is {0}, site
``ee`` is {E}.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from ..geometry import axis_rotation, dh_transform, ee_transform, link_offset, mount_transform, transform
from ..scene import Scene, get_scene
from ..spec import UVMSSpec
from .hydrodynamics import set_added_mass

__all__ = ["build_mjspec", "build_model", "mat2quat"]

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


def mat2quat(R: np.ndarray) -> np.ndarray:
    """MuJoCo quaternion [w x y z] of a rotation matrix."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=float).reshape(9))
    return quat


def _set_pose(element, T: np.ndarray) -> None:
    """Place a spec element (body, site, geom) at the homogeneous transform T in its parent."""
    element.pos = T[:3, 3].copy()
    element.quat = mat2quat(T[:3, :3])


def _turn_transform(axis: np.ndarray, theta: float) -> np.ndarray:
    """A turn by the constant ``theta`` about a joint axis, as a 4x4 transform."""
    return transform(axis_rotation(axis, theta), [0.0, 0.0, 0.0])


def _inertia6(inertia: np.ndarray) -> np.ndarray:
    """MuJoCo's fullinertia [ixx iyy izz ixy ixz iyz] of a symmetric 3x3 matrix."""
    return np.array([inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]])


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
    p, aim = np.asarray(pos, float), np.asarray(target, float)
    forward = (aim - p) / np.linalg.norm(aim - p)
    up = np.array([0.0, 0.0, -1.0])
    x_axis = np.cross(forward, up)
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(-forward, x_axis)
    cam = worldbody.add_camera(name=name, pos=p.tolist())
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
    if t.positions is not None and t.directions is not None:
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
    if v.is_diagonal("inertia_tensor"):
        vehicle.inertia = v.inertia.copy()
    else:  # products of inertia
        vehicle.fullinertia = _inertia6(v.inertia_tensor)
    vehicle.add_site(name="cb0", pos=v.cb.copy(), size=[0.03, 0, 0], rgba=_CB_SITE, group=4)
    _add_vehicle_visuals(vehicle, spec)

    # Thrusters: site-based motors, so that their generalized forces are [d; r x d] (or the TCM column).
    for k in range(thr.count):
        if thr.positions is not None and thr.directions is not None:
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
    n, ch = arm.n, arm.chain
    T_mount = mount_transform(spec)
    if ch.has_base:  # the body fixed to the arm base (e.g. a URDF base link), welded to the vehicle
        base = vehicle.add_body(name="arm_base")
        _set_pose(base, T_mount)
        if ch.base_mass > 0:
            base.explicitinertial = True
            base.mass = ch.base_mass
            base.ipos = ch.base_com.copy()
            base.fullinertia = _inertia6(ch.base_inertia + 1e-9 * np.eye(3))  # MuJoCo needs I > 0
        base.add_site(name="cb_base", pos=ch.base_cob.copy(), size=[0.02, 0, 0], rgba=_CB_SITE, group=4)
    parent, T_parent = vehicle, T_mount if ch.dh is not None else T_mount @ ch.origin0
    for i in range(n):
        link = parent.add_body(name=f"link{i + 1}")
        _set_pose(link, T_parent @ _turn_transform(ch.axis[i], ch.offset[i]))
        link.add_joint(
            name=f"joint{i + 1}",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=ch.axis[i].tolist(),
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            range=[arm.joint_lower[i], arm.joint_upper[i]],
            damping=arm.joint_damping[i],
        )
        offset = link_offset(spec, i)
        link.explicitinertial = True
        link.mass = arm.link_mass[i]
        link.ipos = ch.com[i].copy()
        if ch.inertia is not None:
            link.fullinertia = _inertia6(ch.inertia[i])
        else:
            link.fullinertia = _cylinder_inertia(arm.link_mass[i], arm.link_radius[i], offset)
        link.add_site(name=f"cb{i + 1}", pos=ch.cob[i].copy(), size=[0.02, 0, 0], rgba=_CB_SITE, group=4)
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
        if ch.dh is not None:
            d, _, a, alpha = ch.dh[i]
            T_next = dh_transform(d, 0.0, a, alpha)
        else:
            T_next = ch.after[i]
        if last:
            T_nE = T_next @ ee_transform(spec)
            ee = link.add_site(name="ee", size=[0.015, 0, 0], rgba=[0.1, 0.9, 0.2, 1.0])
            _set_pose(ee, T_nE)
            _add_gripper(link, T_nE)
        else:
            parent, T_parent = link, T_next  # the next body composes its own offset turn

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
    set_added_mass(model, spec)
    return model
