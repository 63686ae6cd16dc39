"""ValveTurn-v1: the RL benchmark version of the valve task (shaped reward, Markov set-point observation)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ..errors import UserInputError
from .options import signature, with_arguments
from .valve_task import StepEvents, ValveTaskV1
from .valve_turn import V0_DEFAULTS, ValveTurnEnv, ValveTurnOptions

__all__ = ["ValveTurnV1Env", "HORIZON", "V1_WEIGHTS", "V1_DEFAULTS"]

HORIZON = 1000  # env steps: the registration's max_episode_steps (40 s at 25 Hz)

V1_WEIGHTS = {
    "turn_weight": 5.0,
    "distance_weight": 5.0,
    "effort_weight": 0.005,
    "saturation_weight": 0.005,
    "grasp_bonus": 2.0,
    "success_bonus": 20.0,
    "failure_penalty": 20.0,
}
V1_DEFAULTS = V0_DEFAULTS.bind("ValveTurnV1Env", (), {"control": "setpoint", **V1_WEIGHTS})


class ValveTurnV1Env(ValveTurnEnv):
    """Reach, grasp and turn the T-bar valve against a current: a reward that never pays for crashing.

    ## Description

    The same physics, scene, grasp, current and start distribution as ValveTurn-v0
    (:class:`~uvms_gym.envs.valve_turn.ValveTurnEnv`, whose docstring describes them); v1 changes
    the reward, the observation, the info and the default control mode so that the task is a
    benchmark an agent can learn (see Version History).

    ## Action Space

    ``control="setpoint"`` (the default in v1): ``Box(-1, 1, (4 + n,), float32)``, a normalised
    change of the configuration set-point [x, y, z, yaw, q1..qn] scaled by ``setpoint_step``
    (0.02 m, 0.04 rad, 0.08 rad per step), tracked by
    :class:`~uvms_gym.envs.setpoint_controller.SetpointController` (gains and clipping there).
    ``control="torque"``: ``Box(-1, 1, (p + n,), float32)``, thruster and joint commands as in v0.

    ## Observation Space

    ``Box(-1, 1, (N,), float32)``, each entry a quantity divided by a scale and clipped. For the
    default spec (n = 4 joints): N = 42 in set-point mode, 34 in torque mode, 3 fewer with
    ``observe_current=False``. With n joints the joint rows have n entries each.

    | index (n = 4) | observation | scale |
    |---|---|---|
    | 0-2 | vehicle position, normalised to the workspace box | box centre / half-size |
    | 3-8 | sin, cos of vehicle roll, pitch, yaw | 1 |
    | 9-11 | body linear velocity v1 ({V}) | 1 m/s |
    | 12-14 | body angular velocity v2 ({V}) | 1 rad/s |
    | 15-18 | joint angles, normalised to their limits | limits |
    | 19-22 | joint velocities | 2 rad/s |
    | 23-25 | handle centre minus EE position, {I} | 1 m |
    | 26-27 | sin, cos of the valve angle | 1 |
    | 28 | valve angular velocity | 2 rad/s |
    | 29 | target angle minus valve angle | pi rad |
    | 30 | grasp flag (1 when the weld is active) | 1 |
    | 31-33 | set-point mode only: position set-point minus vehicle position, {I} | 0.6 m |
    | 34 | set-point mode only: yaw set-point minus yaw (wrapped) | 1 rad |
    | 35-38 | set-point mode only: joint set-points minus joint angles | joint range |
    | last 3 | water current in {V} (left out with ``observe_current=False``) | 0.5 m/s |

    ``env.observation_structure`` maps each row's name to its slice for any n, control mode and
    ``observe_current``: v0's names plus ``position_setpoint_offset``, ``yaw_setpoint_offset``
    and ``joint_setpoint_offsets`` (set-point mode).

    The set-point offset is the controller's whole state (``controller.setpoint`` minus the
    configuration; the controller keeps it within 0.3 m / 0.5 rad, so it is not clipped): with
    it, the observation determines the next actuator command, so the MDP is Markov in
    set-point mode up to the clipping of fast velocities. ``observe_current=False`` is the
    harder, partially observed variant: the current (mean and OU deviation) is hidden.

    ## Rewards

    Potential-based shaping (Ng, Harada and Russell 1999, with gamma = 1) plus bonuses and costs.
    With d = EE-to-handle distance (m), e = |target angle - valve angle| (rad) and g = grasped:

    ``Phi(s) = -distance_weight * min(d, 1) - turn_weight * min(e, 2 pi) + grasp_bonus * g``

    ``reward = Phi(s') - Phi(s) - effort_weight * effort - saturation_weight * saturation
    + success_bonus [on success] + reward_failure [on collision or leaving the workspace]``

    where a failure moves the agent into an absorbing state of potential
    ``Phi_min = -distance_weight - 2 pi turn_weight`` and costs ``failure_penalty``:
    ``reward_failure = Phi_min - Phi(s') - failure_penalty``. The return of an episode therefore
    telescopes to ``Phi(s_T) - Phi(s_0) + bonus - costs``; a failing one returns
    ``Phi_min - Phi(s_0) - failure_penalty - costs <= -failure_penalty``, while any episode
    that runs the full ``HORIZON`` = 1000 steps returns at least ``Phi_min - Phi(s_0) - 1000 *
    (effort_weight + saturation_weight)``. The constructor requires ``failure_penalty > 1000 *
    (effort_weight + saturation_weight)``, so **every failing episode returns less than every
    full-horizon one, holding the start pose included**.

    Scale (defaults): turn_weight 5, distance_weight 5, grasp_bonus 2, success_bonus 20,
    failure_penalty 20, effort_weight 0.005, saturation_weight 0.005. A step of 2 cm toward the
    handle pays +0.1; hovering costs about 1e-4 per step; the whole shaping of a success from
    the start (0.1-0.3 m away, quarter turn) is about 5 * 0.2 + 5 * pi/2 + 2 = 10.9, so the
    success bonus (20) is about twice the shaping and a successful episode returns about +31, a
    held one about 0 and a failure about -32 or less. ``info`` carries each term
    (``reward_distance``, ``reward_turn``, ``reward_grasp``, ``reward_effort``,
    ``reward_saturation``, ``reward_success``, ``reward_failure``; they sum to the reward) and
    ``potential``.

    ## Starting State

    As v0: the vehicle level and at rest, yaw +-0.1 rad and joints +-0.05 rad around the hover
    optimum, the EE 0.1-0.3 m from the handle away from the panel; the set-point at the start
    configuration; the current drawn per episode. ``reset(options=...)`` accepts
    ``"target_angle"`` (within +-4 pi rad), ``"current"`` (at most 5 m/s) and ``"ee_offset"``
    (the EE start handle + offset inside the workspace box) as v0; anything else, or a value
    outside those ranges, raises ``ValueError`` naming the option and its range.

    ## Episode End

    * terminated, success (``info["is_success"]``): grasped and |e| <= ``angle_tolerance``;
    * terminated, failure: a hull touches the panel, valve or seabed, or the vehicle leaves
      the workspace box;
    * truncated: after 1000 steps, by the TimeLimit of the registration
      (``gymnasium.make("uvms_gym/ValveTurn-v1")``). An env constructed directly
      (``ValveTurnV1Env()``) has no TimeLimit and never truncates.

    ``reset()`` returns an ``info`` with the same keys as ``step()`` (the reward terms 0).

    ## Arguments

    The arguments of ValveTurn-v0 (same names, meaning and bounds), with v1's defaults
    (:data:`V1_DEFAULTS`: ``control="setpoint"`` and the reward weights above);
    ``observe_current`` must be a bool.

    {ARGUMENTS}

    Copy and pickle: ``copy.deepcopy`` and (cloud)pickle give an env that steps bit-identically
    to the original (the controller's set-point and the task's episode state travel with it; the
    MuJoCo model is rebuilt from the spec and its state restored); a pickle is about 10 kB.

    ## Version History

    * v1 (revision, same id): ``controller`` (``"reference"``, the default; ``"spec"``: the gains of
      ValveTurn-v2, :class:`~uvms_gym.envs.valve_turn_v2.ValveTurnV2Env`), ``start`` (an explicit
      ``(eta, q)``) and ``policy`` (seeds the start's search); a spec whose nominal start solve
      fails gets its start from :func:`~uvms_gym.optim.multistart.find_configuration` instead of an
      error. The dynamics of every input accepted before are unchanged.
    * v1 (revision, same id): the arguments come from :class:`~uvms_gym.envs.valve_turn.ValveTurnOptions`
      (:data:`V1_DEFAULTS`); ``env.observation_structure`` names the observation's parts. Dynamics unchanged.
    * v1 (revision, same id): arguments and reset options bounded to physical ranges (as v0);
      the dynamics of every accepted input are unchanged.
    * v1 (revision, same id): ``scene`` argument (a shipped scene name, a TOML path or a
      :class:`~uvms_gym.scene.Scene`); set-point gains bounded per DOF by the zero-order-hold
      limits of :class:`~uvms_gym.envs.setpoint_controller.SetpointController`, so a light
      platform (the BlueROV2's Alpha 5 arm) no longer oscillates. Gains, and so the dynamics,
      are identical for the default spec and scene.
    * v1: potential-based reward (no pay for crashing: every failing episode returns less than
      holding still for the full horizon; v0's per-step -d_EE made a crash at -10 cheaper than
      hovering at about -200); the set-point offset in the observation (v0's set-point was
      hidden); ``info["is_success"]`` and ``info["potential"]``; ``reset()`` info has the
      ``step()`` keys; default ``control="setpoint"``; the set-point controller, task and
      physics are separate objects. Dynamics unchanged.
    * v0: initial version (:class:`~uvms_gym.envs.valve_turn.ValveTurnEnv`).
    """

    _task_cls = ValveTaskV1
    task: ValveTaskV1
    defaults: ClassVar[ValveTurnOptions] = V1_DEFAULTS
    __doc__ = with_arguments(__doc__, defaults)
    __signature__ = signature(defaults)

    def _check_options(self, o: ValveTurnOptions) -> None:
        if not isinstance(o.observe_current, (bool, np.bool_)):
            raise UserInputError(f"observe_current: expected True or False, got {o.observe_current!r}")
        super()._check_options(o)
        w = {k: float(v) for k, v in o.weights.items()}
        worst_costs = HORIZON * (w["effort_weight"] + w["saturation_weight"])
        if not w["failure_penalty"] > worst_costs:
            raise UserInputError(
                f"failure_penalty: must exceed {HORIZON} * (effort_weight + saturation_weight) = {worst_costs:g} "
                f"so that no failing episode returns more than a full one, got {w['failure_penalty']:g}"
            )

    def _get_reset_info(self) -> dict[str, Any]:
        sim, task = self.sim, self.task
        ee = sim.data.site_xpos[sim.site_ee]
        ev = StepEvents(
            dist=float(np.linalg.norm(task.handle - ee)),
            grasp_now=False,
            grasped=sim.grasped,
            angle=float(sim.valve_angle),
            err=task.prev_err,
            progress=0.0,
            success=False,
            collision=sim.hull_contact(),
            outside=False,
            effort=0.0,
            saturation=0.0,
        )
        return self._get_info(ev, np.zeros(sim.nu), dict.fromkeys(task.REWARD_TERMS, 0.0))

    def _get_info(self, ev: StepEvents, ctrl: np.ndarray, reward_info: dict[str, float]) -> dict[str, Any]:
        info = super()._get_info(ev, ctrl, reward_info)
        info["potential"] = self.task.prev_potential
        return info
