"""MujocoModel copies and pickles: they step bit-identically to the original, are independent and small."""

import copy
import pickle

import mujoco
import numpy as np
import pytest

from uvms_gym.models.mujoco_model import MujocoModel
from uvms_gym.spec import load_spec

SPEC = load_spec()
N = SPEC.n_joints


class Welded(MujocoModel):
    """A subclass built with a closure ``customize`` whose weld is edited and switched on at run time (as ValveSim)."""

    def __init__(self, spec, timestep: float = 0.002):
        def add_weld(ms: mujoco.MjSpec) -> None:
            weld = ms.add_equality(
                type=mujoco.mjtEq.mjEQ_WELD, name="hold", name1=f"link{spec.n_joints}", objtype=mujoco.mjtObj.mjOBJ_BODY
            )
            weld.active = False

        super().__init__(spec, scene="valve_panel", timestep=timestep, customize=add_weld)
        self.eq_hold = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_EQUALITY, "hold")

    def hold(self, anchor) -> None:
        """Weld the last link to a world point (a model parameter written at run time)."""
        self.model.eq_data[self.eq_hold, 0:3] = anchor
        self.data.eq_active[self.eq_hold] = 1


def roundtrip(model, how: str):
    return copy.deepcopy(model) if how == "deepcopy" else pickle.loads(pickle.dumps(model))


def underway(model: MujocoModel) -> MujocoModel:
    """Mid-trajectory: velocity, a water current, EE-wrench steps and fast-path steps behind it."""
    rng = np.random.default_rng(3)
    model.set_state([-1.3, 0.1, -0.7, 0.05, -0.03, 0.4], [0.1, 0.3, -0.2, 0.5], rng.normal(size=6 + N) * 0.2)
    model.current = [0.2, -0.1, 0.05]
    model.step(rng.uniform(-20, 20, model.nu), ee_wrench=rng.normal(size=6), n_steps=15)
    model.step(rng.uniform(-20, 20, model.nu), n_steps=15)
    return model


def run(model: MujocoModel, seed: int = 0) -> list[bytes]:
    """The same controls, EE wrenches and current changes for any model: qpos and qvel after each chunk."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(40):
        ctrl = rng.uniform(-30, 30, model.nu)
        if k % 4 == 0:
            model.step(ctrl, ee_wrench=rng.normal(size=6), n_steps=5)
        else:
            model.advance(ctrl, 5)
        if k % 10 == 9:
            model.current = rng.normal(size=3) * 0.3
        out.append(model.data.qpos.tobytes() + model.data.qvel.tobytes())
    return out


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copy_steps_bit_identically(how):
    a = underway(MujocoModel(SPEC))
    b = roundtrip(a, how)
    assert b.data.qpos.tobytes() == a.data.qpos.tobytes() and b.data.qvel.tobytes() == a.data.qvel.tobytes()
    assert np.array_equal(b.current, a.current)
    assert run(b) == run(a)  # every chunk, exactly


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copy_under_constraints_steps_bit_identically(how):
    # Joint 1 driven into its upper limit: a constraint solve every step, warm-started by the last one.
    a = MujocoModel(SPEC, scene=None)
    q = np.array([SPEC.arm.joint_upper[0], 0.3, -0.2, 0.5])
    a.set_state([-1.5, 0.0, 0.0, 0.0, 0.0, 0.3], q)
    push = np.zeros(a.nu)
    push[a.p] = 20.0  # motor 1 torque towards the limit
    a.step(push, n_steps=20)
    b = roundtrip(a, how)
    rng = np.random.default_rng(1)
    for _ in range(20):
        ctrl = push + rng.uniform(-5, 5, a.nu)
        a.advance(ctrl, 5)
        b.advance(ctrl, 5)
        assert a.data.nefc > 0 and b.data.qpos.tobytes() == a.data.qpos.tobytes()
    assert b.data.qvel.tobytes() == a.data.qvel.tobytes()


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copy_is_independent(how):
    a = underway(MujocoModel(SPEC))
    qpos = a.data.qpos.copy()
    b = roundtrip(a, how)
    run(b)
    b.current = [1.0, 0.0, 0.0]
    assert np.array_equal(a.data.qpos, qpos) and np.array_equal(a.current, [0.2, -0.1, 0.05])
    eta, q, zeta = b.state()
    assert np.array_equal(b.fk(eta, q)[0], a.fk(eta, q)[0])  # queries work on the copy's own scratch data


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_subclass_with_run_time_model_edits(how):
    # The constructor is re-run (a closure customize needs no pickling) and the weld's eq_data carried.
    a = underway(Welded(SPEC))
    a.hold([-0.2, 0.1, -0.6])
    a.advance(np.zeros(a.nu), 20)
    b = roundtrip(a, how)
    assert type(b) is Welded and b.eq_hold == a.eq_hold and b.data.eq_active[b.eq_hold] == 1
    assert np.array_equal(b.model.eq_data, a.model.eq_data)
    fresh = roundtrip(a, how)
    fresh.model.eq_data[:] = Welded(SPEC).model.eq_data  # the compiled-in weld pose instead
    ra = run(a)
    assert run(b) == ra
    assert run(fresh) != ra  # so the run-time edit matters and is what the copy carried


def test_deepcopy_copies_derived_quantities_and_keeps_identity():
    a = underway(MujocoModel(SPEC))
    pair = copy.deepcopy([a, a])
    b = pair[0]
    assert pair[1] is b and b.data is not a.data and b.model is not a.model
    for field in ("xpos", "xmat", "qacc", "qacc_warmstart", "qfrc_applied", "xfrc_applied", "site_xpos"):
        assert getattr(b.data, field).tobytes() == getattr(a.data, field).tobytes(), field
    assert b.data.ncon == a.data.ncon


def test_pickle_is_small_and_unpickles_to_a_forwarded_state():
    a = underway(MujocoModel(SPEC))
    blob = pickle.dumps(a)
    # The compiled model alone is ~5 MB (sky and sand textures); the pickle holds the recipe and the state.
    assert len(blob) < 20_000, len(blob)
    b = pickle.loads(blob)
    ref = copy.deepcopy(a)
    mujoco.mj_forward(ref.model, ref.data)
    for field in ("xpos", "qacc", "site_xpos"):
        assert getattr(b.data, field).tobytes() == getattr(ref.data, field).tobytes(), field
