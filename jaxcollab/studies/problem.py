"""A tuning problem: a batch of scenarios, the robot and rules they run under, an
objective over their metrics and constraints on each scenario's metrics, all
differentiable in every parameter leaf (:mod:`jaxcollab.studies.tuning` descends the
augmented Lagrangian :meth:`Problem.merit`, :mod:`jaxcollab.studies.sweep` maps it).

Training and held-out scenarios are draws of one generator
(:mod:`jaxcollab.sim.scenario_generator`, :meth:`Problem.resample`, never from the
training seed); :func:`operator_problem` puts the same objective and constraints on the
Sec. IV-C experiment; :meth:`Problem.paper_rules` runs the paper's controller rules.
"""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxcollab import kinematics, linalg, models, presets, sim
from jaxcollab.config import ControllerConfig
from jaxcollab.constraints import with_builtins
from jaxcollab.errors import InvalidStudy, available_dtype
from jaxcollab.params import ControllerParams
from jaxcollab.robot import Robot, load_robot
from jaxcollab.sim import operators, scenario_generator
from jaxcollab.studies import experiments, metrics

#: The paper's reading of every ``ControllerConfig`` rule (docs/method.md): Algorithm
#: 1's per-axis ``|dp_i|``, Eq. (21)'s ramp from ``a_r`` on the first sample the
#: virtual arm leads (no confirmation), Eq. (22)'s product, and none of our extensions
#: (limits, the base-rotation compensation).
PAPER_RULES = dict(
    axis_distance="paper",
    deactivation_start="real",
    deactivation_confirm=0.0,
    merge="product",
    deactivation=True,
    compensate_base_rotation=False,
    limit_velocities=False,
    joint_limits=False,
    object_limits=False,
)
#: The fields that are the experiment's structure, not a rule (kept as the study sets them).
STRUCTURE = ("constraints", "ts", "singular_values", "joint_limit_decel", "object_decel")


class Constraint(NamedTuple):
    """``metric <= bound`` (``kind="max"``) or ``>= bound`` (``"min"``) in every
    scenario; its violation ``g = (metric - bound) / scale`` (``max``), ``(bound -
    metric) / scale`` (``min``) is feasible where ``<= 0``, so ``scale`` is what one
    unit of violation means (the bound itself by default)."""

    metric: str
    kind: str
    bound: float
    scale: float

    @classmethod
    def parse(cls, metric, spec):
        """From a study file's ``metric = {max = B}`` or ``{min = B, scale = S}``."""
        if metric not in metrics.Metrics._fields:
            raise InvalidStudy(
                f"unknown metric {metric!r}; expected one of {metrics.Metrics._fields}"
            )
        kinds = {"max", "min"} & set(spec)
        if len(kinds) != 1 or set(spec) - {"max", "min", "scale"}:
            raise InvalidStudy(f"constraint {metric}: give exactly one of max or min (and scale)")
        (kind,) = kinds
        bound = float(spec[kind])
        scale = float(spec.get("scale", abs(bound)))
        if not scale > 0:
            raise InvalidStudy(f"constraint {metric}: scale must be > 0 (bound 0 needs a scale)")
        return cls(metric, kind, bound, scale)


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
        chunk: scenarios per device per pass of the loss (``None``: all at once); the
            passes run one after another (``lax.map``) and each pass's backward
            recomputes its forward, so memory is one pass's (:meth:`with_chunk`).
        devices: the devices the scenarios are split over (:meth:`shard`), or ``None``.
        spec: the generator the scenarios were drawn from (:meth:`resample`), and
            seed the seed they were drawn from (held-out sets must use another).
        constraints: :class:`Constraint` s every scenario must meet (``violations``).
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
    chunk: int | None = None
    devices: tuple | None = None
    spec: scenario_generator.ScenarioSpec | None = None
    seed: int | None = None
    constraints: tuple = ()

    @property
    def n_scenarios(self):
        return self.local.shape[0]

    @property
    def n_shards(self):
        return 1 if self.devices is None else len(self.devices)

    @property
    def n_constraints(self):
        """C, the columns of :meth:`violations` (a per-object metric gives one each)."""
        if not self.constraints:
            return 0
        shape = jax.eval_shape(lambda: self.violations(self.metrics(self.params)))
        return shape.shape[1]

    @property
    def data(self):
        """``(scenarios, local)``: what :meth:`loss` reads, to pass as jit arguments."""
        return self.scenarios, self.local

    def replace(self, **changes):
        """A copy with fields changed; ``config=dict(...)`` changes config options."""
        if isinstance(changes.get("config"), dict):
            changes["config"] = dataclasses.replace(self.config, **changes["config"])
        return dataclasses.replace(self, **changes)

    def with_chunk(self, chunk):
        """This problem evaluated ``chunk`` scenarios per device per pass (``None``: all)."""
        per_device = self.n_scenarios // self.n_shards
        if chunk is not None and (chunk < 1 or per_device % chunk):
            raise InvalidStudy(
                f"chunk {chunk} must divide the {per_device} scenarios of each device"
            )
        return self.replace(chunk=None if chunk == per_device else chunk)

    def shard(self, devices=None):
        """This problem with its scenarios split over ``devices`` (mesh axis
        ``"scenarios"``; default every device of every process): the loss, its mean
        and its gradient then run data-parallel, reduced across devices by XLA.
        S must be a multiple of the number of devices."""
        devices = tuple(jax.devices() if devices is None else devices)
        if self.n_scenarios % len(devices):
            raise InvalidStudy(
                f"{self.n_scenarios} scenarios do not split over {len(devices)} devices; "
                "use a multiple of the device count"
            )
        sharding = NamedSharding(
            Mesh(np.asarray(devices), ("scenarios",)), PartitionSpec("scenarios")
        )
        put = lambda x: _put(x, sharding)
        return self.replace(
            scenarios=jax.tree.map(put, self.scenarios), local=put(self.local), devices=devices
        ).with_chunk(None)

    def replicated(self, tree, spec=PartitionSpec()):
        """``tree`` (host values) on this problem's devices as jit arguments beside the
        sharded scenarios: replicated, or split as ``spec`` says; unchanged when not
        sharded."""
        if self.devices is None:
            return tree
        rep = NamedSharding(Mesh(np.asarray(self.devices), ("scenarios",)), spec)
        return jax.tree.map(lambda x: _put(x, rep), tree)

    def zero_multipliers(self, starts):
        """The augmented Lagrangian's multipliers at 0, (starts, S, C) in the problem's
        dtype, placed as the tuning step returns them: split along S (placed otherwise,
        the step's second call would compile it again)."""
        lam = np.zeros((starts, self.n_scenarios, self.n_constraints), self.local.dtype)
        return self.replicated(lam, PartitionSpec(None, "scenarios"))

    def resample(self, seed, count):
        """The same problem on ``count`` other scenarios of the same generator (held-out
        sets); not sharded, not chunked."""
        if self.spec is None:
            raise InvalidStudy("these scenarios come from no generator (spec is None)")
        if seed == self.seed:
            raise InvalidStudy(
                f"held-out seed {seed} is the training seed: the held-out scenarios would be "
                "the first training ones; use another seed"
            )
        n = self.local.shape[1]
        scenarios, local = scenario_generator.batch(
            seed, count, n, self.config.ts, _p_start(self.robot, self.local.dtype), self.spec
        )
        cast = lambda x: jnp.asarray(x, self.local.dtype)
        return self.replace(
            scenarios=jax.tree.map(cast, scenarios),
            local=cast(local),
            devices=None,
            chunk=None,
            seed=seed,
        )

    def paper_rules(self):
        """The same problem under the paper's rules (:data:`PAPER_RULES`)."""
        return self.replace(config=PAPER_RULES)

    def metrics(self, params, data=None) -> metrics.Metrics:
        """Metrics of every scenario (leading axis S) under ``params``; ``data``
        overrides ``(scenarios, local)`` (pass :attr:`data` through ``jit``)."""
        scenarios, local = self.data if data is None else data
        rollout = sim.make_rollout(
            self.robot,
            self.config,
            self.plant,
            base_period=self.base_period,
            record=metrics.record,
            checkpoint=self.checkpoint,
            jit=False,
        )
        dtype = local.dtype
        q0, qb0 = jnp.asarray(self.robot.q_home, dtype), jnp.zeros(self.robot.base.n, dtype)

        hold = max(1, int(round(self.base_period / self.config.ts)))

        def one(scenario, weights):
            traj = rollout(params, scenario, q0, qb0)
            return metrics.evaluate(
                self.robot, traj, self.config.ts, weights, scenario.target_pos, hold
            )

        if self.chunk is None:
            return jax.vmap(one)(scenarios, local)
        # Passes of D x chunk scenarios (chunk from each device's share), one after another.
        S, D, c = local.shape[0], self.n_shards, self.chunk
        passes = S // (D * c)
        split = lambda x: (
            x.reshape(D, passes, c, *x.shape[1:])
            .swapaxes(0, 1)
            .reshape(passes, D * c, *x.shape[1:])
        )
        merge = lambda y: (
            y.reshape(passes, D, c, *y.shape[2:]).swapaxes(0, 1).reshape(S, *y.shape[2:])
        )
        body = jax.checkpoint(lambda x: jax.vmap(one)(*x), prevent_cse=False)
        out = jax.lax.map(body, jax.tree.map(split, (scenarios, local)))
        return jax.tree.map(merge, out)

    def objective(self, m):
        """Mean over scenarios of the weighted metrics (NaN if any sample was not ok:
        inadmissible parameters command zero, which must not pass for a good result)."""
        loss = jnp.mean(jax.vmap(lambda mi: metrics.weighted(mi, self.weights))(m))
        return jnp.where(jnp.all(m.ok), loss, jnp.nan)

    def violations(self, m):
        """(S, C) violations of :attr:`constraints` per scenario (a metric with one
        value per object gives one column each); feasible where ``<= 0``."""
        cols = [jnp.zeros((m.ok.shape[0], 0), self.local.dtype)]
        for c in self.constraints:
            x = getattr(m, c.metric).reshape(m.ok.shape[0], -1)
            g = (x - c.bound) if c.kind == "max" else (c.bound - x)
            cols.append(g / c.scale)
        return jnp.concatenate(cols, axis=1)

    @linalg.full_precision
    def loss(self, params, data=None):
        """The objective (:meth:`objective`) of ``params``; returns ``(loss, metrics)``."""
        m = self.metrics(params, data)
        return self.objective(m), m

    @linalg.full_precision
    def merit(self, params, multipliers, rho, data=None):
        """The augmented Lagrangian of the objective and the constraints,
        ``f + mean_s sum_c psi(g_sc, lambda_sc, rho)`` with ``psi = lambda g + rho g^2 / 2``
        where ``lambda + rho g > 0``, else ``-lambda^2 / (2 rho)`` (smooth, equal to
        ``f`` where every constraint holds with ``lambda = 0``). ``multipliers``: (S, C).
        Returns ``(merit, (objective, violations, metrics))``."""
        m = self.metrics(params, data)
        f, g = self.objective(m), self.violations(m)
        psi = jnp.where(
            multipliers + rho * g > 0,
            multipliers * g + 0.5 * rho * g * g,
            -0.5 * multipliers**2 / rho,
        )
        return f + jnp.mean(jnp.sum(psi, axis=1)), (f, g, m)


def _put(x, sharding):
    x = np.asarray(x)
    return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])


def _p_start(robot, dtype):
    q0, qb0 = jnp.asarray(robot.q_home, dtype), jnp.zeros(robot.base.n, dtype)
    return kinematics.tcp_pose_world(robot, q0, qb0)[0]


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
    generator=None,
    constraints=None,
    plant="kinematic",
):
    """A :class:`Problem` on S scenarios of :mod:`jaxcollab.sim.scenario_generator`.

    Args:
        weights: metric weights of the loss.
        model: MJCF path (the bundled LWR4 by default).
        experiment: the preset of parameters and constraints (``ControllerParams.paper``).
        scenarios, duration, seed: S scenarios of ``duration`` [s] drawn from ``seed``.
        dtype: float dtype of parameters and rollouts (default: JAX's default).
        controller: ``ControllerConfig`` options (default: ``axis_distance="ray"``, and
            the config's ``deactivation_start="real"``, the robot's rule).
        params: parameter overrides of the preset.
        checkpoint: ``jax.checkpoint`` segment [samples] for gradients (``None``: none).
        generator: a :class:`ScenarioSpec` or a dict of its fields (default: the spec's
            defaults).
        constraints: ``{metric: {"max" or "min": bound[, "scale": s]}}`` (:class:`Constraint`).
        plant: a :class:`sim.Plant` or the name of one (``"kinematic"`` or ``"mjx"``:
            MJX physics of the model, without joint limits as in the experiments;
            :func:`experiments.make_plant`). MJX is forward only: reverse mode through
            its solver fails.
    """
    robot = load_robot(model)
    dtype = available_dtype(dtype, InvalidStudy, " (the CLI does for a float64 study)")
    plant = experiments.make_plant(plant, models.resolve(model), robot, dtype)
    robot = robot.astype(dtype)
    options = {"axis_distance": "ray", **(controller or {})}
    config = ControllerConfig.paper(experiment, **options)
    p = ControllerParams.paper(
        experiment, dtype=dtype, constraints=with_builtins(config.constraints), **(params or {})
    )
    spec = generator
    if not isinstance(spec, scenario_generator.ScenarioSpec):
        spec = scenario_generator.ScenarioSpec.create(**(spec or {}))
    n = int(round(duration / config.ts))
    batch, local = scenario_generator.batch(
        seed, scenarios, n, config.ts, _p_start(robot, dtype), spec
    )
    cast = lambda x: jnp.asarray(x, dtype)
    weights = metrics.check_weights(weights)
    metrics.check_needs([*weights, *(constraints or {})], config)
    return Problem(
        robot,
        config,
        p,
        jax.tree.map(cast, batch),
        cast(local),
        weights,
        plant=plant,
        checkpoint=checkpoint,
        spec=spec,
        seed=seed,
        constraints=tuple(Constraint.parse(k, v) for k, v in (constraints or {}).items()),
    )


#: Sec. IV-C's local work: the first 12 s, until the paper's base starts.
OPERATOR_LOCAL_WORK_END = presets.get("operator").paper_instants["t_local_work_end"]


def operator_problem(problem: Problem, duration=45.0):
    """``problem``'s robot, rules, parameters, objective and constraints on the Sec.
    IV-C operator (:func:`jaxcollab.sim.operators.hand_scenario`, one scenario of
    ``duration`` [s]; local work :data:`OPERATOR_LOCAL_WORK_END`, the paper's 12 s)."""
    dtype = problem.local.dtype
    p_start = _p_start(problem.robot, dtype)
    n = int(round(duration / problem.config.ts))
    scenario = operators.hand_scenario(n, problem.config.ts, np.asarray(p_start))
    scenario = jax.tree.map(lambda x: jnp.asarray(x, dtype), scenario)
    local = scenario_generator.local_work(n, problem.config.ts, OPERATOR_LOCAL_WORK_END, dtype)
    one = lambda x: x[None]
    return problem.replace(
        scenarios=jax.tree.map(one, scenario),
        local=one(local),
        devices=None,
        chunk=None,
        spec=None,
        seed=None,
    )
