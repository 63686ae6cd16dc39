"""Shared fixtures: the spec under test (every shipped spec, or a user's), the Girona500 spec, random configurations.

``spec`` is the default (Girona500) spec, except in tests marked ``every_spec``: those run once per
shipped spec in ``uvms_gym/data`` and, when ``UVMS_GYM_SPEC=FILE`` is set, on that file too
(``UVMS_GYM_SPEC=my_uvms.toml make test``). Tests that depend on the Girona500's numbers use
``girona`` instead of ``spec``.
"""

import os
from importlib import resources

os.environ.setdefault("MUJOCO_GL", "osmesa")

import numpy as np
import pytest

import uvms_gym
from uvms_gym.spec import DEFAULT_SPEC

SHIPPED_SPECS = sorted(
    p.name[: -len(".toml")] for p in (resources.files("uvms_gym") / "data").iterdir() if p.name.endswith(".toml")
)


def spec_names() -> list[str]:
    """The specs an ``every_spec`` test runs on: every shipped spec, then ``$UVMS_GYM_SPEC`` if set."""
    user = os.environ.get("UVMS_GYM_SPEC")
    return SHIPPED_SPECS + ([user] if user else [])


def pytest_configure(config):
    config.addinivalue_line("markers", "every_spec: run on every shipped spec (and $UVMS_GYM_SPEC) as `spec`")


def pytest_generate_tests(metafunc):
    if "spec" in metafunc.fixturenames and metafunc.definition.get_closest_marker("every_spec"):
        names = spec_names()
        metafunc.parametrize("spec", names, ids=[os.path.basename(n) for n in names], indirect=True, scope="session")


@pytest.fixture(scope="session")
def spec(request):
    """The spec under test: the default one, or (``every_spec`` tests) each of :func:`spec_names`."""
    return uvms_gym.load_spec(getattr(request, "param", DEFAULT_SPEC))


@pytest.fixture(scope="session")
def girona():
    """The Girona500 + ARM 5E spec, for tests of its own numbers (thesis geometry, 5 thrusters, 4 joints)."""
    return uvms_gym.load_spec("girona500_arm5e")


def random_configurations(spec, n, seed=0, attitude=0.5):
    """Random (eta, q) pairs: positions within a few metres, roll/pitch/yaw wide, q in limits."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        eta = np.concatenate(
            [rng.uniform(-3, 3, 3), rng.uniform(-attitude, attitude, 2), rng.uniform(-np.pi, np.pi, 1)]
        )
        q = rng.uniform(spec.arm.joint_lower, spec.arm.joint_upper)
        out.append((eta, q))
    return out
