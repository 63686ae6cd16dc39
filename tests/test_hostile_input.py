"""Property tests with hostile input: malformed specs, task files, CLI arguments, env actions/options.

Whatever comes in, the package either returns a valid result or raises a
:class:`~uvms_gym.errors.UserInputError` (SpecError and TaskFileError are ones; exit status 2 at the
CLI) with a message naming the field.
Never another exception, never a NaN in an observation or a reward, and never a ``success`` whose
recomputed violation exceeds 1e-6.
"""

import contextlib
import copy
import io
import json
import math
import re
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import tomllib
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import uvms_gym
from uvms_gym.cli import main
from uvms_gym.errors import UserInputError
from uvms_gym.optim import HoverProblem, verify_configuration
from uvms_gym.spec import SpecError, spec_from_dict
from uvms_gym.tasks import TaskFileError, parse_tasks

DEFAULT = tomllib.loads((resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text())

scalars = st.one_of(
    st.booleans(),
    st.none(),
    st.text(max_size=5),
    st.sampled_from(["148.5", "nan", "1e400", "0"]),
    st.integers(-(10**500), 10**500),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e200, -1e200, 0.0, -1.0, 1e-300]),
)
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=3), inner, max_size=2),
    max_leaves=12,
)
FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _mutations():
    keys = [(s, k) for s, t in DEFAULT.items() if isinstance(t, dict) for k in t]
    return st.tuples(st.sampled_from(keys), values, st.sampled_from(["replace", "element"]))


@FAST
@given(mutation=_mutations())
def test_a_malformed_spec_is_refused_naming_its_key(mutation):
    (section, key), value, how = mutation
    data = copy.deepcopy(DEFAULT)
    target = data[section][key]
    if how == "element" and isinstance(target, list) and target:
        flat = target if not isinstance(target[0], list) else target[0]
        flat[0] = value
    else:
        data[section][key] = value
    try:
        spec = spec_from_dict(data)
    except SpecError as exc:
        message = str(exc)
        assert "\n" not in message
        assert f"{section}." in message or key in message, message
        return
    # Accepted: it is a real spec, and the numeric model works on it.
    p, R = uvms_gym.numeric_model(spec).fk(np.zeros(6), np.zeros(spec.n_joints))
    assert np.all(np.isfinite(p)) and np.all(np.isfinite(R))


task_entries = st.one_of(
    values,
    st.lists(
        st.fixed_dictionaries(
            {"pose": st.one_of(values, st.lists(scalars, min_size=6, max_size=6)), "w": scalars},
            optional={"force_axis": values, "moment_axis": values, "extra": values},
        ),
        max_size=3,
    ),
)


@FAST
@given(data=task_entries)
def test_a_malformed_task_list_is_refused_naming_the_entry(data):
    try:
        tasks = parse_tasks(data)
    except TaskFileError as exc:
        assert "\n" not in str(exc)
        assert str(exc).startswith(("task ", "a task file"))
        return
    for t in tasks:
        assert t.pose.shape == (6,) and np.all(np.isfinite(t.pose)) and 0 <= t.w <= 1
        assert np.linalg.norm(t.force_axis) == pytest.approx(1.0) and np.linalg.norm(t.moment_axis) == pytest.approx(
            1.0
        )


words = st.one_of(
    st.sampled_from(["0", "nan", "inf", "-1", "1e400", "x", "", "0.5", "--json", "2"]), st.text(max_size=4)
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    command=st.sampled_from(["solve", "spec", "tasks", "report"]),
    flag=st.sampled_from(["--pose", "--w", "--norm", "--start", "--solver", "--spec", "--n", "--out", "--json"]),
    args=st.lists(words, max_size=7),
)
def test_the_cli_answers_bad_arguments_with_exit_status_2(command, flag, args, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli")
    argv = [command, flag, *args]
    if command == "tasks":
        argv += ["--out", str(out / "t.json")]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse refuses with status 2
            code = exc.code
    assert code in (0, 2)
    if code == 2:
        assert err.getvalue().strip() and "Traceback" not in err.getvalue()


@pytest.fixture(scope="module")
def hover_env():
    import gymnasium as gym

    return gym.make("uvms_gym/HoverConfig-v1").unwrapped


@settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(action=st.one_of(values, st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=5, max_size=5)))
def test_hover_config_never_returns_nan(hover_env, action):
    hover_env.reset(seed=0)
    try:
        obs, reward, *_, info = hover_env.step(action)
    except UserInputError as exc:
        assert str(exc).startswith("action")
        return
    assert np.all(np.isfinite(obs)) and math.isfinite(reward)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(
    options=st.dictionaries(st.sampled_from(["pose", "w", "force_axis", "moment_axis", "bogus"]), values, max_size=3)
)
def test_hover_config_options_are_validated(hover_env, options):
    try:
        obs, info = hover_env.reset(seed=0, options=options)
    except UserInputError as exc:
        assert str(exc).startswith("options")
        return
    assert np.all(np.isfinite(obs))


@pytest.fixture(scope="module")
def valve_env():
    from uvms_gym.envs.valve_turn import ValveTurnEnv

    return ValveTurnEnv(control="setpoint")


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(
    options=st.dictionaries(st.sampled_from(["target_angle", "current", "ee_offset", "bogus"]), values, max_size=2),
    action=st.one_of(values, st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=5, max_size=5)),
)
def test_valve_turn_never_returns_nan(valve_env, options, action):
    try:
        obs, _ = valve_env.reset(seed=0, options=options)
    except UserInputError as exc:
        assert str(exc).startswith("options")
        return
    assert np.all(np.isfinite(obs))
    try:
        obs, reward, *_ = valve_env.step(action)
    except UserInputError as exc:
        assert str(exc).startswith("action")
        return
    assert np.all(np.isfinite(obs)) and math.isfinite(reward)


@pytest.mark.parametrize("kwargs", [{"target_angle": math.nan}, {"target_angle": "1.5"}, {"turn_weight": True}])
def test_valve_turn_refuses_bad_kwargs(kwargs):
    from uvms_gym.envs.valve_turn import ValveTurnEnv

    with pytest.raises(UserInputError, match=next(iter(kwargs))):
        ValveTurnEnv(**kwargs)


@pytest.fixture(scope="module")
def problem(spec):
    return HoverProblem(spec)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(
    pose=st.tuples(
        st.floats(-1.5, 0.6),
        st.floats(-1, 1),
        st.floats(-0.8, 0.8),
        st.floats(-3.2, 3.2),
        st.floats(-1, 1),
        st.floats(-3.2, 3.2),
    ),
    w=st.sampled_from([0.0, 0.5, 0.9, 1.0]),
)
def test_a_success_is_verified_when_recomputed(problem, pose, w):
    sol = problem.solve(list(pose), w=w)
    if not sol.success:
        return
    report = verify_configuration(problem.numeric, sol.eta, sol.q, sol.lam, pose, sol.thrust)
    assert report.max_violation <= 1e-6
    assert pose[0] <= problem.scene.panel_x


def test_w_true_and_string_poses_are_refused(problem):
    with pytest.raises(UserInputError, match="^w"):
        problem.solve([0] * 6, w=True)
    with pytest.raises(UserInputError, match="^pose"):
        problem.solve(["0"] * 6)


def test_an_absurd_arm_length_is_refused_at_the_cli(tmp_path, capsys):
    text = (resources.files("uvms_gym") / "data" / "girona500_arm5e.toml").read_text()
    data = tomllib.loads(text)
    data["arm"]["dh"][1][2] = 1e200
    path = tmp_path / "bad.toml"
    path.write_text(_toml(data))
    assert main(["spec", "--spec", str(path)]) == 2
    assert "arm.dh" in capsys.readouterr().err


def _toml(data: dict) -> str:
    """A minimal TOML writer for the spec's tables (strings, numbers, nested lists)."""
    lines = []
    for key, value in data.items():
        if not isinstance(value, dict):
            lines.append(f"{key} = {json.dumps(value)}")
    for key, table in data.items():
        if isinstance(table, dict):
            lines.append(f"[{key}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


# --- the CLI on inputs that are not regular files, and URDF numbers as urdfdom reads them ---
_CLI_ON_DEV_ZERO = """
import contextlib, io, json, resource, sys
resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))  # a regression fails here, not the machine
from uvms_gym.cli import main
out = []
for argv in (["spec", "--spec", "/dev/zero"], ["tasks", "--n", "2", "--distribution", "/dev/zero", "--out", sys.argv[1]]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except BaseException as exc:
            code = type(exc).__name__
    out.append([code, err.getvalue()])
print(json.dumps(out))
"""


def test_the_cli_refuses_dev_zero_as_a_spec_or_distribution(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-c", _CLI_ON_DEV_ZERO, str(tmp_path / "t.json")], capture_output=True, text=True, timeout=120
    )
    (spec_code, spec_err), (tasks_code, tasks_err) = json.loads(proc.stdout.splitlines()[-1])
    assert spec_code == 2 and spec_err.startswith("uvms-gym: error: spec file '/dev/zero': not a regular file")
    assert tasks_code == 2 and "distribution file '/dev/zero': not a regular file" in tasks_err
    assert "Traceback" not in spec_err + tasks_err and not (tmp_path / "t.json").exists()


TOY_URDF = (Path(__file__).parent / "models" / "data" / "toy5_arm.urdf").read_text()
_DECIMAL = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
urdf_tokens = st.one_of(
    st.sampled_from(
        ["1_2", "nan", "-inf", "infinity", "0x10", "1e8", "1e300", "1e-300", "+.5", "5.", "1e", "٣", "1,5"]
    ),
    st.from_regex(r"[+-]?[0-9_]{0,4}\.?[0-9_]{0,3}([eE][+-]?[0-9]{1,3})?", fullmatch=True),
    st.text(max_size=4),
)


@FAST
@given(token=urdf_tokens)
def test_a_urdf_number_is_a_bounded_decimal_or_refused_naming_its_attribute(tmp_path_factory, token):
    from tests.models.test_urdf import DATA, TOY_VOLUMES, _shipped, _urdf_arm

    if any(c in token for c in "<&\"'\x00") or any(not c.isprintable() for c in token):
        return  # not an attribute value XML can carry
    path = tmp_path_factory.mktemp("urdf") / "arm.urdf"
    path.write_text(TOY_URDF.replace('xyz="0.25 0 0"', f'xyz="0.25 {token} 0"'))
    raw = _urdf_arm(_shipped("girona500_arm5e"), str(path), "base_link", "tool", TOY_VOLUMES, joint_damping=[1.0] * 5)
    try:
        spec = spec_from_dict(raw, base_dir=DATA)
    except SpecError as exc:
        assert str(exc).startswith("arm.urdf: joint 'j3'.origin.xyz: ") and "\n" not in str(exc), str(exc)
        return
    # accepted: one plain decimal token, read as Python reads it, within the spec's magnitude bound
    assert _DECIMAL.fullmatch(token.strip()) and abs(float(token)) <= 1e6, token
    y = spec.arm.chain.after[1][1, 3]  # j3's origin sits in link 2's frame -> link 3 transform
    assert y == float(token)
