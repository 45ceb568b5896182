"""The gradient-free baseline: CMA-ES (``evosax``) on the tuner's own problem.

Same objective and constraints (the augmented Lagrangian :meth:`Problem.merit`, its
multipliers updated once a generation from the generation's best member, as the
gradient tuner updates them once a step), same coordinates (the tuner's unconstrained
``u``, :class:`jaxcollab.studies.tuning.Reparam`), and the population evaluated under
the same ``vmap`` as the gradient tuner's starts: K x S rollouts per call. Only the
search differs. ``benchmarks/tuner_comparison.py`` gives both the same rollout budget.
"""

import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import linalg
from jaxcollab.params import validate
from jaxcollab.studies.tuning import RHO, Reparam, history


def cma_es(
    problem,
    names,
    start: dict,
    *,
    generations=10,
    population=8,
    sigma=0.5,
    rho=RHO,
    seed=0,
    progress=print,
):
    """CMA-ES from ``start`` (``{name: value}``) over the leaves ``names``.

    Args:
        generations, population: the budget is ``generations x population x S``
            rollouts (forward only).
        sigma: the initial step size in ``u`` (0.5: about +-40 % of a softplus gap).
        rho: the augmented Lagrangian's penalty, as the gradient tuner's.
        seed: of the search's random draws.

    Returns:
        a dict like :func:`jaxcollab.studies.tuning.tune`'s, per generation and
        member: ``loss`` (objective), ``violation``, ``params``; ``best_*`` and
        ``rollouts``, ``seconds``.
    """
    from evosax.algorithms import CMA_ES

    reparam = Reparam.create(names, problem.params)
    start_params = validate(problem.params.replace(**start))
    u0 = reparam.from_params(start_params)
    dtype = problem.local.dtype
    x0 = jnp.stack([jnp.asarray(u0[n], dtype).reshape(()) for n in names])
    to_u = lambda x: {n: x[i] for i, n in enumerate(names)}

    @jax.jit
    @linalg.full_precision
    def evaluate(xs, multipliers, data):
        def one(x):
            merit, (f, g, _) = problem.merit(reparam.to_params(to_u(x)), multipliers, rho, data)
            return merit, f, g

        return jax.vmap(one)(xs)

    @jax.jit
    def values(xs):
        return jax.vmap(lambda x: reparam.to_params(to_u(x)).flat())(xs)

    allow = jax.numpy_rank_promotion("allow")  # evosax broadcasts ranks implicitly
    es = CMA_ES(population_size=population, solution=x0)
    params = es.default_params.replace(std_init=sigma)
    key = jax.random.key(seed)
    key, k0 = jax.random.split(key)
    with allow:
        state = es.init(k0, x0, params)
    multipliers = jnp.zeros((problem.n_scenarios, problem.n_constraints), dtype)
    losses, worst, at = [], [], {n: [] for n in names}
    t0 = time.perf_counter()
    for i in range(generations):
        key, k_ask, k_tell = jax.random.split(key, 3)
        with allow:
            xs, state = es.ask(k_ask, state, params)
        merit, f, g = evaluate(xs, multipliers, problem.data)
        with allow:
            state, _ = es.tell(k_tell, xs, merit, state, params)
        b = int(jnp.argmin(merit))
        multipliers = jnp.maximum(0.0, multipliers + rho * g[b])
        g = np.asarray(g).reshape(population, -1)
        worst.append(g.max(axis=1) if g.shape[1] else np.full(population, -np.inf))
        losses.append(np.asarray(f))
        flat = values(xs)
        for n in names:
            at[n].append(np.asarray(flat[n]).reshape(population))
        if progress:
            feas = worst[-1] <= 0
            shown = np.min(np.where(feas, losses[-1], np.inf)) if feas.any() else float("nan")
            progress(
                f"generation {i + 1:3d}/{generations}: best feasible {shown:.5g}, feasible "
                f"{int(feas.sum())}/{population}"
            )
    return history(losses, worst, at, t0, generations * population * problem.n_scenarios)
