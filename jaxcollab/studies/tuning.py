"""Tuning the thresholds by measurement: an objective and per-scenario constraints
over a batch of simulated operators, their gradient through the closed-loop rollouts,
and optax to descend the augmented Lagrangian.

A :class:`jaxcollab.studies.problem.Problem` (re-exported here) fixes the robot, the
controller structure, a batch of scenarios, the objective's metric weights and the
constraints; ``problem.merit(params, multipliers, rho)`` is differentiable in every
parameter leaf. :func:`tune` runs Adam on it with a multiplier update after every step
(``lambda <- max(0, lambda + rho g)``, per scenario and constraint) and keeps the best
feasible point; it sizes its batch (starts x scenarios per pass) for the device's
memory (:func:`auto_chunk`).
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
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxcollab import linalg
from jaxcollab.params import ControllerParams, InvalidParams, validate
from jaxcollab.studies import sweep
from jaxcollab.studies.problem import Problem, operator_problem, reach_problem  # noqa: F401


def orderings(bounds: dict):
    """``(lower, upper, unit)`` read off a bounds table (``params.bounds()``): the leaf
    each must exceed, the leaf each is exceeded by, and the leaves in [0, 1]."""
    lower = {name: b.above for name, b in bounds.items() if b.above}
    unit = tuple(n for n, b in bounds.items() if (b.low, b.high) == (0.0, 1.0))
    return lower, {low: high for high, low in lower.items()}, unit


@dataclasses.dataclass(frozen=True)
class Reparam:
    """Unconstrained coordinates ``u`` of the tuned leaves ``names`` (the rest frozen
    at ``params``): ``value = lower + scale * softplus(u)``, with ``lower`` the leaf it
    must exceed (``params.bounds()``'s ``above``; 0 otherwise) and ``scale`` its
    initial gap. ``alpha`` = sigmoid(u); a lower leaf whose upper one is frozen (``m_min`` with ``m_th`` not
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
        lower_of, upper_of, unit = orderings(params.bounds())
        scale = {}
        for name in names:
            if name in unit or (name in upper_of and upper_of[name] not in names):
                scale[name] = None  # a sigmoid: bounded on both sides
                continue
            lower = flat[lower_of[name]] if name in lower_of else 0.0
            scale[name] = jnp.asarray(flat[name] - lower)
            if not np.all(np.asarray(scale[name]) > 0):
                raise InvalidParams(
                    f"cannot tune {name} from {np.asarray(flat[name])}: it sits on its lower "
                    f"bound ({np.asarray(lower)}); start above it"
                )
        return cls(names, params, scale)

    def _upper(self, name, values):
        """The frozen upper leaf bounding ``name``, or None (then bounded below only)."""
        _, upper_of, unit = orderings(self.params.bounds())
        if name in upper_of and upper_of[name] not in self.names:
            return values[upper_of[name]]
        return 1.0 if name in unit else None

    def to_params(self, u: dict) -> ControllerParams:
        lower_of = orderings(self.params.bounds())[0]
        values = dict(self.params.flat())
        for name in sorted(self.names, key=lambda n: n in lower_of):  # lowers first
            upper = self._upper(name, values)
            if upper is not None:
                values[name] = upper * jax.nn.sigmoid(u[name])
            else:
                lower = values[lower_of[name]] if name in lower_of else 0.0
                values[name] = lower + self.scale[name] * jax.nn.softplus(u[name])
        return self.params.replace(**{n: values[n] for n in self.names})

    def from_params(self, params: ControllerParams) -> dict:
        lower_of = orderings(self.params.bounds())[0]
        flat, u = params.flat(), {}
        for name in self.names:
            upper = self._upper(name, flat)
            if upper is not None:
                x = flat[name] / upper
                u[name] = jnp.log(x) - jnp.log1p(-x)
            else:
                lower = flat[lower_of[name]] if name in lower_of else 0.0
                x = (flat[name] - lower) / self.scale[name]
                u[name] = x + jnp.log(-jnp.expm1(-x))  # softplus^-1
        return u


CPU_ROLLOUTS = 512  # starts x scenarios per device per pass where memory is not reported
#: The augmented Lagrangian's penalty: a violation g (in units of its constraint's scale)
#: costs rho g^2 / 2 per scenario before the multiplier grows; 10 makes one unit (1 mm of
#: base travel during local work past the bound) cost several times a typical objective.
RHO = 10.0


def make_tuning_step(problem: Problem, reparam: Reparam, optimizer, rho=RHO):
    """A step ``(u, opt_state, multipliers) -> (u, opt_state, multipliers, objective,
    violations, grad, metrics)``: Adam on the augmented Lagrangian
    (:meth:`Problem.merit`), then the multiplier update ``max(0, lambda + rho g)`` at
    the point evaluated. ``u`` may carry a leading axis of K independent starts (Adam
    is elementwise; multipliers (K, S, C)). The scenarios are passed to the jitted
    program as arguments (``step.jitted(u, opt_state, multipliers, problem.data)``, XLA's
    ``jit(tuning_step)``;
    ``step.lower(u, opt_state, multipliers)`` lowers it)."""

    def merit_u(u, multipliers, data):
        return problem.merit(reparam.to_params(u), multipliers, rho, data)

    value_and_grad = jax.value_and_grad(merit_u, has_aux=True)

    @jax.jit
    @linalg.full_precision
    def tuning_step(u, opt_state, multipliers, data):
        batched = jnp.ndim(u[reparam.names[0]]) > jnp.ndim(reparam.params.flat()[reparam.names[0]])
        vg = jax.vmap(value_and_grad, in_axes=(0, 0, None)) if batched else value_and_grad
        (_, (f, g, m)), grad = vg(u, multipliers, data)
        updates, opt_state = optimizer.update(grad, opt_state, u)
        multipliers = jnp.maximum(0.0, multipliers + rho * g)
        return optax.apply_updates(u, updates), opt_state, multipliers, f, g, grad, m

    def step(u, opt_state, multipliers):
        return tuning_step(u, opt_state, multipliers, problem.data)

    step.jitted = tuning_step
    step.lower = lambda u, opt_state, multipliers: tuning_step.lower(
        u, opt_state, multipliers, problem.data
    )
    return step


def largest_divisor(n, at_most):
    """The largest divisor of ``n`` that is at most ``at_most`` (at least 1)."""
    return max(d for d in range(1, max(1, min(n, int(at_most))) + 1) if n % d == 0)


def auto_chunk(problem, reparam, optimizer, u, opt_state, multipliers, *, fraction=0.6, rho=RHO):
    """``(problem sized for the device, compiled step or None)``: all scenarios in one
    pass if the compiled step fits ``fraction`` of the device's free memory, else the
    most scenarios per pass that do (XLA's ``memory_analysis`` of the whole-batch
    step, scaled per rollout). Where the device reports no memory (CPU), at most
    ``CPU_ROLLOUTS`` starts x scenarios per device per pass."""
    K = int(np.shape(u[reparam.names[0]])[0]) if np.ndim(u[reparam.names[0]]) else 1
    per_device = problem.n_scenarios // problem.n_shards
    devices = problem.devices or jax.devices()[:1]
    free = sweep.free_memory(devices[0])
    whole = problem.with_chunk(None)
    if free is None:
        return whole.with_chunk(largest_divisor(per_device, CPU_ROLLOUTS // K)), None
    step = make_tuning_step(whole, reparam, optimizer, rho)
    compiled = step.lower(u, opt_state, multipliers).compile()
    m = compiled.memory_analysis()
    per_scenario = (m.temp_size_in_bytes + m.output_size_in_bytes) / per_device
    fits = sweep.fit(
        per_scenario, free, per_device, fraction=fraction, fixed=m.argument_size_in_bytes
    )
    if fits >= per_device:
        return whole, compiled
    return whole.with_chunk(largest_divisor(per_device, fits)), None


def tune(
    problem,
    names,
    starts,
    *,
    steps=25,
    learning_rate=0.1,
    rho=RHO,
    progress=print,
    chunk="auto",
    memory_fraction=0.6,
):
    """Adam on the augmented Lagrangian of ``problem`` over the leaves ``names`` from
    several starts at once (see :func:`make_tuning_step`).

    Args:
        starts: ``{name: (K,)}`` initial values of K independent runs.
        steps: optimizer steps (each evaluates K x S rollouts and their gradient).
        learning_rate: Adam's first step size in ``u``; it decays to 10 % over the
            steps (cosine).
        rho: the augmented Lagrangian's penalty (:data:`RHO`).
        progress: called with a line per step (``None``: silent).
        chunk: scenarios per device per pass (see :class:`Problem`); ``"auto"`` sizes
            it for the device (:func:`auto_chunk`), ``None`` keeps the problem's.

    Returns:
        dict of NumPy arrays: ``loss`` (steps, K) the objective, ``violation`` (steps,
        K) the largest constraint violation over scenarios (feasible where ``<= 0``),
        ``params`` ``{name: (steps, K)}`` (the values evaluated), ``best_loss``,
        ``best_params`` ``{name: value}`` and ``best_feasible`` (the lowest objective
        among feasible points; the least violation if none is), ``rollouts`` (steps K
        S), ``seconds`` (the steps, the first with its compilation), ``chunk``
        (scenarios per device per pass).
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
    u = jax.tree.map(lambda *xs: np.stack(xs), *[reparam.from_params(p) for p in start_params])
    u = jax.tree.map(lambda x: np.asarray(x, dtype), u)
    # The step shrinks (cosine, to 10 %) so the iterates settle on a constraint's edge
    # instead of crossing it back and forth as the multipliers grow and decay.
    optimizer = optax.adam(optax.cosine_decay_schedule(learning_rate, steps, alpha=0.1))
    u = problem.replicated(u)
    opt_state = problem.replicated(jax.tree.map(np.asarray, optimizer.init(u)))
    multipliers = problem.zero_multipliers(K)
    compiled = None
    if chunk == "auto":
        problem, compiled = auto_chunk(
            problem,
            reparam,
            optimizer,
            u,
            opt_state,
            multipliers,
            fraction=memory_fraction,
            rho=rho,
        )
    elif chunk is not None:
        problem = problem.with_chunk(chunk)
    step = make_tuning_step(problem, reparam, optimizer, rho)
    run_step = compiled if compiled is not None else step.jitted
    losses, worst, values = [], [], {n: [] for n in names}
    t0 = time.perf_counter()
    for i in range(steps):
        at = {n: _host(v) for n, v in jax.vmap(reparam.to_params)(u).flat().items()}
        u, opt_state, multipliers, loss, g, _, _ = run_step(u, opt_state, multipliers, problem.data)
        loss = _host(loss)
        violation = _host(_worst(g, K))  # over every scenario, of every process
        if not np.all(np.isfinite(loss)):
            bad = {n: at[n][~np.isfinite(loss)].tolist() for n in names}
            raise FloatingPointError(f"the loss is not finite at step {i} for {bad}")
        losses.append(loss)
        worst.append(violation)
        for n in names:
            values[n].append(at[n])
        if progress:
            k = (
                int(np.argmin(np.where(violation <= 0, loss, np.inf)))
                if np.any(violation <= 0)
                else int(np.argmin(violation))
            )
            shown = ", ".join(f"{n}={at[n][k]:.4g}" for n in names)
            progress(
                f"step {i + 1:3d}/{steps}: loss {loss[k]:.5g} (mean {loss.mean():.5g}), "
                f"feasible {int(np.sum(violation <= 0))}/{K}, worst violation "
                f"{violation.max():.3g} ({shown})"
            )
    chunk = problem.chunk or problem.n_scenarios // problem.n_shards
    return history(losses, worst, values, t0, steps * K * problem.n_scenarios, chunk=chunk)


def history(losses, worst, values, t0, rollouts, **extra):
    """A tuner's result from its per-step lists: the stacked ``loss``, ``violation`` and
    ``params``, the :func:`best_point`, ``rollouts`` and ``seconds`` since ``t0``."""
    seconds = time.perf_counter() - t0
    losses, worst = np.stack(losses), np.stack(worst)
    values = {n: np.stack(v) for n, v in values.items()}
    point = best_point(losses, worst, values)
    return dict(
        loss=losses,
        violation=worst,
        params=values,
        **point,
        rollouts=rollouts,
        seconds=seconds,
        **extra,
    )


def best_point(losses, worst, values):
    """The lowest objective among feasible points (``worst <= 0``), else the least
    violation: ``best_loss``, ``best_params``, ``best_feasible``, ``best_violation``."""
    feasible = worst <= 0
    if feasible.any():
        i = np.unravel_index(np.argmin(np.where(feasible, losses, np.inf)), losses.shape)
    else:
        i = np.unravel_index(np.argmin(worst), worst.shape)
    return dict(
        best_loss=float(losses[i]),
        best_params={n: float(v[i]) for n, v in values.items()},
        best_feasible=bool(feasible[i]),
        best_violation=float(worst[i]),
    )


@functools.partial(jax.jit, static_argnums=1)
def _worst(g, K):
    """The largest violation of each of K starts over scenarios and constraints (-inf
    where there are none). Reduced on the devices: with the scenarios split over
    processes, no process holds every scenario's ``g``."""
    return jnp.max(jnp.reshape(g, (K, -1)), axis=1, initial=-jnp.inf)


def _host(x):
    """A (replicated) result as a NumPy array on every process."""
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
        return np.asarray(x.addressable_shards[0].data)
    return np.asarray(x)
