"""Shared fixtures of the control tests: the optimal-configuration intervention and its env (one per module)."""

import pytest

from uvms_gym.control.intervention import Intervention


@pytest.fixture(scope="module")
def optimal(spec):
    return Intervention(spec, "optimal")


@pytest.fixture(scope="module")
def env(optimal):
    e = optimal.make_env()
    yield e
    e.close()
