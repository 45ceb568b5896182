"""Steps and rollouts the library builds run every matmul at full precision, whatever
the user's ``jax_default_matmul_precision`` (on GPUs, TF32 makes the controller chatter:
docs/gpu.md)."""

import re

import jax
import jax.numpy as jnp
import mujoco
import pytest

import jaxcollab as jc
from jaxcollab import sim
from jaxcollab.realtime import compiled_step
from jaxcollab.sim import operators

from helpers import DTYPE, X64

DOT = re.compile(r"stablehlo\.dot_general[^\n]*")
FULL = "precision = [HIGHEST, HIGHEST]"


def reduced_dots(text):
    """The dot_general lines of a StableHLO module that are not at HIGHEST precision."""
    dots = DOT.findall(text)
    assert dots, "no dot_general found: the check would pass vacuously"
    return [d for d in dots if FULL not in d]


@pytest.fixture(scope="module")
def setup():
    robot = jc.load_robot("mobile_lwr4")
    params = jc.ControllerParams.paper("operator", dtype=DTYPE)
    config = jc.ControllerConfig.paper("operator")
    q0 = jnp.asarray(robot.q_home, DTYPE)
    return robot, params, config, q0


def test_the_check_sees_reduced_precision():
    x = jnp.ones((3, 3), DTYPE)
    with jax.default_matmul_precision("bfloat16"):
        text = jax.jit(lambda a: a @ a).lower(x).as_text()
    assert reduced_dots(text)


@pytest.mark.parametrize("user", ["bfloat16", "tensorfloat32", None])
def test_step_runs_at_full_precision(setup, user):
    robot, params, config, q0 = setup
    state = jc.init(robot, params, q0, config)
    inputs = jc.ControllerInputs.create(q0)
    with jax.default_matmul_precision(user):
        text = jc.step.lower(robot, params, state, inputs, config).as_text()
    assert reduced_dots(text) == []


@pytest.mark.parametrize("plant", ["kinematic", "mjx"])
def test_rollout_runs_at_full_precision(setup, plant):
    robot, params, config, q0 = setup
    if plant == "mjx":
        model = mujoco.MjModel.from_xml_path(str(jc.models.path("mobile_lwr4")))
        plant = sim.MjxPlant(model, robot, joint_limits=False, dtype=DTYPE)
    else:
        plant = sim.KinematicPlant()
    scenario = jax.tree.map(
        jnp.asarray, operators.twist_profile(4, 1e-3, speed=0.2, t_start=0.0, t_reverse=0.002)
    )
    rollout = sim.make_rollout(robot, config, plant)
    qb = jnp.zeros(3, DTYPE)
    with jax.default_matmul_precision("tensorfloat32"):
        text = rollout.lower(params, scenario, q0, qb).as_text()
    # Its gradient, inside a jit of the user's: test_tuning_step_runs_at_full_precision.
    assert reduced_dots(text) == []


def test_compiled_step_runs_at_full_precision(setup, monkeypatch):
    robot, params, config, q0 = setup
    state = jc.init(robot, params, q0, config)
    texts = []
    lower = jax.stages.Lowered.compile

    def spy(self, *a, **k):
        texts.append(self.as_text())
        return lower(self, *a, **k)

    monkeypatch.setattr(jax.stages.Lowered, "compile", spy)
    with jax.default_matmul_precision("bfloat16"):
        compiled_step.CompiledStep(
            robot, params, state, config, dtype=DTYPE if X64 else jnp.float32
        )
    assert DOT.search(texts[0]), "the tick has no matmul: the check would pass vacuously"
    for text in texts:
        assert not DOT.search(text) or reduced_dots(text) == []


@pytest.fixture(scope="module")
def study():
    from jaxcollab.studies import tuning

    return tuning.reach_problem(
        dict(tracking_transport=20.0, base_jerk_transport=0.5, tracking_rms=1.0),
        scenarios=2,
        duration=0.005,
        dtype=DTYPE,
        constraints=dict(base_travel_local={"max": 1e-3}, manipulability_min={"min": 0.02}),
    )


def test_study_loss_runs_at_full_precision(study):
    """The metrics (the base's pose, the world twist's einsum) too, not only the rollout."""
    with jax.default_matmul_precision("tensorfloat32"):
        text = jax.jit(study.loss).lower(study.params, study.data).as_text()
    assert reduced_dots(text) == []


def test_tuning_step_runs_at_full_precision(study):
    """The whole tuning step: the augmented Lagrangian, its gradient and Adam's update."""
    import numpy as np
    import optax

    from jaxcollab.studies import tuning

    reparam = tuning.Reparam.create(("m_th", "d_th"), study.params)
    u = jax.tree.map(lambda x: x[None], reparam.from_params(study.params))
    optimizer = optax.adam(0.1)
    lam = np.zeros((1, study.n_scenarios, study.n_constraints), DTYPE)
    with jax.default_matmul_precision("tensorfloat32"):
        step = tuning.make_tuning_step(study, reparam, optimizer)
        text = step.lower(u, optimizer.init(u), lam).as_text()
    assert reduced_dots(text) == []
