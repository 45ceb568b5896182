"""One documented generator of operator scenarios for sweeps and tuning: training and
held-out sets are draws of the same distribution from different seeds.

A scenario is a simulated hand (``operators.HAND``) pulling the TCP through targets
relative to its start, in the world frame, each reached by a quintic move:

1. Local work (Sec. IV-C), for a fraction ``local_fraction`` of the horizon: the
   hand moves through ``local_targets`` targets at corners of the box ``local_box``
   (per axis ``[low, high]`` [m] from the TCP's start; each corner drawn uniformly),
   the tool turned by ``local_yaw`` [rad] either way. The first target is the corner
   itself, reached in ``corner_time`` of the horizon and held as long again, in every
   scenario alike (:func:`batch` cycles it through the 8 corners); the others are
   scaled toward the start by a fraction uniform in [``local_scale_min``, 1], each
   reached in half its share of the rest. Every scenario reaches the edge of the box
   once, the same way. :func:`batch` stratifies the corner and whether the local work
   lasts the whole horizon (local work only; :func:`local_only`). The box reaches as
   deep as the Sec. IV-C operator's local work does (docs/tuning.md, "Scenarios", gives
   the measurements).
2. Then, unless the scenario is local work only (a fraction ``p_local_only``), a far
   target out of the arm's reach, so the base must carry the tool: forward or
   sideways (distance ``reach``, angle within ``reach_angle`` of the world x, the
   tool turned by up to ``far_yaw``) or, with probability ``p_back``, toward the base
   body (distance ``back``: the distance constraint). The hand pulls slowly, as the
   Sec. IV-C operator does (its 1.3 m pull takes 21 s): the move takes ``move_time``
   of the horizon, so the base carries the tool for seconds at 0.1-0.4 m/s; from
   ``return_at`` of the horizon the hand steps back to ``return_to`` of the way
   (Eq. 21's deactivation).

Local work has one definition, :func:`local_work`: the samples before the scenario's
local work ends (here when the far move starts; the whole horizon for local-only
scenarios; Sec. IV-C's first 12 s, ``jaxcollab.studies.problem.operator_problem``).
The base must stay still there; the metrics weigh the samples by it.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp

from jaxcollab.errors import InvalidStudy
from jaxcollab.sim import operators
from jaxcollab.sim.rollout import Scenario


def local_work(n, ts, t_end, dtype=None):
    """(n,) 1.0 on the samples ``t = k ts < t_end`` [s] (the operator works locally:
    the base must stay still), else 0.0. The one definition of local work."""
    t = jnp.arange(n) * ts
    return (t < t_end).astype(dtype or jnp.result_type(float))


@dataclasses.dataclass(frozen=True)
class ScenarioSpec:
    """The distribution :func:`generate` draws from (every draw uniform)."""

    local_box: tuple = ((-0.1, 0.29), (-0.1, 0.1), (-0.06, 0.06))  # [low, high] per axis [m]
    local_scale_min: float = 0.5  # smallest scale of the targets after the first
    local_yaw: float = 0.06  # turn of the tool at a corner during local work [rad]
    local_targets: int = 2  # targets of the local work
    corner_time: float = 0.1  # the first (corner) move's duration and hold, of the horizon
    local_fraction: tuple = (0.25, 0.3)  # of the horizon spent on local work first
    p_local_only: float = 0.5  # fraction of scenarios that are local work only: 0 or 1/k
    reach: tuple = (0.6, 1.2)  # far target, forward or sideways [m]
    reach_angle: float = 1.0  # far target's angle either side of world x [rad]
    far_yaw: float = 0.6  # largest turn of the tool toward the far target [rad]
    p_back: float = 0.35  # probability that the far target is toward the base body
    back: tuple = (0.3, 0.45)  # how far toward the base body [m]
    move_time: tuple = (0.3, 0.6)  # the far move's duration, fraction of the horizon
    return_at: float = 0.9  # when the hand steps back, fraction of the horizon
    return_to: float = 0.6  # how far it steps back to, fraction of the far target

    def __post_init__(self):
        box = self.local_box
        checks = {
            "local_box": len(box) == 3 and all(len(b) == 2 and b[0] <= 0 <= b[1] for b in box),
            "local_scale_min": 0 <= self.local_scale_min <= 1,
            "local_yaw": self.local_yaw >= 0,
            "far_yaw": self.far_yaw >= 0,
            "local_targets": isinstance(self.local_targets, int) and self.local_targets >= 1,
            "local_fraction": 0 < self.local_fraction[0] <= self.local_fraction[1] < 1,
            "corner_time": 0 < 2 * self.corner_time < self.local_fraction[0],
            "p_local_only": self.p_local_only == 0 or _is_reciprocal(self.p_local_only),
            "p_back": 0 <= self.p_back <= 1,
            "reach": 0 <= self.reach[0] <= self.reach[1],
            "back": 0 <= self.back[0] <= self.back[1],
            "move_time": 0 < self.move_time[0] <= self.move_time[1],
            "return_at": self.local_fraction[1] + self.move_time[1] <= self.return_at < 1,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise InvalidStudy(f"ScenarioSpec: inconsistent {bad} in {self}")

    @classmethod
    def create(cls, **fields):
        """A spec from a study file's table (lists become tuples); unknown keys are refused."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(fields) - names
        if unknown:
            raise InvalidStudy(
                f"unknown scenario key(s) {sorted(unknown)}; expected some of {sorted(names)}"
            )
        tup = lambda v: tuple(tup(x) for x in v) if isinstance(v, list | tuple) else v
        return cls(**{k: tup(v) for k, v in fields.items()})


def _is_reciprocal(p):
    """Whether ``p`` is 1/k for an integer k >= 1 (stratifiable: :func:`local_only`)."""
    return 0 < p <= 1 and abs(1 / p - round(1 / p)) < 1e-9


def local_only(i, p):
    """Whether scenario ``i`` of a batch is local work only, for the fraction ``p``
    (0 or 1/k): with its corner ``i % 8`` and block ``i // 8``, when
    ``(i // 8 + i % 8) % k == 0``. Any 8 k consecutive scenarios hold each corner once
    local only and k - 1 times with a far target (the one statement of this fact), so a
    fraction ``p`` of them is local only. The pattern is the same for every seed: held-out
    sets differ from training ones in their draws, not in this mix."""
    if p == 0:
        return jnp.zeros_like(i, bool)
    return (i // 8 + i % 8) % round(1 / p) == 0


def _path(t, switch, durations, targets):
    """Quintic moves: from ``switch[i]`` the target goes from ``targets[i-1]`` to
    ``targets[i]`` in ``durations[i]`` [s] (``targets[0]`` before ``switch[1]``)."""
    i = jnp.clip(jnp.searchsorted(switch, t, side="right") - 1, 0, targets.shape[0] - 1)
    u = jnp.clip((t - switch[i]) / durations[i], 0, 1)
    s = (u**3 * (10 - 15 * u + 6 * u**2))[:, None]
    prev = targets[jnp.maximum(i - 1, 0)]
    return prev + (targets[i] - prev) * s


def _uniform(key, shape=(), minval=0.0, maxval=1.0):
    """A float32 draw, in the default float: float32 and float64 runs simulate the
    same scenarios (a float64 draw from the same key is another number)."""
    u = jax.random.uniform(key, shape, jnp.float32, minval, maxval)
    return u.astype(jnp.result_type(float))


def generate(key, n, ts, p_start, spec: ScenarioSpec = ScenarioSpec(), corner=None, only=None):
    """One scenario of ``n`` samples (a pure function of ``key``; ``vmap`` it).
    ``corner`` (0-7, bits x, y, z: high if set) fixes the first target's corner and
    ``only`` whether the scenario is local work only (:func:`batch` stratifies both);
    ``None`` draws them (local only with probability ``p_local_only``).

    Returns ``(scenario, local)``: a :class:`jaxcollab.sim.Scenario` pulling the TCP
    from ``p_start`` (world, [m]) and the (n,) local-work weights (:func:`local_work`).
    """
    k = jax.random.split(key, 10)
    T = n * ts
    L = spec.local_targets
    lo, hi = (jnp.asarray([b[i] for b in spec.local_box] + [-spec.local_yaw]) for i in (0, 1))
    hi = hi.at[3].set(spec.local_yaw)
    bits = jax.random.bernoulli(k[1], jnp.float32(0.5), (L, 4))
    if corner is not None:
        bits = bits.at[0, :3].set((corner >> jnp.arange(3)) & 1 == 1)
    corners = jnp.where(bits, hi, lo)
    scale = _uniform(k[0], (L, 1), minval=spec.local_scale_min).at[0].set(1.0)
    local = scale * corners
    f_local = _uniform(k[2], (), minval=spec.local_fraction[0], maxval=spec.local_fraction[1])
    only = _uniform(k[3], ()) < spec.p_local_only if only is None else only
    angle = _uniform(k[4], (), minval=-spec.reach_angle, maxval=spec.reach_angle)
    dist = _uniform(k[5], (), minval=spec.reach[0], maxval=spec.reach[1])
    yaw = _uniform(k[9], (), minval=-spec.far_yaw, maxval=spec.far_yaw)
    out = jnp.stack([dist * jnp.cos(angle), dist * jnp.sin(angle), 0.0, yaw])
    back = jnp.stack([-_uniform(k[6], (), minval=spec.back[0], maxval=spec.back[1]), 0.0, 0.0, 0.0])
    kb, km = jax.random.split(k[7])
    far = jnp.where(_uniform(kb, ()) < spec.p_back, back, out)
    move = _uniform(km, (), minval=spec.move_time[0], maxval=spec.move_time[1]) * T
    # Local-only scenarios spread their targets over the whole horizon and stay there.
    t_local = jnp.where(only, T, f_local * T)
    # The corner first (reached in corner_time, held as long), then the other targets,
    # each reached in half its gap.
    t_corner = spec.corner_time * T
    gap = (t_local - 2 * t_corner) / max(L - 1, 1)
    last = local[-1]
    targets = jnp.concatenate(
        [
            jnp.zeros((1, 4)),
            local,
            jnp.where(only, last, far)[None],
            jnp.where(only, last, spec.return_to * far)[None],
        ]
    )
    switch = jnp.concatenate(
        [
            jnp.zeros(1),
            jnp.zeros(1),
            2 * t_corner + jnp.arange(L - 1) * gap,
            jnp.stack([t_local, jnp.where(only, T, spec.return_at * T)]),
        ]
    )
    durations = jnp.concatenate(
        [jnp.ones(1), jnp.full(1, t_corner), jnp.full(L - 1, gap / 2), jnp.stack([move, 0.15 * T])]
    )
    t = jnp.arange(n) * ts
    path = _path(t, switch, durations, targets)
    dtype = jnp.result_type(float)
    scenario = Scenario(
        jnp.zeros((n, 6), dtype),
        jnp.zeros((n, 6), dtype),
        jnp.asarray(p_start, dtype)[None, :] + path[:, :3],
        path[:, 3].astype(dtype),
        jax.tree.map(lambda g: jnp.asarray(g, dtype), operators.HAND),
    )
    return scenario, local_work(n, ts, t_local, dtype)


def batch(seed, count, n, ts, p_start, spec: ScenarioSpec = ScenarioSpec()):
    """``count`` scenarios from ``seed``: ``(scenarios, local)`` with a leading axis.
    Different seeds give independent sets (training vs held-out). The first local
    target's corner and whether the scenario is local work only are stratified
    (:func:`local_only`; a drawn flag had left seed 0's first 8 with none local only,
    and the tuned thresholds then moved the base in held-out local-only scenarios:
    docs/tuning.md)."""
    return _batch(seed, count, n, ts, jnp.asarray(p_start), spec)


@functools.partial(jax.jit, static_argnums=(1, 2, 3, 5))
def _batch(seed, count, n, ts, p_start, spec):
    """:func:`batch` as one program (op by op, it dispatched hundreds of small ones)."""
    keys = jax.random.split(jax.random.key(seed), count)
    i = jnp.arange(count)
    only = local_only(i, spec.p_local_only)
    return jax.vmap(lambda key, c, o: generate(key, n, ts, p_start, spec, c, o))(keys, i % 8, only)
