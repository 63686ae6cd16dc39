import os

os.environ.setdefault("MUJOCO_GL", "osmesa")

import numpy as np
import pytest

import uvms_gym


@pytest.fixture(scope="session")
def spec():
    return uvms_gym.load_spec()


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
