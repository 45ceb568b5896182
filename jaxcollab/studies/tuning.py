"""Tuning the thresholds by measurement: a loss over a batch of simulated operators,
its gradient through the closed-loop rollouts, and optax to descend it.

A :class:`Problem` fixes the robot, the controller structure, a batch of scenarios and
the metric weights; ``problem.loss(params)`` is differentiable in every parameter leaf.
:class:`Reparam` keeps the paper's orderings while optimizing (``m_min < m_th``,
``d_min < d_th``, ``dtheta_th < dtheta_max``, positivity, ``alpha`` in [0, 1]) by
optimizing unconstrained ``u``: ``value = lower + scale softplus(u)``.

What the gradient sees. The quintic interpolators (Eq. 10) are flat outside their band,
so a threshold no scenario's measure reaches gets no gradient: start the tuner where the
constraints act, or from several starts. Algorithm 1's ``"paper"`` per-axis distance
jumps when ``|dp_i|`` does; tune with ``axis_distance="ray"`` (continuous) and check
the result on the paper's rule (:meth:`Problem.replace`). The deactivation switch of
Eqs. (18)-(21) fires at instants that are piecewise constant in the parameters: the
gradient is the pathwise derivative with those instants held, which misses what moving
an instant would change; the rollout values themselves are exact.
"""

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxcollab import kinematics, models, sim
from jaxcollab.config import ControllerConfig
from jaxcollab.params import BOUNDS, ControllerParams, InvalidParams, validate
from jaxcollab.robot import Robot, load_robot
from jaxcollab.sim import operators
from jaxcollab.studies import metrics

# The orderings and the unit interval, read off the one bounds table (params.BOUNDS).
LOWER = {name: b.above for name, b in BOUNDS.items() if b.above}  # must exceed that leaf
UPPER = {low: high for high, low in LOWER.items()}
UNIT = tuple(n for n, b in BOUNDS.items() if (b.low, b.high) == (0.0, 1.0))  # in [0, 1]


@dataclasses.dataclass(frozen=True)
class Problem:
    """A tuning problem: rollouts of ``scenarios`` (batched, S) and a metric loss.

    Attributes:
        robot, config: what is simulated (config is static).
        params: the parameters not tuned (and the defaults of those that are).
        scenarios: a batched :class:`jaxcollab.sim.Scenario` (leading axis S).
        local: (S, n) weights of "the operator works locally" for the metrics.
        weights: ``{metric name: weight}`` of :func:`jaxcollab.studies.metrics.weighted`.
        plant, base_period: the simulated plant and how long it holds a base command
            [s] (the paper's base took one every 25 ms); checkpoint: segment length
            for ``jax.checkpoint`` (``None``: none); see :func:`jaxcollab.sim.make_rollout`.
    """

    robot: Robot
    config: ControllerConfig
    params: ControllerParams
    scenarios: sim.Scenario
    local: jax.Array
    weights: dict
    plant: object = sim.KinematicPlant()
    base_period: float = 0.025
    checkpoint: int | None = None

    @property
    def n_scenarios(self):
        return self.local.shape[0]

    def replace(self, **changes):
        """A copy with fields changed; ``config=dict(...)`` changes config options."""
        if isinstance(changes.get("config"), dict):
            changes["config"] = dataclasses.replace(self.config, **changes["config"])
        return dataclasses.replace(self, **changes)

    def shard(self, devices=None):
        """This problem with its scenarios split over ``devices`` (mesh axis
        ``"scenarios"``; default every device of every process): the loss, its mean
        and its gradient then run data-parallel, reduced across devices by XLA.
        S must be a multiple of the number of devices."""
        devices = jax.devices() if devices is None else list(devices)
        if self.n_scenarios % len(devices):
            raise ValueError(
                f"{self.n_scenarios} scenarios do not split over {len(devices)} devices; "
                "use a multiple of the device count"
            )
        mesh = Mesh(np.asarray(devices), ("scenarios",))
        sharding = NamedSharding(mesh, PartitionSpec("scenarios"))
        put = lambda x: jax.make_array_from_callback(
            x.shape, sharding, lambda index: np.asarray(x)[index]
        )
        return self.replace(scenarios=jax.tree.map(put, self.scenarios), local=put(self.local))

    def metrics(self, params) -> metrics.Metrics:
        """Metrics of every scenario (leading axis S) under ``params``."""
        rollout = sim.make_rollout(
            self.robot,
            self.config,
            self.plant,
            base_period=self.base_period,
            record=metrics.record,
            checkpoint=self.checkpoint,
            jit=False,
        )
        dtype = self.local.dtype
        q0, qb0 = jnp.asarray(self.robot.q_home, dtype), jnp.zeros(self.robot.base.n, dtype)

        def one(scenario, local):
            traj = rollout(params, scenario, q0, qb0)
            return metrics.evaluate(self.robot, traj, self.config.ts, local, scenario.target_pos)

        return jax.vmap(one)(self.scenarios, self.local)

    def loss(self, params):
        """Mean over scenarios of the weighted metrics; returns ``(loss, metrics)``.
        NaN where ``params`` are inadmissible (the controller then commands zero, which
        must not pass for a good result)."""
        m = self.metrics(params)
        loss = jnp.mean(jax.vmap(lambda mi: metrics.weighted(mi, self.weights))(m))
        return jnp.where(jnp.all(m.ok), loss, jnp.nan), m


def reach_problem(
    weights,
    *,
    model=models.DEFAULT,
    experiment="operator",
    scenarios=8,
    duration=5.0,
    seed=0,
    dtype=None,
    controller=None,
    params=None,
    checkpoint=None,
):
    """A :class:`Problem` on random :func:`jaxcollab.sim.operators.reach_scenario` s.

    Args:
        weights: metric weights of the loss.
        model: MJCF path (the bundled LWR4 by default).
        experiment: the preset of parameters and constraints (``ControllerParams.paper``).
        scenarios, duration, seed: S scenarios of ``duration`` [s] from ``seed``,
            alternately reaching out and pushing toward the base body.
        dtype: float dtype of parameters and rollouts (default: JAX's default).
        controller: ``ControllerConfig`` options (default: ``axis_distance="ray"``).
        params: parameter overrides of the preset.
        checkpoint: ``jax.checkpoint`` segment [samples] for gradients (``None``: none).
    """
    robot = load_robot(model)
    dtype = jnp.dtype(dtype) if dtype is not None else jnp.result_type(float)
    robot = robot.astype(dtype)
    options = {"axis_distance": "ray", **(controller or {})}
    config = ControllerConfig.paper(experiment, **options)
    p = ControllerParams.paper(experiment, dtype=dtype, **(params or {}))
    n = int(round(duration / config.ts))
    p_start, _ = kinematics.tcp_pose_world(
        robot, jnp.asarray(robot.q_home, dtype), jnp.zeros(robot.base.n, dtype)
    )
    keys = jax.random.split(jax.random.key(seed), scenarios)
    toward_base = jnp.arange(scenarios) % 2 == 1  # alternate: reach out, push back
    batch = jax.vmap(lambda k, b: operators.reach_scenario(k, n, config.ts, p_start, b))(
        keys, toward_base
    )
    batch = jax.tree.map(lambda x: jnp.asarray(x, dtype), batch)
    local = jax.vmap(lambda s: operators.local_work(s, p_start))(batch)
    weights = metrics.check_weights(weights)
    return Problem(robot, config, p, batch, local, weights, checkpoint=checkpoint)


@dataclasses.dataclass(frozen=True)
class Reparam:
    """Unconstrained coordinates ``u`` of the tuned leaves ``names`` (the rest frozen
    at ``params``): ``value = lower + scale * softplus(u)``, with ``lower`` the leaf it
    must exceed (``LOWER``; 0 otherwise) and ``scale`` its initial gap. ``alpha`` =
    sigmoid(u); a lower leaf whose upper one is frozen (``m_min`` with ``m_th`` not
    tuned) is ``upper * sigmoid(u)``. Every ``u`` gives admissible orderings."""

    names: tuple
    params: ControllerParams
    scale: dict

    @classmethod
    def create(cls, names, params: ControllerParams):
        names = tuple(names)
        flat = params.flat()
        unknown = set(names) - set(flat)
        if unknown or not names:
            raise InvalidParams(f"tune some of {sorted(flat)}, got {sorted(unknown) or 'none'}")
        validate(params)
        scale = {}
        for name in names:
            if name in UNIT or (name in UPPER and UPPER[name] not in names):
                scale[name] = None  # a sigmoid: bounded on both sides
                continue
            lower = flat[LOWER[name]] if name in LOWER else 0.0
            scale[name] = jnp.asarray(flat[name] - lower)
            if not np.all(np.asarray(scale[name]) > 0):
                raise InvalidParams(
                    f"cannot tune {name} from {np.asarray(flat[name])}: it sits on its lower "
                    f"bound ({np.asarray(lower)}); start above it"
                )
        return cls(names, params, scale)

    def _upper(self, name, values):
        """The frozen upper leaf bounding ``name``, or None (then bounded below only)."""
        if name in UPPER and UPPER[name] not in self.names:
            return values[UPPER[name]]
        return 1.0 if name in UNIT else None

    def to_params(self, u: dict) -> ControllerParams:
        values = dict(self.params.flat())
        for name in sorted(self.names, key=lambda n: n in LOWER):  # lowers first
            upper = self._upper(name, values)
            if upper is not None:
                values[name] = upper * jax.nn.sigmoid(u[name])
            else:
                lower = values[LOWER[name]] if name in LOWER else 0.0
                values[name] = lower + self.scale[name] * jax.nn.softplus(u[name])
        return self.params.replace(**{n: values[n] for n in self.names})

    def from_params(self, params: ControllerParams) -> dict:
        flat, u = params.flat(), {}
        for name in self.names:
            upper = self._upper(name, flat)
            if upper is not None:
                x = flat[name] / upper
                u[name] = jnp.log(x) - jnp.log1p(-x)
            else:
                lower = flat[LOWER[name]] if name in LOWER else 0.0
                x = (flat[name] - lower) / self.scale[name]
                u[name] = x + jnp.log(-jnp.expm1(-x))  # softplus^-1
        return u


def make_tuning_step(problem: Problem, reparam: Reparam, optimizer):
    """A jitted step ``(u, opt_state) -> (u, opt_state, loss, grad, metrics)``; ``u``
    may carry a leading axis of independent starts (Adam is elementwise)."""

    def loss_u(u):
        return problem.loss(reparam.to_params(u))

    value_and_grad = jax.value_and_grad(loss_u, has_aux=True)

    @jax.jit
    def step(u, opt_state):
        batched = jnp.ndim(u[reparam.names[0]]) > jnp.ndim(reparam.params.flat()[reparam.names[0]])
        (loss, m), grad = (jax.vmap(value_and_grad) if batched else value_and_grad)(u)
        updates, opt_state = optimizer.update(grad, opt_state, u)
        return optax.apply_updates(u, updates), opt_state, loss, grad, m

    return step


def tune(problem, names, starts, *, steps=25, learning_rate=0.1, progress=print):
    """Adam on ``problem.loss`` over the leaves ``names`` from several starts at once.

    Args:
        starts: ``{name: (K,)}`` initial values of K independent runs.
        steps: optimizer steps (each evaluates K x S rollouts and their gradient).
        progress: called with a line per step (``None``: silent).

    Returns:
        dict of NumPy arrays: ``loss`` (steps, K), ``params`` ``{name: (steps, K)}``
        (the values the loss was evaluated at), ``best_loss``, ``best_params``
        ``{name: value}``, ``rollouts`` (steps K S) and ``seconds``.
    """
    reparam = Reparam.create(names, problem.params)
    starts = {k: np.atleast_1d(np.asarray(v, float)) for k, v in starts.items()}
    if set(starts) != set(names):
        raise InvalidParams(f"starts must give exactly {sorted(names)}, got {sorted(starts)}")
    K = len(next(iter(starts.values())))
    dtype = problem.local.dtype
    start_params = [
        problem.params.replace(**{k: v[i] for k, v in starts.items()}) for i in range(K)
    ]
    for p in start_params:
        validate(p)
    u = jax.tree.map(lambda *xs: jnp.stack(xs), *[reparam.from_params(p) for p in start_params])
    u = jax.tree.map(lambda x: jnp.asarray(x, dtype), u)
    optimizer = optax.adam(learning_rate)
    opt_state = optimizer.init(u)
    step = make_tuning_step(problem, reparam, optimizer)
    losses, values = [], {n: [] for n in names}
    t0 = time.perf_counter()
    for i in range(steps):
        at = jax.vmap(reparam.to_params)(u).flat()
        u, opt_state, loss, _, _ = step(u, opt_state)
        loss = np.asarray(loss)
        if not np.all(np.isfinite(loss)):
            bad = {n: np.asarray(at[n])[~np.isfinite(loss)].tolist() for n in names}
            raise FloatingPointError(f"the loss is not finite at step {i} for {bad}")
        losses.append(loss)
        for n in names:
            values[n].append(np.asarray(at[n]))
        if progress:
            shown = ", ".join(f"{n}={np.asarray(at[n])[np.argmin(loss)]:.4g}" for n in names)
            progress(
                f"step {i + 1:3d}/{steps}: loss min {loss.min():.5g} mean {loss.mean():.5g} ({shown})"
            )
    seconds = time.perf_counter() - t0
    losses = np.stack(losses)
    values = {n: np.stack(v) for n, v in values.items()}
    i, k = np.unravel_index(np.argmin(losses), losses.shape)
    return dict(
        loss=losses,
        params=values,
        best_loss=float(losses[i, k]),
        best_params={n: float(values[n][i, k]) for n in names},
        rollouts=steps * K * problem.n_scenarios,
        seconds=seconds,
    )
