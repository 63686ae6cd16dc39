"""The set-point controller of ValveTurn's ``control="setpoint"`` mode: gains and control law, nothing else.

The agent's action is a normalised change of the configuration set-point [x, y, z, yaw, q1..qn];
:class:`SetpointController` keeps that set-point (its only state) and turns it into the actuator
command once per env step (zero-order hold over the env's ``frame_skip``):

* vehicle: PD on the pose error in the body frame (position R^T (p_sp - p); attitude the rotation
  vector of R^T Rz(yaw_sp), i.e. roll and pitch set-points 0) plus compensation of the restoring
  force g_v, allocated by the pseudo-inverse of the TCM and clipped to the thrust limits (roll
  stays passive unless the thrusters can make a pure roll moment, as the BlueROV2 Heavy's can:
  then it gets pitch's gains);
* joints: PD on the joint error plus gravity/buoyancy compensation g_m, clipped to the motor limits.

Every gain pair is scaled per degree of freedom so that the loop stays stable under the
zero-order hold of ``hold`` seconds on any platform (:func:`hold_scale`: each DOF's sampled loop,
with its inertia and damping, and then the coupled loop of all of them, must contract by
``RHO_MAX`` per hold). The Girona500-tuned reference gains pass unscaled on the default spec
(radii <= 0.951 per DOF and 0.952 coupled there; roll has no gain); a light vehicle or arm gets them scaled down (the BlueROV2's Alpha 5 wrist ~10x:
unscaled, its sampled loops have radii 2-13 and the arm oscillates into its torque limits).

With ``gains="spec"`` (ValveTurn-v2's ``controller="spec"``) the gains come from the platform's own
numbers instead (:func:`spec_gains`): per DOF a PID placed at a triple pole whose bandwidth is the
largest at which an error of one lead stays within the DOF's thrust or torque capacity
(:func:`wrench_capacity`, the motor limits), bounded by the same zero-order-hold guard; so they
scale up with a heavy vehicle as well as down with a light one. The integral (conditional
integration at the actuator limits, clamped to the capacity: anti-windup) is then part of the
controller's state (:attr:`SetpointController.integral`, zero at :meth:`SetpointController.reset`).

The set-point is clipped to the joint limits and to within ``lead`` (0.3 m) / ``yaw_lead``
(0.5 rad) of the current vehicle pose, so a policy cannot wind it up arbitrarily far.

It is a separate object (dm_control keeps the controller out of the task) so that scripts and
benchmarks (:mod:`uvms_gym.eval.env_speed`) can call the public :meth:`SetpointController.control`
and observations can expose the controller's state (:meth:`offset`, ValveTurn-v1).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from scipy.linalg import expm

from ..errors import UserInputError
from ..validation import wrap_angle
from ._valve_sim import ValveSim

__all__ = [
    "SetpointController",
    "RHO_MAX",
    "CONTROLLERS",
    "dof_plant",
    "hold_scale",
    "hold_spectral_radius",
    "saturation_bandwidth",
    "spec_gains",
    "wrench_capacity",
]


CONTROLLERS = ("reference", "spec")  # the gains: the Girona500's reference ones, or from the spec (PID)
RHO_MAX = 0.97  # per-hold contraction a DOF's sampled loop must reach: errors shrink >= 3% per hold


def _sampled_loop(inertia, damping, hold: float, kp, kd, ki=None) -> np.ndarray:
    """The one-hold transition matrix of the sampled P(I)D loop (see :func:`hold_spectral_radius`)."""
    M = np.atleast_2d(np.asarray(inertia, float))
    k = M.shape[0]
    m_inv = np.linalg.inv(M)
    a = np.zeros((3 * k, 3 * k))
    a[:k, k : 2 * k] = np.eye(k)
    a[k : 2 * k, k : 2 * k] = -m_inv * np.atleast_1d(np.asarray(damping, float))[None, :]
    a[k : 2 * k, 2 * k :] = m_inv
    e = expm(a * hold)
    gain = np.hstack([np.diag(np.atleast_1d(kp)), np.diag(np.atleast_1d(kd))])
    phi = e[: 2 * k, : 2 * k] - e[: 2 * k, 2 * k :] @ gain
    if ki is None:
        return phi
    # z_{k+1} = z_k + T q_k and u_k = ... - Ki z_k: the integrator is part of the loop's state.
    out = np.zeros((3 * k, 3 * k))
    out[: 2 * k, : 2 * k] = phi
    out[: 2 * k, 2 * k :] = -e[: 2 * k, 2 * k :] @ np.diag(np.atleast_1d(np.asarray(ki, float)))
    out[2 * k :, :k] = hold * np.eye(k)
    out[2 * k :, 2 * k :] = np.eye(k)
    return out


def hold_spectral_radius(inertia, damping, hold: float, kp, kd, ki=None) -> float:
    """Spectral radius of a sampled PD (PID with ``ki``) loop: M v' = -C v + u, u = -Kp q_k - Kd v_k
    (- Ki z_k, z_{k+1} = z_k + T q_k) held for T.

    ``inertia`` is M (k x k, or a scalar for one DOF), ``damping`` the diagonal of C, ``kp``,
    ``kd`` (and ``ki``) the diagonal gains. The exact zero-order-hold discretisation (the matrix
    exponential of the augmented system), so stiff DOFs (a light wrist, I / c << T) and heavy ones
    are treated alike; < 1 means stable.
    """
    return float(np.max(np.abs(np.linalg.eigvals(_sampled_loop(inertia, damping, hold, kp, kd, ki)))))


def hold_scale(inertia, damping, hold: float, kp, kd) -> float:
    """The largest factor s in {1, 0.8, 0.8^2, ...} with ``hold_spectral_radius`` of (s kp, s kd) <=
    ``RHO_MAX``; where none reaches it, the one with the smallest radius."""
    grid = 0.8 ** np.arange(40)
    radii = []
    for s in grid:
        r = hold_spectral_radius(inertia, damping, hold, s * np.asarray(kp), s * np.asarray(kd))
        if r <= RHO_MAX:
            return float(s)
        radii.append(r)
    return float(grid[int(np.argmin(radii))])


def wrench_capacity(tcm: np.ndarray, thrust_lo: np.ndarray, thrust_hi: np.ndarray) -> np.ndarray:
    """N (surge, sway, heave), N m (roll, pitch, yaw): the largest |tau_i| along each body axis alone
    that the pseudo-inverse allocation u = S^+ tau keeps within the thrust limits, in either direction.

    0 for an axis the allocation cannot drive (no thruster takes part in it).
    """
    alloc = np.linalg.pinv(np.asarray(tcm, float))  # (p, 6)
    room = np.minimum(np.asarray(thrust_hi, float), -np.asarray(thrust_lo, float))  # the weaker side of each
    cap = np.zeros(alloc.shape[1])
    for i in range(alloc.shape[1]):
        share = np.abs(alloc[:, i])
        used = share > 1e-12 * max(share.max(), 1e-300)
        cap[i] = float(np.min(room[used] / share[used])) if used.any() else 0.0
    return cap


def dof_plant(sim: ValveSim) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(inertia, damping, capacity) of the DOFs a set-point loop drives, [surge .. yaw, q1 .. qn].

    ``inertia``: the (6 + n) x (6 + n) block of MuJoCo's joint-space mass matrix (added mass
    included) at the sim's configuration; ``damping``: the spec's linear vehicle damping, then
    the joint damping; ``capacity``: :func:`wrench_capacity` of the thrusters, then the motor
    limits (the weaker side), roll 0 unless the thrusters make a pure roll moment.
    """
    spec, m = sim.spec, sim.model
    p = spec.n_thrusters
    scratch = mujoco.MjData(m)
    scratch.qpos[:] = sim.data.qpos
    mujoco.mj_forward(m, scratch)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, scratch, M)
    dofs = np.r_[np.arange(sim.dof_vehicle, sim.dof_vehicle + 6), sim.dof_joints]
    damping = np.r_[spec.vehicle.linear_damping, m.dof_damping[sim.dof_joints]]
    lo, hi = sim.ctrl_lo, sim.ctrl_hi
    capacity = np.r_[wrench_capacity(spec.thrusters.tcm, lo[:p], hi[:p]), np.minimum(hi[p:], -lo[p:])]
    e_roll = np.eye(6)[3]
    if np.linalg.norm(spec.thrusters.tcm @ (np.linalg.pinv(spec.thrusters.tcm) @ e_roll) - e_roll) >= 1e-6:
        capacity[3] = 0.0  # roll passive: no thruster combination makes a pure roll moment
    return M[np.ix_(dofs, dofs)], damping, capacity


def _pole_placement(m, d, omega) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kp, kd, ki) putting m s^3 + (d + Kd) s^2 + Kp s + Ki at (s + omega)^3 times m_eff.

    m_eff = max(m, d / (3 omega)): where the DOF's own damping already exceeds the triple pole's
    3 m omega (a light joint), Kd is 0 and the loop is placed with the inertia that damping implies,
    so the bandwidth stays omega instead of collapsing with m.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        m_eff = np.where(omega > 0, np.maximum(m, d / (3.0 * np.where(omega > 0, omega, 1.0))), 0.0)
    return 3.0 * m_eff * omega**2, np.maximum(3.0 * m_eff * omega - d, 0.0) * (omega > 0), m_eff * omega**3


def saturation_bandwidth(inertia, damping, capacity, lead) -> np.ndarray:
    """rad/s per DOF: the largest omega of :func:`spec_gains`'s placement with Kp * lead <= capacity.

    Kp = max(3 m omega^2, d omega) grows with omega, so omega = min(sqrt(cap / (3 m lead)), cap / (d lead)).
    """
    m = np.diag(np.atleast_2d(np.asarray(inertia, float))) if np.ndim(inertia) == 2 else np.atleast_1d(inertia)
    m, d = np.asarray(m, float), np.atleast_1d(np.asarray(damping, float))
    cap = np.atleast_1d(np.asarray(capacity, float)) / np.broadcast_to(np.asarray(lead, float), m.shape)
    with np.errstate(divide="ignore"):
        by_damping = np.where(d > 0, cap / np.where(d > 0, d, 1.0), np.inf)
    return np.minimum(np.sqrt(cap / (3.0 * m)), by_damping)


def _continuous_decay(inertia, damping, kp, kd, ki) -> float:
    """The slowest decay rate (1/s, > 0 when stable) of the continuous PID loop: -max Re(eig)."""
    M = np.atleast_2d(np.asarray(inertia, float))
    k = M.shape[0]
    m_inv = np.linalg.inv(M)
    a = np.zeros((3 * k, 3 * k))
    a[:k, k : 2 * k] = np.eye(k)
    a[k : 2 * k, :k] = -m_inv * np.atleast_1d(kp)[None, :]
    a[k : 2 * k, k : 2 * k] = -m_inv * (np.atleast_1d(damping) + np.atleast_1d(kd))[None, :]
    a[k : 2 * k, 2 * k :] = -m_inv * np.atleast_1d(ki)[None, :]
    a[2 * k :, :k] = np.eye(k)
    return float(-np.max(np.linalg.eigvals(a).real))


def _hold_ok(inertia, damping, hold, kp, kd, ki, rho_max) -> bool:
    """The sampled loop contracts by ``rho_max`` per hold, or (a slow loop, where the continuous
    design itself contracts less per hold) keeps at least half the continuous design's decay rate."""
    limit = max(rho_max, math.exp(-0.5 * _continuous_decay(inertia, damping, kp, kd, ki) * hold))
    return hold_spectral_radius(inertia, damping, hold, kp, kd, ki) <= limit


def spec_gains(
    inertia, damping, capacity, lead, hold: float, rho_max: float = RHO_MAX
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PID gains (kp, kd, ki) per DOF from the platform's own numbers, by pole placement.

    Args:
        inertia: kg or kg m^2 per DOF: the k x k inertia block (the coupled guard below uses it)
            or its diagonal (the DOFs alone).
        damping: N s/m or N m s/rad per DOF, the linear damping d.
        capacity: N or N m per DOF, the force or torque it can make (:func:`wrench_capacity`,
            motor limits); 0 leaves a DOF passive (all gains 0).
        lead: m or rad per DOF, the largest set-point error the controller allows.
        hold: s, the zero-order hold of the command.

    Each DOF's loop m s^3 + (d + Kd) s^2 + Kp s + Ki gets a triple pole at -omega
    (:func:`_pole_placement`), with omega the largest bandwidth at which an error of ``lead``
    does not saturate the DOF (:func:`saturation_bandwidth`: Kp lead <= capacity, so the gains
    grow with the platform, up as well as down), then lowered in steps of 0.8 until the sampled
    loop passes the zero-order-hold guard (:func:`hold_spectral_radius` <= ``rho_max``, or half the
    design's decay rate for a loop slower than that), first per DOF, then for the coupled loop of
    every DOF with a gain (a common factor) when ``inertia`` is a matrix.
    """
    M = np.asarray(inertia, float)
    m = np.diag(M) if M.ndim == 2 else np.atleast_1d(M)
    d = np.broadcast_to(np.asarray(damping, float), m.shape).copy()
    cap = np.broadcast_to(np.asarray(capacity, float), m.shape)
    if not (math.isfinite(hold) and hold > 0):
        raise UserInputError(f"hold: expected a positive number of seconds, got {hold!r}")
    if np.any(m <= 0) or np.any(d < 0) or np.any(cap < 0):
        raise UserInputError("spec_gains: expected positive inertias, non-negative damping and capacities")
    omega = np.where(cap > 0, saturation_bandwidth(m, d, cap, lead), 0.0)
    for i in np.flatnonzero(omega > 0):
        for _ in range(200):  # 0.8^200: far below any physical bandwidth
            kp, kd, ki = _pole_placement(m[i], d[i], omega[i])
            if _hold_ok(m[i], d[i], hold, kp, kd, ki, rho_max):
                break
            omega[i] *= 0.8
    on = np.flatnonzero(omega > 0)
    if M.ndim == 2 and on.size > 1:
        block, factor = M[np.ix_(on, on)], 1.0
        for _ in range(200):
            kp, kd, ki = _pole_placement(m[on], d[on], factor * omega[on])
            if _hold_ok(block, d[on], hold, kp, kd, ki, rho_max):
                break
            factor *= 0.8
        omega[on] *= factor
    return _pole_placement(m, d, omega)


class SetpointController:
    """Configuration set-point tracking for a :class:`ValveSim` (any n joints, p thrusters).

    Args:
        sim: the simulation it commands (read at every :meth:`control` call).
        step: max set-point change per env step for a unit action: m (x, y, z), rad (yaw), rad (joints).
        lead: m, max distance of the position set-point from the vehicle, per axis.
        yaw_lead: rad, max yaw set-point offset from the vehicle yaw.
        hold: s, how long each command is held (the env's ``dt``); each DOF's (kp, kd) is scaled
            by :func:`hold_scale` with its inertia (the joint-space mass matrix's diagonal, added
            mass included) and joint damping at the sim's configuration when the controller is
            built (the env builds it at the start configuration), first per DOF, then for the
            coupled loop (the inertia block of every DOF with a gain; hydrodynamic damping and
            the configuration's change are not modelled).
        gains: ``"reference"`` (the reference gains below, scaled down for the hold; no integral)
            or ``"spec"`` (:func:`spec_gains` from the same inertia, the spec's linear damping for
            the vehicle, ``capacity`` and the leads: ``lead`` for x, y, z, ``yaw_lead`` for the
            attitude and the joints; with integral action).

    Attributes: ``kp_vehicle``, ``kd_vehicle``, ``ki_vehicle`` (per body axis), ``kp_q``, ``kd_q``,
    ``ki_q``; ``capacity`` (N, N m per DOF [surge .. yaw, q1 .. qn], 0 for a passive roll);
    ``integral`` (the integral action: N in {I} for x, y, z, N m for roll, pitch, yaw and the
    joints; :meth:`integral_body` gives it per DOF as commanded).

    Reference gains (``KP_VEHICLE`` ...; tuned on the Girona500, where no bound is active): vehicle Kp = [450, 450, 450] N/m and [0, 160, 160] N m/rad (roll, pitch, yaw), Kd = [500,
    500, 500] N s/m and [0, 150, 150] N m s/rad; joints Kp = 40 N m/rad and Kd = 4 N m s/rad, the
    last two joints [20, 10] and [0.5, 0] (the light wrist joints rely on their joint damping; the
    gains keep the loop stable under the 40 ms hold of the default env rate).
    """

    # Per body-frame axis [surge, sway, heave, roll, pitch, yaw].
    KP_VEHICLE = np.array([450.0, 450.0, 450.0, 0.0, 160.0, 160.0])
    KD_VEHICLE = np.array([500.0, 500.0, 500.0, 0.0, 150.0, 150.0])

    def __init__(
        self,
        sim: ValveSim,
        step=(0.02, 0.04, 0.08),
        lead: float = 0.3,
        yaw_lead: float = 0.5,
        hold: float = 0.04,
        gains: str = "reference",
    ):
        spec = sim.spec
        self.sim = sim
        n, self.p = spec.n_joints, spec.n_thrusters
        self.n = n
        if gains not in CONTROLLERS:
            raise UserInputError(f"controller: expected one of {list(CONTROLLERS)}, got {gains!r}")
        self.gains = gains
        self.lead, self.yaw_lead = float(lead), float(yaw_lead)
        self.q_lo, self.q_hi = spec.arm.joint_lower.copy(), spec.arm.joint_upper.copy()
        self.ctrl_lo, self.ctrl_hi = sim.ctrl_lo.copy(), sim.ctrl_hi.copy()
        self.S_pinv = np.linalg.pinv(spec.thrusters.tcm)
        if not (math.isfinite(hold) and hold > 0):
            raise UserInputError(f"hold: expected a positive number of seconds, got {hold!r}")
        self.hold = float(hold)
        inertia, spec_damping, self.capacity = dof_plant(sim)
        roll_actuated = bool(self.capacity[3] > 0)
        if gains == "reference":
            dofs = np.r_[np.arange(sim.dof_vehicle, sim.dof_vehicle + 6), sim.dof_joints]
            kp, kd = self._reference_gains(inertia, sim.model.dof_damping[dofs], hold, roll_actuated)
            ki = np.zeros_like(kp)
        else:
            self.gain_scale: np.ndarray | None = None  # (the reference gains' hold factors)
            leads = np.r_[np.full(3, self.lead), np.full(3 + n, self.yaw_lead)]
            kp, kd, ki = spec_gains(inertia, spec_damping, self.capacity, leads, hold)
        self.kp_vehicle, self.kd_vehicle, self.ki_vehicle = kp[:6], kd[:6], ki[:6]
        self.kp_q, self.kd_q, self.ki_q = kp[6:], kd[6:], ki[6:]
        self.step_size = np.concatenate([np.full(3, step[0]), [step[1]], np.full(n, step[2])])
        self.setpoint = np.zeros(4 + n)
        # The integral action, N / N m per DOF (translation in {I}, so a heading change keeps a
        # current's force where it is; rotations and joints as commanded); zero with reference gains.
        self.integral = np.zeros(6 + n)
        self._ki_hold = ki * hold
        self._err_buf, self._vel_buf, self._ctrl_buf = np.zeros(6), np.zeros(6), np.zeros(self.p + n)

    def _reference_gains(self, inertia, damping, hold: float, roll_actuated: bool) -> tuple[np.ndarray, np.ndarray]:
        """The Girona500-tuned gains, scaled down per DOF by :func:`hold_scale` (``gain_scale``)."""
        n = self.n
        kp_q, kd_q = np.full(n, 40.0), np.full(n, 4.0)
        if n >= 2:
            kp_q[-2:], kd_q[-2:] = [20.0, 10.0], [0.5, 0.0]
        kp_v, kd_v = self.KP_VEHICLE.copy(), self.KD_VEHICLE.copy()
        if roll_actuated:  # the TCM makes a pure roll moment: held level like pitch
            kp_v[3], kd_v[3] = kp_v[4], kd_v[4]
        kp, kd = np.r_[kp_v, kp_q], np.r_[kd_v, kd_q]
        # Each DOF alone, then the coupled loop of all DOFs with a gain (the arm's inertia couples
        # its joints and the vehicle): a common factor until the whole sampled loop contracts too.
        scale = np.array([hold_scale(inertia[i, i], damping[i], hold, kp[i], kd[i]) for i in range(kp.size)])
        on = np.flatnonzero((kp > 0) | (kd > 0))
        scale *= hold_scale(inertia[np.ix_(on, on)], damping[on], hold, (kp * scale)[on], (kd * scale)[on])
        self.gain_scale = scale  # per DOF [surge .. yaw, q1 .. qn]: 1 where the reference gains are kept
        return kp * scale, kd * scale

    @property
    def size(self) -> int:
        """Length of the set-point and of the action: 4 + n."""
        return 4 + self.n

    def reset(self, eta: np.ndarray, q: np.ndarray) -> None:
        """Set-point at the configuration (eta, q): the vehicle holds where it is; the integral at 0."""
        self.setpoint = np.concatenate([eta[:3], [eta[5]], q])
        self.integral = np.zeros(6 + self.n)

    def integral_body(self) -> np.ndarray:
        """The integral action per DOF as commanded: [surge, sway, heave] ({V}, N), [roll, pitch, yaw]
        (N m), joints (N m); within +-``capacity`` (the anti-windup clamp)."""
        R = self.sim.data.xmat[self.sim.body_vehicle].reshape(3, 3)
        return np.r_[self.integral[:3] @ R, self.integral[3:]]

    def offset(self) -> list[float]:
        """Set-point minus the current configuration: [dx, dy, dz] ({I}, m), wrapped dyaw (rad), dq (rad).

        Together with the state this is everything :meth:`control` depends on (the Markov part of
        the controller); Python floats for the env's observation assembly.
        """
        sim = self.sim
        d = sim.data
        vq = sim.qpos_vehicle
        r00, _, _, r10 = d.xmat[sim.body_vehicle][:4].tolist()
        sp = self.setpoint.tolist()
        x, y, z = d.qpos[vq : vq + 3].tolist()
        yaw = math.atan2(r10, r00)
        out = [sp[0] - x, sp[1] - y, sp[2] - z, wrap_angle(sp[3] - yaw)]
        out += [s - qi for s, qi in zip(sp[4:], d.qpos[sim.qpos_joints].tolist(), strict=True)]
        return out

    def control(self, a: np.ndarray) -> np.ndarray:
        """Move the set-point by ``a * step_size`` (clipped, see the class docstring) and return the actuator command.

        ``a`` is a finite float array of length 4 + n in [-1, 1] (the env validates it). 3-vector
        algebra in Python floats for speed.
        """
        sim = self.sim
        d = sim.data
        g, R = sim.restoring_now()
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = R.ravel().tolist()
        vq, vd = sim.qpos_vehicle, sim.dof_vehicle
        x, y, z = d.qpos[vq : vq + 3].tolist()
        yaw = math.atan2(r10, r00)
        sp = (self.setpoint + a * self.step_size).tolist()
        lead, ylead = self.lead, self.yaw_lead
        sx = x + max(-lead, min(lead, sp[0] - x))
        sy = y + max(-lead, min(lead, sp[1] - y))
        sz = z + max(-lead, min(lead, sp[2] - z))
        syaw = yaw + max(-ylead, min(ylead, wrap_angle(sp[3] - yaw)))
        sq = np.array(sp[4:]).clip(self.q_lo, self.q_hi)
        self.setpoint = np.array([sx, sy, sz, syaw, *sq.tolist()])
        # Attitude error: rotation vector of E = R^T Rz(yaw_sp) (roll and pitch set-points 0).
        c, s = math.cos(syaw), math.sin(syaw)
        e00, e01, e02 = r00 * c + r10 * s, -r00 * s + r10 * c, r20
        e10, e11, e12 = r01 * c + r11 * s, -r01 * s + r11 * c, r21
        e20, e21, e22 = r02 * c + r12 * s, -r02 * s + r12 * c, r22
        v0, v1, v2 = 0.5 * (e21 - e12), 0.5 * (e02 - e20), 0.5 * (e10 - e01)
        sn = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        scale = math.atan2(sn, max(-1.0, min(1.0, 0.5 * (e00 + e11 + e22 - 1.0)))) / sn if sn > 1e-9 else 1.0
        dx, dy, dz = sx - x, sy - y, sz - z
        err = self._err_buf
        err[:] = (
            r00 * dx + r10 * dy + r20 * dz,  # R^T (p_sp - p)
            r01 * dx + r11 * dy + r21 * dz,
            r02 * dx + r12 * dy + r22 * dz,
            scale * v0,
            scale * v1,
            scale * v2,
        )
        vel = self._vel_buf
        vel[:3] = d.qvel[vd : vd + 3] @ R  # body velocity v1 = R^T qvel[:3]
        vel[3:] = d.qvel[vd + 3 : vd + 6]
        tau_v = g[:6] + self.kp_vehicle * err - self.kd_vehicle * vel
        ctrl = self._ctrl_buf
        err_q = sq - d.qpos[sim.qpos_joints]
        if self.gains == "reference":
            ctrl[: self.p] = self.S_pinv @ tau_v
            ctrl[self.p :] = g[6:] + self.kp_q * err_q - self.kd_q * d.qvel[sim.dof_joints]
            return ctrl.clip(self.ctrl_lo, self.ctrl_hi)
        body = np.r_[self.integral[:3] @ R, self.integral[3:]]
        ctrl[: self.p] = self.S_pinv @ (tau_v + body[:6])
        ctrl[self.p :] = g[6:] + self.kp_q * err_q - self.kd_q * d.qvel[sim.dof_joints] + body[6:]
        self._integrate(body, np.r_[err, err_q], ctrl, R)
        return ctrl.clip(self.ctrl_lo, self.ctrl_hi)

    def _integrate(self, body: np.ndarray, err: np.ndarray, ctrl: np.ndarray, R: np.ndarray) -> None:
        """Conditional integration with a clamp (anti-windup): a DOF integrates its error only while
        no actuator it drives is saturated in the direction the increment would push it, and its
        integral stays within +-``capacity``."""
        delta = self._ki_hold * err
        hi, lo = ctrl > self.ctrl_hi, ctrl < self.ctrl_lo
        push = self.S_pinv * delta[None, :6]  # thruster j's share of DOF i's increment
        p = self.p
        blocked_v = (((push > 0) & hi[:p, None]) | ((push < 0) & lo[:p, None])).any(axis=0)
        dq = delta[6:]
        blocked_q = ((dq > 0) & hi[p:]) | ((dq < 0) & lo[p:])
        body = (body + np.where(np.r_[blocked_v, blocked_q], 0.0, delta)).clip(-self.capacity, self.capacity)
        self.integral = np.r_[R @ body[:3], body[3:]]
