"""UVMS statics: the platform's reference wrench (F_ref, M_ref), from the spec's numbers alone.

These are normalisers, not bounds: the magnitudes the hovering NLP is scaled by (its wrench
variables, :class:`uvms_gym.optim.scaling.NLPScaling`) and that the normalised objective divides
lam_f and lam_mu by (``HoverProblem(objective="normalised")``), so that a weight w means the same
on a 20 kg and a 2 t vehicle.

Definitions (u_max,k = max(|u_min,k|, |u_max,k|), S the thruster configuration matrix):

- the thrust capacity along row i of the vehicle's generalised force is C_i = sum_k |S_ik| u_max,k;
- ``F_ref`` = min C_i over the translational rows (i = x, y, z) that are actuated (C_i > 0): the force
  the thrusters can push along the vehicle's weakest translational axis. The arm gives no
  configuration-free cap on a force: a force loads the joints through levers that vanish when the
  arm lines up with it (as it does at the optima), so the vehicle is what bounds it;
- ``M_ref`` = min(min_j tau_max,j, min C_i over the actuated rotational rows): a pure moment at the EE
  loads joint j by its projection on the joint's axis in every configuration, so the weakest joint
  bounds the moment for the worst alignment (on the shipped arms, the wrist), and the moment must
  also pass to the vehicle's weakest actuated rotational axis.

A platform with no actuated translational (rotational) row and no joints gets 1 N (1 N m): there is
then no scale to take, and 1 keeps the normalised objective finite.
"""

from __future__ import annotations

import numpy as np

from ..spec import UVMSSpec

__all__ = ["reference_wrench", "thrust_capacity"]


def thrust_capacity(spec: UVMSSpec) -> np.ndarray:
    """C_i = sum_k |S_ik| max(|u_min,k|, |u_max,k|) for the 6 vehicle rows (N for x, y, z; N m for roll, pitch, yaw)."""
    thr = spec.thrusters
    umax = np.maximum(np.abs(thr.u_min), np.abs(thr.u_max))
    return np.abs(np.asarray(thr.tcm, float)) @ umax


def _smallest_positive(values) -> float | None:
    v = np.asarray(values, float)
    v = v[np.isfinite(v) & (v > 0)]
    return float(v.min()) if v.size else None


def reference_wrench(spec: UVMSSpec) -> tuple[float, float]:
    """(F_ref in N, M_ref in N m): the platform's reference force and moment (module docstring)."""
    cap = thrust_capacity(spec)
    f_ref = _smallest_positive(cap[:3])
    joint = _smallest_positive(spec.arm.torque_limits)
    rot = _smallest_positive(cap[3:])
    m_candidates = [m for m in (joint, rot) if m is not None]
    return (f_ref if f_ref is not None else 1.0, min(m_candidates) if m_candidates else 1.0)
