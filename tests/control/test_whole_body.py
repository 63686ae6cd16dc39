"""Whole-body controller: within limits at any state, statics feed-forward exact, station keeping stable."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uvms_gym.control import Setpoint, WholeBodyController
from uvms_gym.envs._valve_sim import ValveSim
from uvms_gym.envs.valve_turn import DEFAULT_START
from uvms_gym.geometry import so3_log
from uvms_gym.optim import HoverProblem


@pytest.fixture(scope="module")
def sim(spec):
    return ValveSim(spec)


@pytest.fixture(scope="module")
def ctl(sim):
    return WholeBodyController(sim, dt=0.02)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_commands_never_exceed_limits(sim, ctl, seed):
    rng = np.random.default_rng(seed)
    spec = sim.spec
    lo, hi = spec.arm.joint_lower, spec.arm.joint_upper
    eta = np.concatenate([rng.uniform(-3, 1, 3), rng.uniform(-0.6, 0.6, 2), rng.uniform(-np.pi, np.pi, 1)])
    q = rng.uniform(lo, hi)
    sim.set_state(eta, q, rng.normal(scale=1.0, size=6 + spec.n_joints))
    sp = Setpoint(
        eta=eta + rng.normal(scale=2.0, size=6),
        q=rng.uniform(lo - 1, hi + 1),
        lam=rng.uniform(0, 500, 2),
    )
    ctl.reset()
    ctl._iv, ctl._iq = rng.normal(scale=50, size=6), rng.normal(scale=50, size=spec.n_joints)  # wound-up state
    c = ctl.command(sp)
    assert np.all(c.ctrl >= ctl.ctrl_lo) and np.all(c.ctrl <= ctl.ctrl_hi)
    assert np.all(c.ctrl >= sim.model.actuator_ctrlrange[:, 0]) and np.all(c.ctrl <= sim.model.actuator_ctrlrange[:, 1])
    assert c.thrust_fraction <= 1.0 + 1e-12 and c.torque_fraction <= 1.0 + 1e-12


def test_feed_forward_holds_the_optimum_still(spec, sim, ctl):
    """At an optimum with the EE wrench applied, the feed-forward alone balances it (thesis eq. 3.2)."""
    sol = HoverProblem(spec, w=1.0).solve(np.zeros(6))
    assert sol.success
    sim.current = np.zeros(3)
    sim.set_state(sol.eta, sol.q)
    ctl.reset()
    c = ctl.command(Setpoint(sol.eta, sol.q, sol.lam))
    assert c.allocation.exact and not c.saturated
    np.testing.assert_allclose(c.ctrl[: spec.n_thrusters], sol.thrust, atol=1e-6)
    _, R_E = sim.fk(sol.eta, sol.q)
    h = np.concatenate([sol.lam[0] * R_E[:, 0], sol.lam[1] * R_E[:, 0]])
    acc = sim.accelerations(c.ctrl, ee_wrench=h)
    acc[3] = 0.0  # roll is unactuated: its balance is the NLP's equality, checked by the allocation
    assert np.abs(acc).max() < 1e-6
    assert abs(float(c.allocation.unactuated[0])) < 1e-6


@pytest.mark.parametrize("compensate", [True, False])
def test_station_keeping_against_a_current(spec, sim, compensate):
    """PID holds the vehicle against a 0.22 m/s current; the arm absorbs the passive roll at the EE."""
    ctl = WholeBodyController(sim, dt=0.02, compensate_unactuated=compensate)
    eta, q = DEFAULT_START["girona500_arm5e"]
    sim.reset_physics()
    sim.set_state(eta, q)
    sim.current = np.array([0.2, -0.1, 0.0])
    sp = Setpoint(eta + np.array([0.05, -0.05, 0.03, 0, 0, 0.05]), np.clip(q + 0.03, None, spec.arm.joint_upper - 0.01))
    for _ in range(600):  # 12 s at 50 Hz
        c = ctl.command(sp)
        sim.advance(c.ctrl, 10)
    sim.current = np.zeros(3)
    e, qq, z = sim.state()
    assert np.linalg.norm(e[:3] - sp.eta[:3]) < 0.005 and abs(e[5] - sp.eta[5]) < 0.005
    assert np.abs(z).max() < 0.01
    assert abs(e[3]) > 0.01  # the roll is passive: the arm's weight rolls the vehicle
    p_sp, R_sp = sim.fk(sp.eta, sp.q)
    p, R = sim.fk(e, qq)
    angle = np.linalg.norm(so3_log(R_sp.T @ R))
    if compensate:  # the arm and the actuated vehicle axes keep the EE on the set-point's pose
        assert np.linalg.norm(p - p_sp) < 0.003 and angle < 0.003
    else:  # the EE tilts with the roll
        assert angle > 0.01


def _heavier(k: float):
    """The Girona500 with every mass, volume, damping and actuator limit times k: the same accelerations."""
    from importlib import resources

    import tomllib

    from uvms_gym.spec import spec_from_dict

    data = tomllib.loads((resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text())
    v, t, a = data["vehicle"], data["thrusters"], data["arm"]
    for table, keys in (
        (v, ("mass", "volume", "inertia", "added_mass", "linear_damping", "quadratic_damping")),
        (t, ("u_min", "u_max")),
        (a, ("link_mass", "link_volume", "torque_limits", "joint_damping")),
    ):
        for key in keys:
            table[key] = np.multiply(table[key], k).tolist()
    data["name"] = "heavy_copy"
    return spec_from_dict(data)


def test_gains_follow_the_platform_up_as_well_as_down(spec):
    """Pole placement on the platform's own inertia, damping and limits: a platform k times as heavy with k
    times the actuators gets k times every gain and integrator bound (the loops' poles stay where they were)."""
    from uvms_gym.control.whole_body import Gains

    k = 12.0
    eta, q = DEFAULT_START["girona500_arm5e"]
    gains = []
    for s in (spec, _heavier(k)):
        sim = ValveSim(s)
        sim.set_state(eta, q)
        gains.append(Gains.from_dynamics(sim, 0.02))
    for name, value in gains[0].__dict__.items():
        np.testing.assert_allclose(getattr(gains[1], name), k * value, rtol=1e-6, atol=1e-9, err_msg=name)
    g = gains[0]
    assert g.kp_v[3] == g.kd_v[3] == g.ki_v[3] == 0.0  # the Girona500's roll: no thruster acts on it
    assert np.all(g.ki_v[[0, 1, 2, 4, 5]] > 0) and np.all(g.ki_q > 0)  # integral action on every driven DOF


def _arm_radius(sim, gains, eta, q, dt):
    """Spectral radius of the arm's coupled sampled PID loop at (eta, q) under ``gains``."""
    from uvms_gym.control.whole_body import _inertia, _qpos
    from uvms_gym.envs.setpoint_controller import hold_spectral_radius

    dofs = np.r_[np.arange(sim.dof_vehicle, sim.dof_vehicle + 6), sim.dof_joints]
    B = _inertia(sim, _qpos(sim, eta, q), dofs)[6:, 6:]
    return hold_spectral_radius(B, sim.model.dof_damping[sim.dof_joints], dt, gains.kp_q, gains.kd_q, gains.ki_q)


def test_the_arms_gains_stay_stable_at_the_configurations_the_plan_visits():
    """A 6-joint arm placed at its start configuration goes unstable elsewhere on its approach (the inertia
    coupling moves): given those configurations, the gains keep half their contraction there."""
    from uvms_gym.control.whole_body import Gains
    from uvms_gym.envs.setpoint_controller import RHO_MAX
    from uvms_gym.spec import load_spec

    sim = ValveSim(load_spec("rexrov2_oberon7"), scene="rexrov2_oberon7")
    level = np.zeros(6)
    start, later = (
        np.array([-0.356, 1.397, 0.083, -1.506, -0.063, -1.594]),
        np.array([-0.251, 0.958, 0.353, -0.869, 0.152, -2.167]),
    )
    sim.set_state(level, start)
    placed = Gains.from_dynamics(sim, 0.02)
    assert _arm_radius(sim, placed, level, later, 0.02) > 1.0  # unstable where the arm goes next
    checked = Gains.from_dynamics(sim, 0.02, configurations=[(level, later)])
    design = _arm_radius(sim, checked, level, start, 0.02)
    assert _arm_radius(sim, checked, level, later, 0.02) <= max(RHO_MAX, 1.0 - 0.5 * (1.0 - design)) + 1e-12


def test_the_integrators_remove_an_offset_larger_than_their_band(spec, sim):
    """A current whose drag exceeds Kp * INTEGRATION_BAND pushes the vehicle beyond the band; the integrators
    still take it (at a bounded rate) and bring the vehicle back, instead of freezing with the PD's offset."""
    from uvms_gym.control.whole_body import INTEGRATION_BAND

    ctl = WholeBodyController(sim, dt=0.02)
    eta, q = DEFAULT_START["girona500_arm5e"]
    sim.reset_physics()
    sim.set_state(eta, q)
    sim.current = np.array([0.3, -0.3, 0.0])
    sp = Setpoint(eta, q)
    far = 0.0
    for k in range(1000):  # 20 s at 50 Hz
        sim.advance(ctl.command(sp).ctrl, 10)
        if k < 250:
            far = max(far, float(np.linalg.norm(sim.state()[0][:2] - eta[:2])))
    sim.current = np.zeros(3)
    assert far > 1.5 * INTEGRATION_BAND  # the current does push the vehicle beyond the band
    assert np.linalg.norm(sim.state()[0][:3] - eta[:3]) < 0.005


def _ramp_lag(sim, ctl, v: float, rate: bool) -> float:
    """Distance between a set-point moving at ``v`` m/s along {I} y and the vehicle after 4 s of it."""
    eta, q = DEFAULT_START["girona500_arm5e"]
    sim.reset_physics()
    sim.set_state(eta, q)
    sim.current = np.zeros(3)
    ctl.reset()
    r = np.zeros(6 + sim.spec.n_joints)
    r[1] = v
    for k in range(200):  # 4 s at 50 Hz
        e = eta + np.array([0.0, v * 0.02 * k, 0, 0, 0, 0])
        sim.advance(ctl.command(Setpoint(e, q, rate=r if rate else None)).ctrl, 10)
    return float(np.linalg.norm(sim.state()[0][:3] - (eta[:3] + [0.0, v * 0.02 * 200, 0.0])))


def test_a_moving_set_point_is_tracked_without_the_derivative_lag(sim):
    """With the set-point's rate fed forward the vehicle follows a plan moving at 5 cm/s; with the derivative
    on the measured velocity alone it lags it by about (Kd + D) v / Kp."""
    ctl = WholeBodyController(sim, dt=0.02)
    v = 0.05
    lag = max(ctl.gains.kd_v[:3] / ctl.gains.kp_v[:3]) * v  # the largest of the translational lags
    assert _ramp_lag(sim, ctl, v, rate=False) > 0.3 * lag
    assert _ramp_lag(sim, ctl, v, rate=True) < 0.1 * lag
