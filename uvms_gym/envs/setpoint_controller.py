"""The set-point controller of ValveTurn's ``control="setpoint"`` mode: gains and control law, nothing else.

The agent's action is a normalised change of the configuration set-point [x, y, z, yaw, q1..qn];
:class:`SetpointController` keeps that set-point (its only state) and turns it into the actuator
command once per env step (zero-order hold over the env's ``frame_skip``):

* vehicle: PD on the pose error in the body frame (position R^T (p_sp - p); attitude the rotation
  vector of R^T Rz(yaw_sp), i.e. roll and pitch set-points 0) plus compensation of the restoring
  force g_v, allocated by the pseudo-inverse of the TCM and clipped to the thrust limits (roll
  stays passive);
* joints: PD on the joint error plus gravity/buoyancy compensation g_m, clipped to the motor limits.

The set-point is clipped to the joint limits and to within ``lead`` (0.3 m) / ``yaw_lead``
(0.5 rad) of the current vehicle pose, so a policy cannot wind it up arbitrarily far.

It is a separate object (dm_control keeps the controller out of the task) so that scripts and
benchmarks (:mod:`uvms_gym.eval.env_speed`) can call the public :meth:`SetpointController.control`
and observations can expose the controller's state (:meth:`offset`, ValveTurn-v1).
"""

from __future__ import annotations

import math

import numpy as np

from ..validation import wrap_angle
from ._valve_sim import ValveSim

__all__ = ["SetpointController"]


class SetpointController:
    """Configuration set-point tracking for a :class:`ValveSim` (any n joints, p thrusters).

    Args:
        sim: the simulation it commands (read at every :meth:`control` call).
        step: max set-point change per env step for a unit action: m (x, y, z), rad (yaw), rad (joints).
        lead: m, max distance of the position set-point from the vehicle, per axis.
        yaw_lead: rad, max yaw set-point offset from the vehicle yaw.

    Gains: vehicle Kp = [450, 450, 450] N/m and [0, 160, 160] N m/rad (roll, pitch, yaw), Kd = [500,
    500, 500] N s/m and [0, 150, 150] N m s/rad; joints Kp = 40 N m/rad and Kd = 4 N m s/rad, the
    last two joints [20, 10] and [0.5, 0] (the light wrist joints rely on their joint damping; the
    gains keep the loop stable under the 40 ms hold of the default env rate).
    """

    # Per body-frame axis [surge, sway, heave, roll, pitch, yaw].
    KP_VEHICLE = np.array([450.0, 450.0, 450.0, 0.0, 160.0, 160.0])
    KD_VEHICLE = np.array([500.0, 500.0, 500.0, 0.0, 150.0, 150.0])

    def __init__(self, sim: ValveSim, step=(0.02, 0.04, 0.08), lead: float = 0.3, yaw_lead: float = 0.5):
        spec = sim.spec
        self.sim = sim
        n, self.p = spec.n_joints, spec.n_thrusters
        self.n = n
        self.lead, self.yaw_lead = float(lead), float(yaw_lead)
        self.q_lo, self.q_hi = spec.arm.joint_lower.copy(), spec.arm.joint_upper.copy()
        self.ctrl_lo, self.ctrl_hi = sim.ctrl_lo.copy(), sim.ctrl_hi.copy()
        self.S_pinv = np.linalg.pinv(spec.thrusters.tcm)
        # Joint gains: stiff enough to hold, soft enough for the zero-order hold at the env rate.
        self.kp_q = np.full(n, 40.0)
        self.kd_q = np.full(n, 4.0)
        if n >= 2:
            self.kp_q[-2:], self.kd_q[-2:] = [20.0, 10.0], [0.5, 0.0]
        self.step_size = np.concatenate([np.full(3, step[0]), [step[1]], np.full(n, step[2])])
        self.setpoint = np.zeros(4 + n)
        self._err_buf, self._vel_buf, self._ctrl_buf = np.zeros(6), np.zeros(6), np.zeros(self.p + n)

    @property
    def size(self) -> int:
        """Length of the set-point and of the action: 4 + n."""
        return 4 + self.n

    def reset(self, eta: np.ndarray, q: np.ndarray) -> None:
        """Set-point at the configuration (eta, q): the vehicle holds where it is."""
        self.setpoint = np.concatenate([eta[:3], [eta[5]], q])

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
        tau_v = g[:6] + self.KP_VEHICLE * err - self.KD_VEHICLE * vel
        ctrl = self._ctrl_buf
        ctrl[: self.p] = self.S_pinv @ tau_v
        ctrl[self.p :] = g[6:] + self.kp_q * (sq - d.qpos[sim.qpos_joints]) - self.kd_q * d.qvel[sim.dof_joints]
        return ctrl.clip(self.ctrl_lo, self.ctrl_hi)
