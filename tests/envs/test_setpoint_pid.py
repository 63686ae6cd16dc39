"""The set-point controller's gains from the spec (``controller="spec"``, ValveTurn-v2's default):
pole placement that scales with the platform, integral action, anti-windup, the integral as state."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from uvms_gym.envs._valve_sim import ValveSim
from uvms_gym.envs.setpoint_controller import (
    RHO_MAX,
    SetpointController,
    hold_spectral_radius,
    saturation_bandwidth,
    spec_gains,
    wrench_capacity,
)
from uvms_gym.envs.valve_turn_v2 import ValveTurnV2Env
from uvms_gym.spec import load_spec

from .helpers import assert_same, scaled_spec

HOLD = 0.04  # s, the default env step


def test_a_heavy_dof_gets_a_triple_pole_at_its_saturation_bandwidth():
    m, d, cap, lead = 207.5, 0.0, 190.0, 0.3
    kp, kd, ki = spec_gains([m], [d], [cap], lead, HOLD)
    omega = float(saturation_bandwidth([m], [d], [cap], lead)[0])
    np.testing.assert_allclose(np.roots([m, d + kd[0], kp[0], ki[0]]), -omega, rtol=1e-3)
    assert kp[0] * lead == pytest.approx(cap)  # an error of one lead uses exactly the capacity


def test_gains_scale_with_the_platform_up_as_well_as_down():
    m, d, cap, lead = np.array([207.5, 50.7]), np.array([0.0, 130.0]), np.array([190.0, 49.0]), np.array([0.3, 0.5])
    base = spec_gains(m, d, cap, lead, HOLD)
    for k in (1 / 20, 20.0):
        for g, g0 in zip(spec_gains(k * m, k * d, k * cap, lead, HOLD), base, strict=True):
            np.testing.assert_allclose(g, k * g0, rtol=1e-12)


def test_a_light_damped_joint_is_bounded_by_the_hold():
    # The BlueROV2's Alpha 5 wrist: I / c = 0.5 ms << T, saturation alone would allow omega = 90 rad/s.
    m, d, cap, lead = 1e-4, 0.2, 9.0, 0.5
    kp, kd, ki = spec_gains([m], [d], [cap], lead, HOLD)
    assert kp[0] * lead < 0.9 * cap  # the hold, not the capacity, bounds it
    assert hold_spectral_radius(m, d, HOLD, kp, kd, ki) <= RHO_MAX


def test_wrench_capacity_of_the_default_thrusters():
    spec = load_spec()
    t = spec.thrusters
    cap = wrench_capacity(t.tcm, np.full(t.tcm.shape[1], -104.659), np.full(t.tcm.shape[1], 95.122))
    # Two surge thrusters, one sway thruster, two heave thrusters; yaw through the surge pair (0.518 m apart).
    np.testing.assert_allclose(cap[[0, 1, 2, 5]], [2 * 95.122, 95.122, 2 * 95.122, 2 * 95.122 * 0.259], rtol=1e-9)
    assert cap[3] == 0.0  # roll: no thruster makes it


def test_a_heavier_platform_gets_stiffer_gains_than_the_reference():
    """The reference gains only ever scale down; the spec's grow with the thrust of a 2 t vehicle."""
    big = SetpointController(ValveSim(scaled_spec()), hold=HOLD, gains="spec")
    small = SetpointController(ValveSim(load_spec()), hold=HOLD, gains="spec")
    assert np.all(big.kp_vehicle[:3] > 5 * SetpointController.KP_VEHICLE[:3])
    np.testing.assert_allclose(big.kp_vehicle[:3] / small.kp_vehicle[:3], 15.0, rtol=1e-9)  # thrust x15
    assert np.all(big.kp_q > small.kp_q)
    reference = SetpointController(ValveSim(scaled_spec()), hold=HOLD)
    assert np.all(reference.kp_vehicle <= SetpointController.KP_VEHICLE)


def _hold(env, steps: int) -> list[float]:
    for _ in range(steps):
        _, _, terminated, _, _ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert not terminated
    return env.controller.offset()


@pytest.mark.parametrize("integral", [True, False])
def test_integral_action_leaves_no_offset_under_a_constant_current(integral):
    env = ValveTurnV2Env(current_sigma=0.0)
    env.reset(seed=0, options={"current": [0.3, 0.2, 0.0]})
    if not integral:
        env.controller._ki_hold[:] = 0.0  # the same loop as a PD
    offset = np.linalg.norm(_hold(env, 500)[:3])
    if integral:
        assert offset < 1e-3
        assert np.abs(env.controller.integral_body()[:3]).max() > 1.0  # N: it holds the current's drag
    else:
        assert offset > 1e-2
    env.close()


def test_the_integral_stops_at_saturation():
    """A current the thrusters cannot hold: the integral does not wind up to the clamp."""
    env = ValveTurnV2Env(current_sigma=0.0)
    env.reset(seed=0)
    yaw = env.sim.state()[0][5]
    env.reset(seed=0, options={"current": [-1.5 * np.cos(yaw), -1.5 * np.sin(yaw), 0.0]})  # 330 N of surge drag
    c = env.controller
    for _ in range(100):
        _, _, terminated, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert np.all(np.abs(c.integral_body()) <= c.capacity * (1 + 1e-12))
        if terminated:
            break
    assert np.any(info["ctrl"][: env.p] <= env.sim.ctrl_lo[: env.p])  # saturated
    assert abs(c.integral_body()[0]) < 0.5 * c.capacity[0]
    env.close()


def test_the_integral_is_state_observed_reset_copied_and_pickled():
    env = ValveTurnV2Env()
    parts = env.observation_structure
    assert parts["setpoint_integral"].stop - parts["setpoint_integral"].start == 6 + env.n
    obs, _ = env.reset(seed=3, options={"current": [0.3, 0.1, 0.0]})
    assert np.all(obs[parts["setpoint_integral"]] == 0.0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        obs, *_ = env.step(rng.uniform(-0.3, 0.3, env.action_space.shape).astype(np.float32))
    c = env.controller
    assert np.any(c.integral != 0.0)
    scaled = np.divide(c.integral_body(), c.capacity, out=np.zeros(6 + env.n), where=c.capacity > 0)
    np.testing.assert_allclose(obs[parts["setpoint_integral"]], scaled.astype(np.float32))
    clones = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    for clone in clones:
        np.testing.assert_array_equal(clone.controller.integral, c.integral)
    actions = rng.uniform(-1, 1, (20, *env.action_space.shape)).astype(np.float32)
    runs = []
    for e in [env, *clones]:
        runs.append([e.step(a)[:4] for a in actions])
    for run in runs[1:]:
        for (o, r, t, tr), (o0, r0, t0, tr0) in zip(run, runs[0], strict=True):
            assert_same(o, o0)
            assert (r, t, tr) == (r0, t0, tr0)
    env.reset(seed=4)
    assert np.all(env.controller.integral == 0.0)
    for e in [env, *clones]:
        e.close()


def test_the_v1_default_and_its_reference_controller_are_unchanged():
    from uvms_gym.envs.valve_turn_v1 import ValveTurnV1Env

    env = ValveTurnV1Env()
    assert env.options.controller == "reference" and np.all(env.controller.ki_q == 0.0)
    assert "setpoint_integral" not in env.observation_structure
    env.close()


def _expert_succeeds(env, seed: int) -> bool:
    from uvms_gym.train.expert import make_expert

    expert = make_expert(env)
    obs, _ = env.reset(seed=seed)
    for _ in range(1000):
        obs, _, terminated, _, info = env.step(expert(obs))
        if terminated:
            break
    return bool(info["is_success"])


@pytest.mark.parametrize("platform", ["girona500_arm5e", "bluerov2_heavy_alpha5"])
def test_the_expert_succeeds_on_v2(platform):
    kwargs = {} if platform == "girona500_arm5e" else {"spec": platform, "scene": platform}
    env = ValveTurnV2Env(**kwargs)
    assert all(_expert_succeeds(env, seed) for seed in (0, 1))
    env.close()


@pytest.mark.slow
def test_a_work_class_rov_holds_still_and_the_expert_succeeds():
    """The shipped work-class ROV (2 t): zero action under the seeded current keeps the EE within 3 cm."""
    env = ValveTurnV2Env(spec="rexrov2_oberon7", scene="rexrov2_oberon7")
    sim = env.sim
    for seed in range(3):
        env.reset(seed=seed)
        ee0 = sim.data.site_xpos[sim.site_ee].copy()
        for _ in range(100):
            _, _, terminated, _, _ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
            assert not terminated
            assert np.linalg.norm(sim.data.site_xpos[sim.site_ee] - ee0) < 0.03
    assert all(_expert_succeeds(env, seed) for seed in range(3))
    env.close()
