"""Valve and grasp physics: Coulomb stiction on the hinge, a grasp that carries the wrist's moment."""

import mujoco
import numpy as np
import pytest

from uvms_gym.control.valve import set_valve_friction, stiffen_grasp
from uvms_gym.envs._valve_sim import ValveSim
from uvms_gym.envs.valve_turn import DEFAULT_START


@pytest.fixture
def sim(spec):
    s = ValveSim(spec)
    eta, q = DEFAULT_START["girona500_arm5e"]
    s.set_state(eta, q)
    return s


@pytest.mark.parametrize("load, moves", [(0.5, False), (0.95, False), (1.2, True)])
def test_valve_friction_is_coulomb(sim, load, moves):
    friction = 6.0
    assert set_valve_friction(sim, friction) == friction
    m, d = sim.model, sim.data
    for _ in range(500):  # 1 s
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[sim.valve_dadr] = load * friction
        mujoco.mj_step(m, d)
    assert (abs(sim.valve_angle) > 0.1) == moves


def test_bad_friction_is_refused(sim):
    with pytest.raises(ValueError, match="valve_friction"):
        set_valve_friction(sim, -1.0)


def test_stiff_grasp_carries_the_wrist_moment(sim):
    set_valve_friction(sim, 50.0)  # the valve cannot turn: the wrist's moment loads the weld
    stiffen_grasp(sim)
    sim.attach()
    ctrl = np.zeros(sim.nu)
    ctrl[-1] = 10.0  # the ARM 5E wrist's limit
    sim.advance(ctrl, 500)
    mujoco.mj_forward(sim.model, sim.data)
    rows = sim.data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    twist = np.linalg.norm(sim.data.efc_pos[rows][3:])
    assert twist < 0.01  # rad: the default weld twists ~0.4 rad here
