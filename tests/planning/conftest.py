import numpy as np
import pytest

from uvms_gym.eval.case_studies import CASES
from uvms_gym.optim import HoverProblem
from uvms_gym.planning import ee_path

CASE1_START = np.array(CASES[1].start_pose, dtype=float)
CASE1_GOAL = np.array(CASES[1].goal_pose, dtype=float)


@pytest.fixture(scope="package")
def problem(spec):
    return HoverProblem(spec, w=0.9)


@pytest.fixture(scope="package")
def case1_path():
    return ee_path(CASE1_START, CASE1_GOAL, 100)


@pytest.fixture(scope="package")
def case1_resolve(problem, case1_path):
    from uvms_gym.planning import plan

    return plan(problem, case1_path, method="resolve", w=0.9)
