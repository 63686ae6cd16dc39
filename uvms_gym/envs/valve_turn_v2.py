"""ValveTurn-v2: ValveTurn-v1 with the set-point controller's gains from the spec (PID with anti-windup)."""

from __future__ import annotations

from typing import ClassVar

from .options import signature, with_arguments
from .valve_task import ValveTaskV2
from .valve_turn import ValveTurnOptions
from .valve_turn_v1 import V1_DEFAULTS, ValveTurnV1Env

__all__ = ["ValveTurnV2Env", "V2_DEFAULTS"]

V2_DEFAULTS = V1_DEFAULTS.bind("ValveTurnV2Env", (), {"controller": "spec"})


class ValveTurnV2Env(ValveTurnV1Env):
    """Reach, grasp and turn the T-bar valve against a current, on any platform: set-point gains from the spec.

    ## Description

    ValveTurn-v1 (:class:`~uvms_gym.envs.valve_turn_v1.ValveTurnV1Env`, whose docstring describes
    the physics, reward and episode) with ``controller="spec"`` as the default: the set-point
    controller's gains come from the platform's own numbers, so a 20 kg and a 2 t vehicle are
    both held at their set-points against a steady current.

    ## Action Space

    As v1: ``control="setpoint"`` (default), ``Box(-1, 1, (4 + n,), float32)``, tracked by
    :class:`~uvms_gym.envs.setpoint_controller.SetpointController` with ``gains="spec"``:

    * per DOF (surge, sway, heave, roll, pitch, yaw from the joint-space mass matrix with the
      added mass and the spec's linear damping; each joint from its inertia and joint damping),
      a PID whose loop m s^3 + (d + Kd) s^2 + Kp s + Ki has a triple pole at -omega
      (:func:`~uvms_gym.envs.setpoint_controller.spec_gains`); omega is the largest bandwidth at
      which a set-point error of the controller's lead (0.3 m; 0.5 rad for attitude and joints)
      uses no more than the DOF's thrust or torque capacity, lowered until the loop sampled at the
      env step passes the zero-order-hold guard. Gains scale with the platform, up and down.
    * integral action with anti-windup: a DOF integrates its error only while no actuator it
      drives is saturated in the direction the integral would push it, and the integral's
      contribution stays within the DOF's capacity. The integral is the controller's state: zero
      at reset, copied and pickled with the env.
    * roll: actuated only where the thrusters make a pure roll moment (as v1).

    ## Observation Space

    v1's, plus in set-point mode ``setpoint_integral`` (6 + n entries, after the joint set-point
    offsets and before the current): the integral action per DOF (surge, sway, heave in {V},
    roll, pitch, yaw, joints) divided by that DOF's capacity, in [-1, 1] (0 for a passive DOF).
    With it the observation holds the controller's whole state, so set-point mode stays Markov.
    For the default spec: N = 52 in set-point mode (42 + 10), 34 in torque mode.
    ``env.observation_structure`` names it.

    ## Rewards

    As v1.

    ## Starting State

    As v1.

    ## Episode End

    As v1 (1000 steps, the registration's TimeLimit).

    ## Arguments

    The arguments of ValveTurn-v1 with v2's defaults (:data:`V2_DEFAULTS`: ``controller="spec"``).

    {ARGUMENTS}

    ## Version History

    * v2: set-point gains from the spec by pole placement, with integral action and anti-windup
      (``controller="spec"``; v0 and v1 keep ``"reference"``, the Girona500's gains, unless
      asked); the integral observed as ``setpoint_integral``. Reward, physics and start
      distribution as v1.
    * v1, v0: :class:`~uvms_gym.envs.valve_turn_v1.ValveTurnV1Env`,
      :class:`~uvms_gym.envs.valve_turn.ValveTurnEnv`.
    """

    _task_cls = ValveTaskV2
    task: ValveTaskV2
    defaults: ClassVar[ValveTurnOptions] = V2_DEFAULTS
    __doc__ = with_arguments(__doc__, defaults)
    __signature__ = signature(defaults)
