"""The constraint interface: docs/constraints.md's worked example, run as written."""

import importlib.util
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollab as jc
from jaxcollab import constraints

from helpers import DTYPE, X64

DOC = Path(__file__).resolve().parent.parent / "docs" / "constraints.md"


def _example_module(tmp_path):
    text = DOC.read_text()
    block = re.search(r"<!-- example:reach -->\s*```python\n(.*?)```", text, re.S).group(1)
    path = tmp_path / "reach.py"
    path.write_text(block)
    spec = importlib.util.spec_from_file_location("reach", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def reach(tmp_path, monkeypatch):
    module = _example_module(tmp_path)
    monkeypatch.setitem(constraints.REGISTRY, module.NAME, module)  # the one registry line
    return module


def test_every_registered_module_implements_the_protocol():
    for name, module in constraints.REGISTRY.items():
        assert module.NAME == name
        assert isinstance(module, object) and all(
            callable(getattr(module, f)) for f in ("measure", "values", "order")
        )


def test_unknown_constraint_names_the_registry():
    with pytest.raises(jc.InvalidConfig, match="distinct names from .*'angular'"):
        jc.ControllerConfig(constraints=("reach",))


def test_the_worked_example_runs_in_the_controller(reach):
    robot = jc.load_robot("mobile_lwr4").astype(DTYPE)
    config = jc.ControllerConfig(constraints=("reach",))
    params = jc.ControllerParams.paper(dtype=DTYPE)
    state = jc.init(robot, params, robot.q_home, config)
    n = 4000
    twist = jnp.zeros((n, 6), DTYPE).at[:, 0].set(0.05)  # extend along +x of B

    def tick(carry, xdot_ref):
        state, q = carry
        inputs = jc.ControllerInputs.create(q, xdot_ref_base=xdot_ref)
        state, out = jc.step(robot, params, state, inputs, config)
        return (state, q + out.qdot * config.ts), (out, jc.tcp_pose(robot, q)[0])

    _, (out, p) = jax.lax.scan(tick, (state, jnp.asarray(robot.q_home, DTYPE)), twist)
    r = np.hypot(np.asarray(p[:, 0]), np.asarray(p[:, 1]))
    a = np.asarray(out.a)
    expected = np.asarray(jax.vmap(lambda x: reach.values(params, reach.Measure(r=x)))(r))
    # The controller's a is the module's values (one constraint: no merge, no ramp while
    # the reach only grows), the base takes vx past R_TH, and the arm keeps z.
    np.testing.assert_allclose(a, expected, atol=1e-9 if X64 else 1e-5)
    assert r[0] < reach.R_TH < r.max(), "the run crosses the threshold"
    assert np.all(a[r < reach.R_TH] == 1)
    assert a[:, 0].min() < 0.5 and np.all(a[:, 2:] == 1)
    base = np.asarray(out.xdot_base[:, 0])
    assert np.all(base[r < reach.R_TH] == 0) and base.max() > 0.02
