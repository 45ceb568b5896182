"""One documented generator of operator scenarios for sweeps and tuning: training and
held-out sets are draws of the same distribution from different seeds.

A scenario is a simulated hand (``operators.HAND``) pulling the TCP through targets
relative to its start, in the world frame, each reached by a quintic move:

1. Local work (Sec. IV-C), for a fraction ``local_fraction`` of the horizon: the
   hand moves through ``local_targets`` targets in a box of half-widths
   ``local_box * s`` [m] (s uniform in [``local_scale_min``, 1], one per scenario),
   so the smallest manipulability and distance to the base body reached while
   working locally spread over what the Sec. IV-C operator's local work reaches
   (m down to 0.071 and 0.161 m on the bundled LWR4, where the arm starts at 0.085
   and 0.217 m) and beyond. Each move takes the whole gap to the next target, as the
   Sec. IV-C operator's slow hand does.
2. Then, unless the scenario is local work only (probability ``p_local_only``), a far
   target out of the arm's reach, so the base must move: forward or sideways
   (distance ``reach``, angle within ``reach_angle`` of the world x) or, with
   probability ``p_back``, toward the base body (distance ``back``: the distance
   constraint), reached in ``move_time`` of the horizon; from ``return_at`` of the
   horizon the hand steps back to ``return_to`` of the way (Eq. 21's deactivation).

``local`` is 1 over the local-work phase (the whole horizon for local-only scenarios):
the samples where the base should stay still.
"""

import dataclasses

import jax
import jax.numpy as jnp

from jaxcollab.sim import operators
from jaxcollab.sim.rollout import Scenario


@dataclasses.dataclass(frozen=True)
class ScenarioSpec:
    """The distribution :func:`generate` draws from (every draw uniform)."""

    local_box: tuple = (0.18, 0.16, 0.1)  # largest half-widths of the local work [m]
    local_scale_min: float = 0.35  # smallest box, as a fraction of local_box
    local_targets: int = 3  # targets of the local work
    local_fraction: tuple = (0.3, 0.45)  # of the horizon spent on local work first
    p_local_only: float = 0.25  # probability that a scenario is local work only
    reach: tuple = (0.45, 0.8)  # far target, forward or sideways [m]
    reach_angle: float = 1.0  # far target's angle either side of world x [rad]
    p_back: float = 0.35  # probability that the far target is toward the base body
    back: tuple = (0.3, 0.45)  # how far toward the base body [m]
    move_time: tuple = (0.1, 0.2)  # the far move's duration, fraction of the horizon
    return_at: float = 0.7  # when the hand steps back, fraction of the horizon
    return_to: float = 0.6  # how far it steps back to, fraction of the far target

    def __post_init__(self):
        checks = {
            "local_box": len(self.local_box) == 3 and all(b >= 0 for b in self.local_box),
            "local_scale_min": 0 <= self.local_scale_min <= 1,
            "local_targets": isinstance(self.local_targets, int) and self.local_targets >= 1,
            "local_fraction": 0 < self.local_fraction[0] <= self.local_fraction[1] < 1,
            "p_local_only": 0 <= self.p_local_only <= 1,
            "p_back": 0 <= self.p_back <= 1,
            "reach": 0 <= self.reach[0] <= self.reach[1],
            "back": 0 <= self.back[0] <= self.back[1],
            "move_time": 0 < self.move_time[0] <= self.move_time[1],
            "return_at": self.local_fraction[1] + self.move_time[1] <= self.return_at < 1,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"ScenarioSpec: inconsistent {bad} in {self}")

    @classmethod
    def create(cls, **fields):
        """A spec from a study file's table (lists become tuples); unknown keys are refused."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(fields) - names
        if unknown:
            raise ValueError(
                f"unknown scenario key(s) {sorted(unknown)}; expected some of {sorted(names)}"
            )
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})


def _path(t, switch, durations, targets):
    """Quintic moves: from ``switch[i]`` the target goes from ``targets[i-1]`` to
    ``targets[i]`` in ``durations[i]`` [s] (``targets[0]`` before ``switch[1]``)."""
    i = jnp.clip(jnp.searchsorted(switch, t, side="right") - 1, 0, targets.shape[0] - 1)
    u = jnp.clip((t - switch[i]) / durations[i], 0, 1)
    s = (u**3 * (10 - 15 * u + 6 * u**2))[:, None]
    prev = targets[jnp.maximum(i - 1, 0)]
    return prev + (targets[i] - prev) * s


def generate(key, n, ts, p_start, spec: ScenarioSpec = ScenarioSpec()):
    """One scenario of ``n`` samples (a pure function of ``key``; ``vmap`` it).

    Returns ``(scenario, local)``: a :class:`jaxcollab.sim.Scenario` pulling the TCP
    from ``p_start`` (world, [m]) and the (n,) local-work weights of the metrics.
    """
    k = jax.random.split(key, 8)
    T = n * ts
    L = spec.local_targets
    box = jnp.asarray(spec.local_box) * jax.random.uniform(k[0], (), minval=spec.local_scale_min)
    local = jax.random.uniform(k[1], (L, 3), minval=-1.0, maxval=1.0) * box[None]
    f_local = jax.random.uniform(
        k[2], (), minval=spec.local_fraction[0], maxval=spec.local_fraction[1]
    )
    local_only = jax.random.uniform(k[3], ()) < spec.p_local_only
    angle = jax.random.uniform(k[4], (), minval=-spec.reach_angle, maxval=spec.reach_angle)
    dist = jax.random.uniform(k[5], (), minval=spec.reach[0], maxval=spec.reach[1])
    out = dist * jnp.stack([jnp.cos(angle), jnp.sin(angle), 0.0])
    back = jnp.stack(
        [-jax.random.uniform(k[6], (), minval=spec.back[0], maxval=spec.back[1]), 0.0, 0.0]
    )
    kb, km = jax.random.split(k[7])
    far = jnp.where(jax.random.uniform(kb, ()) < spec.p_back, back, out)
    move = jax.random.uniform(km, (), minval=spec.move_time[0], maxval=spec.move_time[1]) * T
    # Local-only scenarios spread their targets over the whole horizon and stay there.
    t_local = jnp.where(local_only, T, f_local * T)
    gap = t_local / L
    last = local[-1]
    targets = jnp.concatenate(
        [
            jnp.zeros((1, 3)),
            local,
            jnp.where(local_only, last, far)[None],
            jnp.where(local_only, last, spec.return_to * far)[None],
        ]
    )
    switch = jnp.concatenate(
        [
            jnp.zeros(1),
            jnp.arange(L) * gap,
            jnp.stack([t_local, jnp.where(local_only, T, spec.return_at * T)]),
        ]
    )
    durations = jnp.concatenate([jnp.ones(1), jnp.full(L, gap), jnp.stack([move, 0.15 * T])])
    t = jnp.arange(n) * ts
    path = _path(t, switch, durations, targets)
    dtype = jnp.result_type(float)
    scenario = Scenario(
        jnp.zeros((n, 6), dtype),
        jnp.zeros((n, 6), dtype),
        jnp.asarray(p_start, dtype)[None, :] + path,
        jnp.zeros(n, dtype),
        jax.tree.map(lambda g: jnp.asarray(g, dtype), operators.HAND),
    )
    return scenario, (t < t_local).astype(dtype)


def batch(seed, count, n, ts, p_start, spec: ScenarioSpec = ScenarioSpec()):
    """``count`` scenarios from ``seed``: ``(scenarios, local)`` with a leading axis.
    Different seeds give independent sets (training vs held-out)."""
    keys = jax.random.split(jax.random.key(seed), count)
    return jax.vmap(lambda key: generate(key, n, ts, p_start, spec))(keys)
