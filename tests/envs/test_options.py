"""Env options: one defaults table per env version feeds the constructor, the signature and the docs."""

from __future__ import annotations

import inspect
from dataclasses import fields

import pytest

from uvms_gym.envs.hover_config import HOVER_DEFAULTS, HoverConfigEnv
from uvms_gym.envs.valve_turn import V0_DEFAULTS, WEIGHT_NAMES, ValveTurnEnv
from uvms_gym.envs.valve_turn_v1 import V1_DEFAULTS, V1_WEIGHTS, ValveTurnV1Env
from uvms_gym.envs.valve_turn_v2 import V2_DEFAULTS, ValveTurnV2Env

ENVS = [
    (ValveTurnEnv, V0_DEFAULTS),
    (ValveTurnV1Env, V1_DEFAULTS),
    (ValveTurnV2Env, V2_DEFAULTS),
    (HoverConfigEnv, HOVER_DEFAULTS),
]


def test_v1_changes_only_the_control_mode_and_the_weights():
    changed = V1_DEFAULTS.changed(V0_DEFAULTS)
    assert changed.pop("control") == "setpoint"
    assert changed == {k: v for k, v in V1_WEIGHTS.items() if v != getattr(V0_DEFAULTS, k)}
    assert set(V1_WEIGHTS) == set(WEIGHT_NAMES)


def test_v2_changes_only_the_controller():
    assert V2_DEFAULTS.changed(V1_DEFAULTS) == {"controller": "spec"}
    assert V1_DEFAULTS.controller == V0_DEFAULTS.controller == "reference"


@pytest.mark.parametrize(("cls", "defaults"), ENVS)
def test_signature_and_arguments_table_come_from_the_defaults(cls, defaults):
    params = inspect.signature(cls).parameters
    assert list(params) == [f.name for f in fields(defaults)]
    assert all(p.default == getattr(defaults, name) for name, p in params.items())
    doc = cls.__doc__
    assert "{ARGUMENTS}" not in doc
    for section in ("## Description", "## Action Space", "## Observation Space", "## Rewards", "## Episode End"):
        assert section in doc
    args = doc[doc.index("## Arguments") :]
    for f in fields(defaults):
        assert f"| ``{f.name}`` |" in args, f.name


def test_binding_a_call():
    bind = V0_DEFAULTS.bind
    assert bind("Env", ("girona500_arm5e", "setpoint"), {"frame_skip": 10}).control == "setpoint"
    assert bind("Env", (), {}) == V0_DEFAULTS
    with pytest.raises(TypeError, match=r"Env\(\) got an unexpected keyword argument 'frame_skips'"):
        bind("Env", (), {"frame_skips": 3})
    with pytest.raises(TypeError, match="multiple values for argument 'control'"):
        bind("Env", ("girona500_arm5e", "torque"), {"control": "setpoint"})
    with pytest.raises(TypeError, match="positional"):
        bind("Env", tuple(range(len(fields(V0_DEFAULTS)) + 1)), {})


def test_the_env_keeps_its_bound_options_and_v1_its_defaults():
    env = ValveTurnV1Env(turn_weight=4.0)
    try:
        assert env.options == V1_DEFAULTS.bind("x", (), {"turn_weight": 4.0})
        assert env.control == "setpoint" and env.weights["turn_weight"] == 4.0
        assert env.weights["distance_weight"] == V1_WEIGHTS["distance_weight"]
    finally:
        env.close()
    with pytest.raises(TypeError, match="unexpected keyword argument 'turn_weigth'"):
        ValveTurnEnv(turn_weigth=1.0)
