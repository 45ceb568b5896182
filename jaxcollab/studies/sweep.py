"""Batched parameter sweeps: a grid or random samples of any parameter leaves, each
point evaluated by one ``vmap``-ed, jitted function, in chunks of bounded memory,
spread over all local devices with ``jax.sharding`` (the points axis of a ``Mesh``)."""

import json
from pathlib import Path

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from tqdm import tqdm


def grid(**axes):
    """Cartesian product of 1-D value lists: ``grid(m_th=[...], d_th=[...])`` gives
    ``{name: (N,)}`` with N the product of the lengths (the first name varies slowest)."""
    if not axes:
        raise ValueError("grid() needs at least one parameter axis, e.g. grid(m_th=[0.03, 0.05])")
    values = [np.asarray(v, float) for v in axes.values()]
    for name, v in zip(axes, values):
        if v.ndim != 1 or v.size == 0:
            raise ValueError(f"axis {name!r} must be a non-empty 1-D list, got shape {v.shape}")
    mesh = np.meshgrid(*values, indexing="ij")
    return {name: m.reshape(-1) for name, m in zip(axes, mesh)}


def sample(seed, n, *, log=(), **ranges):
    """``n`` uniform random points in ``ranges`` (``name=(low, high)``); names in
    ``log`` are sampled log-uniformly. Reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    points = {}
    for name, (lo, hi) in ranges.items():
        if not lo < hi or (name in log and lo <= 0):
            raise ValueError(f"range of {name!r} must satisfy 0 < low < high (log) or low < high")
        if name in log:
            points[name] = np.exp(rng.uniform(np.log(lo), np.log(hi), n))
        else:
            points[name] = rng.uniform(lo, hi, n)
    return points


def run(evaluate, points, *, chunk=256, devices=None, progress=True):
    """Evaluate ``evaluate(values) -> pytree`` at every point, batched and sharded.

    Args:
        evaluate: a pure function of one point, ``{name: value}`` -> pytree of arrays.
        points: ``{name: (N, ...)}`` as from :func:`grid` or :func:`sample`.
        chunk: points per device per call; memory is bounded by one chunk whatever
            N. Every call has the same shape (the last is padded with the last point),
            so the results are bitwise the same on 1 or D devices.
        devices: the devices of the mesh (default: ``jax.devices()``, every device of
            every process after ``jax.distributed.initialize``; each process then
            evaluates its devices' share and all get the whole result).
        progress: show a progress bar (``tqdm``).

    Returns:
        The pytree of ``evaluate`` with NumPy leaves of leading size N, gathered to the
        host once per chunk.
    """
    points = {k: np.asarray(v) for k, v in points.items()}
    sizes = {v.shape[0] for v in points.values()}
    if len(sizes) != 1:
        raise ValueError(f"every parameter needs the same number of points, got {sizes}")
    (n,) = sizes
    if not (isinstance(chunk, int) and chunk > 0):
        raise ValueError(f"chunk must be a positive number of points per device, got {chunk!r}")
    devices = jax.devices() if devices is None else list(devices)
    size = chunk * len(devices)
    shard = NamedSharding(Mesh(np.asarray(devices), ("points",)), PartitionSpec("points"))
    batched = jax.jit(jax.vmap(evaluate), in_shardings=(shard,), out_shardings=shard)
    chunks = []
    with tqdm(total=n, disable=not progress, unit="pt", desc="sweep") as bar:
        for start in range(0, n, size):
            idx = np.minimum(np.arange(start, start + size), n - 1)  # pad with the last point
            values = {k: _global(v[idx], shard) for k, v in points.items()}
            out = jax.tree.map(_gather, batched(values))
            chunks.append(jax.tree.map(lambda x: x[: min(size, n - start)], out))
            bar.update(min(size, n - start))
    return jax.tree.map(lambda *xs: np.concatenate(xs), *chunks)


def _global(x, sharding):
    """A global array from ``x``, which every process holds whole (multi-host safe)."""
    return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])


def _gather(x):
    """The whole of a sharded result on this host (all processes take part)."""
    if jax.process_count() == 1:
        return np.asarray(x)
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


def save(path, points, results, meta=None):
    """Write ``path`` (.npz: ``param/NAME`` and ``metric/NAME`` arrays) and a .json of
    ``meta`` beside it; returns the .npz path. Results must be a dict or NamedTuple."""
    path = Path(path).with_suffix(".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    results = results._asdict() if hasattr(results, "_asdict") else dict(results)
    arrays = {f"param/{k}": np.asarray(v) for k, v in points.items()}
    arrays |= {f"metric/{k}": np.asarray(v) for k, v in results.items()}
    np.savez(path, **arrays)
    path.with_suffix(".json").write_text(json.dumps(meta or {}, indent=2, default=str))
    return path


def load(path):
    """Read a sweep written by :func:`save`: ``(points, results, meta)`` dicts."""
    path = Path(path).with_suffix(".npz")
    with np.load(path) as f:
        points = {k[6:]: f[k] for k in f.files if k.startswith("param/")}
        results = {k[7:]: f[k] for k in f.files if k.startswith("metric/")}
    meta_path = path.with_suffix(".json")
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    return points, results, meta


def heatmap(path, points, values, *, x, y, title="", label=""):
    """Heat map of ``values`` (N,) over a two-parameter :func:`grid` of ``x`` by ``y``;
    the best (smallest) point is marked. Writes ``path`` (png)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, ys = np.unique(points[x]), np.unique(points[y])
    if xs.size * ys.size != np.asarray(values).size:
        raise ValueError(f"heatmap needs a full grid of {x} x {y}; use grid()")
    Z = np.full((ys.size, xs.size), np.nan)
    Z[np.searchsorted(ys, points[y]), np.searchsorted(xs, points[x])] = values
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    mesh = ax.pcolormesh(xs, ys, Z, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=label)
    best = int(np.nanargmin(values))
    ax.plot(points[x][best], points[y][best], "r*", ms=12, label="best")
    ax.set(xlabel=x, ylabel=y, title=title)
    ax.legend(loc="upper right")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
