"""ValveTurn's start configuration: an explicit ``start``, a recorded optimum, the solve, and the
``policy`` that seeds the search; bad arguments are one-line errors naming the argument."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from uvms_gym.envs.valve_turn import DEFAULT_START, RECORDED_STARTS, ValveTurnEnv
from uvms_gym.envs.valve_turn_v1 import ValveTurnV1Env
from uvms_gym.errors import UserInputError
from uvms_gym.spec import load_spec, spec_hash


def test_an_explicit_start_is_the_start():
    eta, q = DEFAULT_START["girona500_arm5e"]
    eta2, q2 = eta + np.array([-0.1, 0.05, 0.0, 0.0, 0.0, 0.02]), q - 0.01
    env = ValveTurnV1Env(start=(eta2, q2))
    np.testing.assert_array_equal(env.task.start_eta, eta2)
    np.testing.assert_array_equal(env.task.start_q, q2)
    env.close()


@pytest.mark.parametrize(
    ("start", "match"),
    [
        ((np.zeros(6),), r"^start: expected \(eta, q\)"),
        ((np.zeros(5), np.zeros(4)), r"^start\[0\] \(eta\)"),
        ((np.zeros(6), np.zeros(3)), r"^start\[1\] \(q\)"),
        ((np.zeros(6), [0.0, 0.0, 2.0, 0.0]), r"^start\[1\] \(q\): joint 3 at 2 rad is outside its limits"),
        ((np.zeros(6), [np.nan, 0.0, 0.0, 0.0]), r"^start\[1\] \(q\)"),
    ],
)
def test_a_bad_start_is_a_one_line_error_naming_it(start, match):
    with pytest.raises(UserInputError, match=match) as e:
        ValveTurnEnv(start=start)
    assert "\n" not in str(e.value)


def test_a_bad_controller_is_refused():
    with pytest.raises(UserInputError, match=r"^controller: expected one of \['reference', 'spec'\]"):
        ValveTurnV1Env(controller="pid")


def test_a_policy_is_checked_against_the_spec():
    with pytest.raises(UserInputError, match="policy"):
        ValveTurnEnv(policy="no/such/policy")
    girona_policy = resources.files("uvms_gym") / "data" / "policies" / "warm_start"
    with pytest.raises(UserInputError, match="girona500_arm5e"):  # trained for another spec
        ValveTurnEnv(spec="bluerov2_heavy_alpha5", policy=str(girona_policy))


def test_recorded_starts_are_hovering_optima_at_the_valve():
    """Each recorded start puts the EE at the valve, pointing into the panel, for its spec and scene."""
    specs = {spec_hash(load_spec(n)): n for n in ("girona500_arm5e", "bluerov2_heavy_alpha5")}
    for (digest, scene), (eta, q) in RECORDED_STARTS.items():
        env = ValveTurnV1Env(spec=specs[digest], scene=scene)
        sim = env.sim
        p, R = sim.fk(eta, q)
        assert np.linalg.norm(p - sim.data.xpos[sim.body_valve]) < 1e-6 and R[0, 0] > 0.999
        np.testing.assert_array_equal(env.task.start_eta, eta)
        env.close()
