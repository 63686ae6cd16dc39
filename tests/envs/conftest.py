"""Shared env fixtures: one env per module and mode, so the expensive construction happens once.

Module-scoped: a test that changes an env's state resets it first (every fixture is used that way).
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def hover_env():
    """A default ``HoverConfigEnv`` (HoverConfig-v1's class, no wrappers)."""
    from uvms_gym.envs.hover_config import HoverConfigEnv

    e = HoverConfigEnv()
    yield e
    e.close()


@pytest.fixture(scope="module")
def torque_env():
    """ValveTurn-v0's class in torque mode (no TimeLimit: constructed directly)."""
    from uvms_gym.envs.valve_turn import ValveTurnEnv

    e = ValveTurnEnv()
    yield e
    e.close()


@pytest.fixture(scope="module")
def setpoint_env():
    """ValveTurn-v0's class in set-point mode."""
    from uvms_gym.envs.valve_turn import ValveTurnEnv

    e = ValveTurnEnv(control="setpoint")
    yield e
    e.close()
