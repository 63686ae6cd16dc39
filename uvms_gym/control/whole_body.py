"""Whole-body controller of the UVMS in MuJoCo: station keeping, joint control and the statics feed-forward.

At every control step (zero-order hold over the physics steps in between):

* vehicle: PID on the body-frame pose error plus the statics feed-forward of thesis eq. 3.2,
  tau_v = g_v(eta, q) + E_v(eta, q) lam + Kp e + Ki int(e) - Kd nu, where E lam = J^T h_e is the
  generalized force of the EE wrench the plan expects (h_e = [lam_f e_f; lam_mu e_mu], e = R_IE a);
* joints: PID on the joint error plus gravity/buoyancy compensation and the same feed-forward,
  tau_m = g_m + E_m lam + Kp_q (q_sp - q) + Ki_q int(...) - Kd_q qdot;
* tau_v goes through :class:`~uvms_gym.control.allocation.ThrustAllocator` (bounded least squares
  within the thrust limits), joint torques are clipped to the motor limits, so the command never
  exceeds an actuator limit. The integrators stop while anything saturates (anti-windup) and take
  errors clipped to ``INTEGRATION_BAND`` (a bounded rate);
* a set-point moving along a plan carries its rate (:attr:`Setpoint.rate`): fed forward as
  (Kd + D) nu_sp, so the derivative acts on the error's rate and the loop tracks the plan without
  the lag (Kd + D) v / Kp of a derivative on the measured velocity alone.

Gains act per body axis and joint, placed from the platform's own inertia, damping and actuator
limits (:meth:`Gains.from_dynamics`, the env's pole placement), so they grow with a heavier
platform as well as shrink; an axis the thrusters cannot push (the Girona500's roll) gets none (it
stays passive: buoyancy above gravity restores it). g and J are MuJoCo's own (they agree with the
Pinocchio and CasADi models to 1e-9), evaluated at the measured state.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..errors import UserInputError
from ..geometry import rpy_to_matrix, so3_log
from ..models.mujoco_model import MujocoModel
from ..statics import wrench_map
from .allocation import Allocation, ThrustAllocator

__all__ = ["Gains", "Setpoint", "Command", "WholeBodyController", "actuator_limits", "command_fractions"]

INTEGRATION_BAND = 0.02  # m or rad: the integrators take errors clipped to this (a bounded rate, never a freeze)
LEAD_POSITION = 0.3  # m, a position error that may use a DOF's whole capacity (the gains' saturation bound)
LEAD_ANGLE = 0.5  # rad, the same for attitude errors
LEAD_JOINT = 0.25  # rad, the same for joint errors (the arm holds a grasp: stiffer than the vehicle)
I_LIMIT = 0.5  # each integrator's contribution, as a fraction of its DOF's capacity


def actuator_limits(sim: MujocoModel) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of the commands [thrusts, joint torques]: the spec's thrust and torque limits (within
    the model's control ranges), the budget the controller, its gains and the statics share."""
    spec, rng = sim.spec, sim.model.actuator_ctrlrange
    lo = np.maximum(rng[:, 0], np.concatenate([spec.thrusters.u_min, -spec.arm.torque_limits]))
    hi = np.minimum(rng[:, 1], np.concatenate([spec.thrusters.u_max, spec.arm.torque_limits]))
    return lo, hi


def _qpos(sim: MujocoModel, eta, q) -> np.ndarray:
    """The sim's qpos with the vehicle attitude and the joints of (eta, q) (the mass matrix's arguments)."""
    qpos = sim.data.qpos.copy()
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rpy_to_matrix(np.asarray(eta, float)[3:6]).ravel())
    qpos[sim.qpos_vehicle : sim.qpos_vehicle + 3] = np.asarray(eta, float)[:3]
    qpos[sim.qpos_vehicle + 3 : sim.qpos_vehicle + 7] = quat
    qpos[sim.qpos_joints] = np.asarray(q, float)
    return qpos


def _inertia(sim: MujocoModel, qpos: np.ndarray, dofs: np.ndarray) -> np.ndarray:
    """The joint-space mass matrix (added mass included) at ``qpos``, rows and columns ``dofs``."""
    m = sim.model
    data = mujoco.MjData(m)
    data.qpos[:] = qpos
    mujoco.mj_forward(m, data)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, data, M)
    return M[np.ix_(dofs, dofs)]


@dataclass(frozen=True)
class Gains:
    """PID gains: vehicle per body axis [surge, sway, heave, roll, pitch, yaw], joints per joint.

    ``i_limit_*`` bound each integrator's contribution (N or N m), so a long disturbance cannot
    wind up a command the limits would then clip.
    """

    kp_v: np.ndarray
    kd_v: np.ndarray
    ki_v: np.ndarray
    kp_q: np.ndarray
    kd_q: np.ndarray
    ki_q: np.ndarray
    i_limit_v: np.ndarray
    i_limit_q: np.ndarray

    @classmethod
    def from_dynamics(cls, sim: MujocoModel, dt: float, configurations=()) -> Gains:
        """PID gains from the platform's own dynamics at the sim's configuration, by pole placement.

        :func:`uvms_gym.envs.setpoint_controller.spec_gains` (the env's set-point controller uses
        the same design): per DOF the inertia (the joint-space mass matrix, added mass included),
        the linear damping (the vehicle's hydrodynamic, the joints' own), the force or torque it
        can make (:func:`~uvms_gym.envs.setpoint_controller.wrench_capacity` of the thrusters,
        the motor limits) and a set-point error of ``LEAD_POSITION`` / ``LEAD_ANGLE`` /
        ``LEAD_JOINT`` that must not saturate it; a triple pole at the largest such bandwidth the
        zero-order hold of ``dt`` keeps stable, so the gains grow with the platform as well as
        shrink. An axis no thruster drives gets none; a joint's integral action is no faster than
        the vehicle's. Each integrator's contribution is bounded by ``I_LIMIT`` of its capacity.

        ``configurations``: further (eta, q) the loop will hold (a plan's set-points). The arm's
        inertia coupling changes with its configuration, so the joints' bandwidth is lowered (steps
        of 0.8) until the arm's coupled sampled loop keeps, at each of them, at least half the
        contraction per hold it has where the gains were placed (or ``RHO_MAX``).
        """
        from ..envs.setpoint_controller import RHO_MAX, hold_spectral_radius, spec_gains, wrench_capacity

        spec, m = sim.spec, sim.model
        p, n = spec.n_thrusters, spec.n_joints
        dofs = np.r_[np.arange(sim.dof_vehicle, sim.dof_vehicle + 6), sim.dof_joints]
        blocks = [_inertia(sim, sim.data.qpos, dofs)]
        for eta, q in configurations:
            blocks.append(_inertia(sim, _qpos(sim, eta, q), dofs))
        damping = np.r_[spec.vehicle.linear_damping, m.dof_damping[sim.dof_joints]]
        lo, hi = actuator_limits(sim)
        capacity = np.r_[wrench_capacity(spec.thrusters.tcm, lo[:p], hi[:p]), np.minimum(hi[p:], -lo[p:])]
        reach = np.linalg.norm(ThrustAllocator(spec.thrusters.tcm, lo[:p], hi[:p]).P, axis=0)
        capacity[:6] = np.where(reach > 0.5, capacity[:6], 0.0)  # (the Girona500's roll: passive)
        leads = np.r_[np.full(3, LEAD_POSITION), np.full(3, LEAD_ANGLE), np.full(n, LEAD_JOINT)]
        for _ in range(60):  # (0.8^60: far below any physical bandwidth)
            kp, kd, ki = spec_gains(blocks[0], damping, capacity, leads, float(dt))
            # Under the grasp every joint carries the vehicle: a joint's integral is made no faster than
            # the vehicle's slowest placed loop (the triple pole at -omega has ki / kp = omega / 3), or
            # it winds against the vehicle's loops instead of removing an offset.
            on = kp[:6] > 0
            omega_vehicle = float(np.min(3.0 * ki[:6][on] / kp[:6][on])) if on.any() else 0.0
            ki[6:] = np.minimum(ki[6:], kp[6:] * omega_vehicle / 3.0)
            act = 6 + np.flatnonzero(kp[6:] > 0)  # the arm's loops: their coupling is what moves

            def radius(B, act=act, kp=kp, kd=kd, ki=ki):
                return hold_spectral_radius(B[np.ix_(act, act)], damping[act], dt, kp[act], kd[act], ki[act])

            bound = max(RHO_MAX, 1.0 - 0.5 * (1.0 - radius(blocks[0])))  # half the design's contraction
            if all(radius(B) <= bound for B in blocks[1:]):
                break
            leads[6:] /= 0.64  # Kp lead <= capacity: the saturation bandwidth drops by 0.8
        limit = I_LIMIT * capacity
        return cls(kp[:6], kd[:6], ki[:6], kp[6:], kd[6:], ki[6:], limit[:6], limit[6:])


@dataclass
class Setpoint:
    """What the controller holds: a configuration and the EE wrench magnitudes it should expect."""

    eta: np.ndarray  # (6,) vehicle pose [x y z roll pitch yaw]; roll/pitch are targets only where actuated
    q: np.ndarray  # (n,)
    lam: np.ndarray = field(default_factory=lambda: np.zeros(2))  # [lam_f, lam_mu] >= 0 along the task axes
    # (6 + n,) the set-point's own rate where it moves along a plan: [linear, angular velocity in {I}, qdot];
    # None holds it still. Fed forward so that a moving set-point is tracked without the lag (Kd + D) v / Kp.
    rate: np.ndarray | None = None


@dataclass(frozen=True)
class Command:
    """One control step's output (all within the actuator limits)."""

    ctrl: np.ndarray  # (p + n,) MuJoCo ctrl: thrusts then joint torques
    tau_v: np.ndarray  # (6,) requested vehicle generalized force (body frame)
    allocation: Allocation
    joint_request: np.ndarray  # (n,) requested joint torques before clipping
    saturated: bool  # some actuated demand could not be delivered
    thrust_fraction: float  # max |u| / limit on the command's side
    torque_fraction: float  # max |tau_m| / limit


def command_fractions(ctrl: np.ndarray, lo: np.ndarray, hi: np.ndarray, p: int) -> tuple[float, float]:
    """Largest |command| / limit (on the command's side) over the thrusters and over the joints."""
    ctrl = np.asarray(ctrl, float)
    frac = np.where(ctrl >= 0.0, ctrl / hi, ctrl / lo)
    return float(frac[:p].max(initial=0.0)), float(frac[p:].max(initial=0.0))


class WholeBodyController:
    """PID + statics feed-forward + limit-aware allocation for a :class:`MujocoModel` (see the module docstring)."""

    def __init__(
        self,
        sim: MujocoModel,
        dt: float,
        gains: Gains | None = None,
        force_axis=(1.0, 0.0, 0.0),
        moment_axis=(1.0, 0.0, 0.0),
        compensate_unactuated: bool = True,
        configurations=(),
    ):
        if not (np.isfinite(dt) and dt > 0):
            raise UserInputError(f"dt: expected a positive control period, got {dt!r}")
        spec = sim.spec
        self.sim, self.spec, self.dt = sim, spec, float(dt)
        self.n, self.p = spec.n_joints, spec.n_thrusters
        if sim.nu != self.n + self.p:
            raise UserInputError(
                f"sim: expected {self.p} thrusters + {self.n} motors, the model has {sim.nu} actuators"
            )
        self.gains = Gains.from_dynamics(sim, self.dt, configurations) if gains is None else gains
        self.force_axis = np.asarray(force_axis, float)
        self.moment_axis = np.asarray(moment_axis, float)
        # The tighter of the spec's and MuJoCo's limits: a command is never clipped by MuJoCo.
        lo, hi = actuator_limits(sim)
        self.ctrl_lo, self.ctrl_hi = lo, hi
        self.allocator = ThrustAllocator(spec.thrusters.tcm, lo[: self.p], hi[: self.p])
        # Body axes the thrusters can push at all: only those get feedback (roll of the Girona500: none).
        reach = np.linalg.norm(self.allocator.P, axis=0)
        self.actuated_axes = reach > 0.5
        self._q_lo, self._q_hi = spec.arm.joint_lower, spec.arm.joint_upper
        # Linear damping per DOF (the vehicle's hydrodynamic, the joints' own): what moving at a rate costs.
        self._damping = np.r_[spec.vehicle.linear_damping, sim.model.dof_damping[sim.dof_joints]]
        self.compensate_unactuated = bool(compensate_unactuated)
        U, sv, _ = np.linalg.svd(spec.thrusters.tcm)
        rank = self.allocator.rank
        # zeta directions the actuators move: the thrusters' range in the vehicle block, every joint.
        self._A = np.zeros((6 + self.n, rank + self.n))
        self._A[:6, :rank] = U[:, :rank]
        self._A[6:, rank:] = np.eye(self.n)
        self.reset()

    def reset(self) -> None:
        """Clear the integrators."""
        self._iv = np.zeros(6)
        self._iq = np.zeros(self.n)

    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The measured state (eta, q, zeta) of the simulation."""
        return self.sim.state()

    def wrench_map(self, eta: np.ndarray, q: np.ndarray) -> np.ndarray:
        """E(eta, q) = J^T [e_f 0; 0 e_mu] (thesis eq. 3.22) at the given configuration."""
        _, R_E = self.sim.fk(eta, q)
        return wrench_map(self.sim.jacobian(eta, q), R_E, self.force_axis, self.moment_axis)

    def command(self, sp: Setpoint, integrate: bool = True) -> Command:
        """Actuator commands holding ``sp`` at the simulation's current state."""
        gn = self.gains
        eta, q, zeta = self.sim.state()
        g, R = self.sim.restoring_now()
        E = self.wrench_map(eta, q)
        lam = np.maximum(np.asarray(sp.lam, float), 0.0)
        ff = g + E @ lam  # thesis eq. 3.2: tau = g(eta, q) + J^T h_e

        # Body-frame pose error: position R^T (p_sp - p), attitude log(R^T R_sp).
        e = np.concatenate([R.T @ (np.asarray(sp.eta[:3]) - eta[:3]), so3_log(R.T @ rpy_to_matrix(sp.eta[3:6]))])
        eq = np.clip(np.asarray(sp.q, float), self._q_lo, self._q_hi) - q  # never push into a joint limit
        N = self.allocator.N
        if self.compensate_unactuated and N.shape[0]:
            # The vehicle has drifted by -N e along directions no thruster acts on (passive roll). Move the
            # set-point of the actuated directions so that, to first order, the EE stays where the
            # set-point put it: J A da = -J N^T du (least squares). Under a grasp this keeps the
            # set-point consistent with the weld instead of straining the arm against it.
            J = self.sim.jacobian(eta, q)
            du = -(N @ e)
            shift = self._A @ (np.linalg.pinv(J @ self._A) @ (-(J[:, :6] @ (N.T @ du))))
            e = e + shift[:6]
            eq = eq + shift[6:]
        e = np.where(self.actuated_axes, e, 0.0)
        nu = np.where(self.actuated_axes, zeta[:6], 0.0)
        tau_v = ff[:6] + gn.kp_v * e + np.clip(gn.ki_v * self._iv, -gn.i_limit_v, gn.i_limit_v) - gn.kd_v * nu
        tau_m = ff[6:] + gn.kp_q * eq + np.clip(gn.ki_q * self._iq, -gn.i_limit_q, gn.i_limit_q) - gn.kd_q * zeta[6:]
        if sp.rate is not None:  # velocity feed-forward: damp the error's rate, not the motion the plan asks for
            rate = np.asarray(sp.rate, float)
            nu_sp = np.where(self.actuated_axes, np.r_[R.T @ rate[:3], R.T @ rate[3:6]], 0.0)
            tau_v = tau_v + (gn.kd_v + self._damping[:6]) * nu_sp
            tau_m = tau_m + (gn.kd_q + self._damping[6:]) * rate[6:]

        alloc = self.allocator.allocate(tau_v)
        lo, hi = self.ctrl_lo[self.p :], self.ctrl_hi[self.p :]
        joints = np.clip(tau_m, lo, hi)
        clipped = bool(np.any(np.abs(joints - tau_m) > 1e-9))
        saturated = (not alloc.exact) or clipped
        if integrate and not saturated:  # anti-windup: integrate only what the actuators can still deliver,
            # and a large error at a bounded rate (a transient is the PD's job, not a bias to learn); a
            # freeze beyond the band instead would leave any offset above Kp * band (a current) for good
            self._iv += self.dt * np.clip(e, -INTEGRATION_BAND, INTEGRATION_BAND)
            self._iq += self.dt * np.clip(eq, -INTEGRATION_BAND, INTEGRATION_BAND)
        ctrl = np.clip(np.concatenate([alloc.thrust, joints]), self.ctrl_lo, self.ctrl_hi)
        tf, jf = command_fractions(ctrl, self.ctrl_lo, self.ctrl_hi, self.p)
        return Command(ctrl, tau_v, alloc, tau_m, saturated, tf, jf)
