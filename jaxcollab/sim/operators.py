"""Operators for simulation: the paper's reference-twist profiles (Sec. IV-A), a
simulated hand for Sec. IV-C, and random scenarios for sweeps and tuning."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import presets
from jaxcollab.sim.rollout import HandGains, Scenario

NO_HAND = HandGains(*(np.zeros(()) for _ in range(4)))
HAND = HandGains(**{k: np.asarray(v) for k, v in presets.HAND_GAINS.items()})  # Sec. IV-C


def smooth_steps(t, times, values, ramp=0.5):
    """Piecewise-constant ``values`` switched at ``times`` [s]: from each switch, a
    quintic of ``ramp`` seconds (a scalar, or one per switch) from where the path is to
    the next value; ``values[0]`` holds before ``times[0]``. A switch that comes
    before the previous ramp has ended starts from where that ramp had got (the path
    stays continuous). Works per column for ``values`` of shape (k, d)."""
    values = np.asarray(values, float)
    ramps = np.broadcast_to(np.asarray(ramp, float), (len(times),))
    col = (...,) + (None,) * (values.ndim - 1)
    out = np.broadcast_to(values[0], t.shape + values.shape[1:]).copy()
    for t0, r, new in zip(times, ramps, values[1:]):
        i0 = min(int(np.searchsorted(t, t0)), t.size - 1)
        start = out[i0].copy()
        u = np.clip((t - t0) / r, 0, 1)
        s = (u**3 * (10 - 15 * u + 6 * u**2))[col]
        out = np.where((t >= t0)[col], start + (new - start) * s, out)
    return out


def twist_profile(n, ts, *, axis=0, speed=0.05, t_start=0.5, t_reverse=9.5, t_stop=None, ramp=0.5):
    """Sec. IV-A's reference: ``speed`` along ``axis`` of B, reversed at ``t_reverse``
    (``presets.Reference``), each switch a quintic ramp of ``ramp`` seconds.

    ``axis`` 0-5 indexes (vx, vy, vz, wx, wy, wz); a negative ``speed`` first moves
    toward the base (the distance test). Returns a :class:`Scenario` without a hand.
    """
    t = np.arange(n) * ts
    times = [t_start, t_reverse] + ([t_stop] if t_stop is not None else [])
    values = [0.0, speed, -speed] + ([0.0] if t_stop is not None else [])
    twists = np.zeros((n, 6))
    twists[:, axis] = smooth_steps(t, times, values, ramp)
    return scenario(n, xdot_ref_base=twists)


def scenario(
    n, *, xdot_ref_base=None, xdot_ref_tool=None, target_pos=None, target_yaw=None, hand=NO_HAND
):
    """A :class:`Scenario` of ``n`` samples, zeros where not given."""
    z = lambda x, shape: np.zeros(shape) if x is None else np.asarray(x, float)
    return Scenario(
        z(xdot_ref_base, (n, 6)),
        z(xdot_ref_tool, (n, 6)),
        z(target_pos, (n, 3)),
        z(target_yaw, (n,)),
        hand,
    )


def hand_scenario(n, ts, p_start, waypoints=presets.OPERATOR_WAYPOINTS, hand=HAND, ramp=3.0):
    """The simulated hand of Sec. IV-C pulling the TCP through ``waypoints``
    (``presets.Hand``: time [s], dx, dy, dz [m], yaw [rad] from the TCP's start, and
    optionally the move's own duration [s] instead of ``ramp``)."""
    t = np.arange(n) * ts
    w = np.asarray([tuple(p[:5]) for p in waypoints], float)
    ramps = [p[5] if len(p) > 5 else ramp for p in waypoints[1:]]
    path = smooth_steps(t, w[1:, 0], w[:, 1:], ramp=ramps)
    return scenario(
        n, target_pos=np.asarray(p_start) + path[:, :3], target_yaw=path[:, 3], hand=hand
    )


def from_preset(preset: presets.Preset, n, ts, p_start):
    """The :class:`Scenario` of one of the paper's experiments, ``n`` samples of ``ts``;
    ``p_start``: the TCP's start in the world (where the hand's path is anchored)."""
    sc = preset.scenario
    if isinstance(sc, presets.Reference):
        return twist_profile(
            n,
            ts,
            axis=sc.axis,
            speed=sc.speed,
            t_start=sc.t_start,
            t_reverse=sc.t_reverse,
            t_stop=sc.t_stop,
            ramp=sc.ramp,
        )
    gains = HandGains(**{k: np.asarray(v) for k, v in sc.gains.items()})
    return hand_scenario(n, ts, p_start, sc.waypoints, gains, sc.ramp)


def random_scenario(key, n, ts, p_start, *, reach=1.5, segments=6):
    """A random hand scenario (pure function of ``key``): ``segments`` targets within
    ``reach`` [m] of the start in the ground plane, each held a while. ``vmap`` it."""
    k1, k2, k3 = jax.random.split(key, 3)
    times = jnp.linspace(0.1, 0.8, segments) * n * ts
    xy = jax.random.uniform(k1, (segments, 2), minval=-reach, maxval=reach)
    xy = xy.at[:, 0].set(jnp.abs(xy[:, 0]))  # stay in front of the base
    z = jax.random.uniform(k2, (segments,), minval=-0.1, maxval=0.1)
    yaw = jax.random.uniform(k3, (segments,), minval=-0.8, maxval=0.8)
    targets = jnp.concatenate([jnp.zeros((1, 4)), jnp.column_stack([xy, z, yaw])])
    switch = jnp.concatenate([jnp.zeros(1), times])  # targets[i] applies from switch[i]
    t = jnp.arange(n) * ts
    i = jnp.searchsorted(switch, t, side="right") - 1
    u = jnp.clip((t - switch[i]) / 1.5, 0, 1)
    s = (u**3 * (10 - 15 * u + 6 * u**2))[:, None]
    prev = targets[jnp.maximum(i - 1, 0)]
    path = prev + (targets[i] - prev) * s
    hand = jax.tree.map(jnp.asarray, HAND)
    return Scenario(
        jnp.zeros((n, 6)),
        jnp.zeros((n, 6)),
        jnp.asarray(p_start)[None, :] + path[:, :3],
        path[:, 3],
        hand,
    )


def reach_scenario(key, n, ts, p_start, toward_base, *, local=0.08, reach=(0.45, 0.8)):
    """A random hand scenario for tuning (pure function of ``key``; ``vmap`` it).

    The hand works locally for the first third of the horizon (two targets within
    ``local`` [m] of the start), then pulls the TCP out of the arm's reach: forward or
    sideways by ``reach`` [m] (singularity, manipulability), or, if ``toward_base``,
    back toward the base body (the distance constraint); from 0.6 of the horizon it
    steps partway back (the virtual arm frees the directions, Eq. 21).
    """
    k = jax.random.split(key, 4)
    T = n * ts
    wiggle = jax.random.uniform(k[0], (2, 3), minval=-local, maxval=local)
    wiggle = wiggle.at[:, 2].multiply(0.5)
    angle = jax.random.uniform(k[1], (), minval=-1.0, maxval=1.0)
    dist = jax.random.uniform(k[2], (), minval=reach[0], maxval=reach[1])
    out = dist * jnp.stack([jnp.cos(angle), jnp.sin(angle), 0.0])
    back = jnp.stack([-jax.random.uniform(k[3], (), minval=0.3, maxval=0.45), 0.0, 0.0])
    far = jnp.where(toward_base, back, out)
    targets = jnp.stack([jnp.zeros(3), wiggle[0], wiggle[1], far, 0.6 * far])
    switch = jnp.array([0.0, 0.02, 0.17, 0.33, 0.6]) * T
    t = jnp.arange(n) * ts
    i = jnp.searchsorted(switch, t, side="right") - 1
    u = jnp.clip((t - switch[i]) / (0.15 * T), 0, 1)  # each move takes 0.15 T
    s = (u**3 * (10 - 15 * u + 6 * u**2))[:, None]
    path = targets[jnp.maximum(i - 1, 0)] + (targets[i] - targets[jnp.maximum(i - 1, 0)]) * s
    return Scenario(
        jnp.zeros((n, 6)),
        jnp.zeros((n, 6)),
        jnp.asarray(p_start)[None, :] + path,
        jnp.zeros(n),
        jax.tree.map(jnp.asarray, HAND),
    )


def local_work(scenario: Scenario, p_start, radius=0.15):
    """(n,) 1.0 where the hand's target is within ``radius`` [m] of the TCP's start
    (the operator works locally, Sec. IV-C), else 0.0."""
    gap = jnp.linalg.norm(scenario.target_pos - jnp.asarray(p_start)[None], axis=-1)
    return (gap <= radius).astype(scenario.target_pos.dtype)
