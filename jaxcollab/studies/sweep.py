"""Batched parameter sweeps: a grid or random samples of any parameter leaves, each
point evaluated by one ``vmap``-ed, jitted function, in chunks of bounded memory,
spread over all local devices with ``jax.sharding`` (the points axis of a ``Mesh``), and
over processes once :func:`distributed` has joined a ``jax.distributed`` run."""

import json
import os
from pathlib import Path

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from tqdm import tqdm

from jaxcollab.errors import InvalidStudy


def grid(**axes):
    """Cartesian product of 1-D value lists: ``grid(m_th=[...], d_th=[...])`` gives
    ``{name: (N,)}`` with N the product of the lengths (the first name varies slowest)."""
    if not axes:
        raise InvalidStudy("grid() needs at least one parameter axis, e.g. grid(m_th=[0.03, 0.05])")
    values = [np.asarray(v, float) for v in axes.values()]
    for name, v in zip(axes, values):
        if v.ndim != 1 or v.size == 0:
            raise InvalidStudy(f"axis {name!r} must be a non-empty 1-D list, got shape {v.shape}")
    mesh = np.meshgrid(*values, indexing="ij")
    return {name: m.reshape(-1) for name, m in zip(axes, mesh)}


def axes(section):
    """``{name: 1-D values}`` from ``name = {start, stop, num}`` or ``name = [values]``."""
    out = {}
    for name, spec in section.items():
        if isinstance(spec, dict):
            try:
                out[name] = np.linspace(spec["start"], spec["stop"], int(spec["num"]))
            except KeyError as e:
                raise InvalidStudy(
                    f"grid axis {name!r} needs start, stop and num; missing {e}"
                ) from None
        else:
            out[name] = np.asarray(spec, float)
    return out


def sample(seed, n, *, log=(), **ranges):
    """``n`` uniform random points in ``ranges`` (``name=(low, high)``); names in
    ``log`` are sampled log-uniformly. Reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    points = {}
    for name, (lo, hi) in ranges.items():
        if not lo < hi or (name in log and lo <= 0):
            raise InvalidStudy(f"range of {name!r} must satisfy 0 < low < high (log) or low < high")
        if name in log:
            points[name] = np.exp(rng.uniform(np.log(lo), np.log(hi), n))
        else:
            points[name] = rng.uniform(lo, hi, n)
    return points


def lines(center: dict, axes: dict):
    """Points of one-parameter scans through ``center`` (``{name: value}``): for each
    name of ``axes`` (``{name: 1-D values}``) its values with every other name at the
    center. Returns ``(points, line)``, ``line`` (N,) the scanned name of each point."""
    names = list(center)
    points, line = {n: [] for n in names}, []
    for name, values in axes.items():
        for v in np.asarray(values, float):
            for n in names:
                points[n].append(v if n == name else center[n])
            line.append(name)
    return {n: np.asarray(v) for n, v in points.items()}, np.asarray(line)


def near_best(points, loss, feasible=None, *, rel=0.01, line=None, best=None):
    """The best feasible point and how flat the loss is there: the points within
    ``rel`` of the best loss (feasible ones), and per parameter the range of values
    they span; a parameter whose range spans its whole axis does not matter (within
    ``rel``) and is reported as such rather than by a value. With ``line`` (from
    :func:`lines`), each parameter's range is read on its own scan only, and ``best``
    (a loss, e.g. the tuner's) may set the reference.

    Returns ``{"loss", "feasible", "within": N, "params": {name: {"best", "low",
    "high", "matters"}}}`` (``feasible`` False: no feasible point; then nothing else)."""
    loss = np.asarray(loss, float)
    ok = np.isfinite(loss) if feasible is None else np.isfinite(loss) & np.asarray(feasible)
    if not ok.any():
        return {"loss": None, "feasible": False, "within": 0, "params": {}}
    i = int(np.argmin(np.where(ok, loss, np.inf)))
    ref = loss[i] if best is None else min(loss[i], best)
    near = ok & (loss <= ref + rel * abs(ref))
    params = {}
    for name, v in points.items():
        on = np.ones(len(loss), bool) if line is None else np.asarray(line) == name
        axis, span = np.unique(v[on]), np.unique(v[on & near])
        if span.size == 0:  # no point of this scan within rel: only the best matters
            span = np.asarray([v[i]])
        params[name] = {
            "best": float(v[i]) if line is None else None,
            "low": float(span.min()),
            "high": float(span.max()),
            "matters": bool(span.min() > axis.min() or span.max() < axis.max()),
        }
    return {"loss": float(ref), "feasible": True, "within": int(near.sum()), "params": params}


def describe(flat, digits=3):
    """One line per parameter of :func:`near_best`: its 1 % range, or that it does
    not matter over the range scanned."""
    out = []
    for name, p in flat["params"].items():
        lo, hi = f"{p['low']:.{digits}g}", f"{p['high']:.{digits}g}"
        if not p["matters"]:
            out.append(f"{name}: does not matter (within 1 % over {lo}-{hi})")
        else:
            out.append(f"{name}: {lo}-{hi} within 1 % of the best")
    return out


CPU_CHUNK = 64  # points per device per call where device memory is not reported (CPU)
PROBE = 8  # points per device of the program compiled to measure bytes per point


def free_memory(device):
    """Bytes ``device`` can still allocate (``memory_stats``: ``bytes_limit`` minus
    ``bytes_in_use``), or ``None`` where it does not say (the CPU)."""
    try:
        stats = device.memory_stats()
    except Exception:  # noqa: BLE001  (backends without memory statistics)
        return None
    if not stats or "bytes_limit" not in stats:
        return None
    return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))


def fit(per_item, free, n, *, fraction=0.6, fixed=0):
    """How many items of ``per_item`` bytes fit in ``fraction`` of ``free`` bytes
    beside ``fixed`` bytes, at least 1 and at most ``n``."""
    return int(max(1, min(n, (fraction * free - fixed) // max(per_item, 1))))


def balanced(chunk, n):
    """The smallest chunk that covers ``n`` in as many calls as ``chunk`` would (less padding)."""
    calls = -(-n // chunk)
    return -(-n // calls)


def run(
    evaluate,
    points,
    *,
    chunk="auto",
    data=None,
    devices=None,
    progress=True,
    memory_fraction=0.6,
):
    """Evaluate ``evaluate(values) -> pytree`` at every point, batched and sharded.

    Args:
        evaluate: a pure function of one point, ``{name: value}`` -> pytree of arrays;
            ``evaluate(values, data)`` when ``data`` is given.
        points: ``{name: (N, ...)}`` as from :func:`grid` or :func:`sample`.
        chunk: points per device per call; memory is bounded by one chunk whatever
            N. Every call has the same shape (the last is padded with the last point),
            so the results are bitwise the same on 1 or D devices. ``"auto"``: as many
            as fit in ``memory_fraction`` of the device's free memory, measured from
            the compiled program of ``PROBE`` points (XLA's ``memory_analysis``); where
            the device reports no memory (CPU), ``CPU_CHUNK``. Calls are balanced so
            the last one pads little.
        data: a pytree every point reads (scenarios, say), passed as an argument,
            replicated on every device, rather than baked into the program as a
            constant (which multi-process runs refuse and large batches make slow).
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
        raise InvalidStudy(f"every parameter needs the same number of points, got {sizes}")
    (n,) = sizes
    if chunk != "auto" and not (isinstance(chunk, int) and chunk > 0):
        raise InvalidStudy(
            f"chunk must be 'auto' or a positive number of points per device, got {chunk!r}"
        )
    devices = jax.devices() if devices is None else list(devices)
    mesh = Mesh(np.asarray(devices), ("points",))
    shard = NamedSharding(mesh, PartitionSpec("points"))
    if data is None:
        batched = jax.jit(jax.vmap(evaluate), in_shardings=(shard,), out_shardings=shard)
        args = ()
    else:
        rep = NamedSharding(mesh, PartitionSpec())
        args = (jax.tree.map(lambda x: _global(np.asarray(x), rep), data),)
        batched = jax.jit(
            jax.vmap(evaluate, in_axes=(0, None)), in_shardings=(shard, rep), out_shardings=shard
        )
    per_device = -(-n // len(devices))
    if chunk == "auto":
        chunk = auto_chunk(batched, points, args, shard, per_device, memory_fraction)
    chunk = balanced(min(chunk, per_device), per_device)
    size = chunk * len(devices)
    chunks = []
    with tqdm(total=n, disable=not progress, unit="pt", desc="sweep") as bar:
        for start in range(0, n, size):
            idx = np.minimum(np.arange(start, start + size), n - 1)  # pad with the last point
            values = {k: _global(v[idx], shard) for k, v in points.items()}
            out = jax.tree.map(_gather, batched(values, *args))
            chunks.append(jax.tree.map(lambda x: x[: min(size, n - start)], out))
            bar.update(min(size, n - start))
    return jax.tree.map(lambda *xs: np.concatenate(xs), *chunks)


def auto_chunk(batched, points, args, shard, per_device, fraction=0.6):
    """Points per device that fit the device's free memory (see :func:`run`)."""
    devices = list(shard.mesh.devices.flat)
    free = free_memory(devices[0])
    if free is None:
        return min(CPU_CHUNK, per_device)
    probe = min(PROBE, per_device)
    shapes = {
        k: jax.ShapeDtypeStruct((probe * len(devices), *v.shape[1:]), v.dtype, sharding=shard)
        for k, v in points.items()
    }
    m = batched.lower(shapes, *args).compile().memory_analysis()
    per_point = (m.temp_size_in_bytes + m.output_size_in_bytes) / probe
    return fit(per_point, free, per_device, fraction=fraction, fixed=m.argument_size_in_bytes)


def _global(x, sharding):
    """A global array from ``x``, which every process holds whole (multi-host safe)."""
    return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])


def _gather(x):
    """The whole of a sharded result on this host (all processes take part)."""
    if jax.process_count() == 1:
        return np.asarray(x)
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


def npz_path(path):
    """``path`` ending in .npz: ``tuning/mth_dth.sweep`` -> ``tuning/mth_dth.sweep.npz``."""
    path = Path(path)
    return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")


def save(path, points, results, meta=None):
    """Write ``path`` (.npz: ``param/NAME`` and ``metric/NAME`` arrays) and a .json of
    ``meta`` beside it; returns the .npz path. Results must be a dict or NamedTuple."""
    path = npz_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    results = results._asdict() if hasattr(results, "_asdict") else dict(results)
    arrays = {f"param/{k}": np.asarray(v) for k, v in points.items()}
    arrays |= {f"metric/{k}": np.asarray(v) for k, v in results.items()}
    np.savez(path, **arrays)
    path.with_suffix(".json").write_text(json.dumps(meta or {}, indent=2, default=str))
    return path


def load(path):
    """Read a sweep written by :func:`save`: ``(points, results, meta)`` dicts."""
    path = npz_path(path)
    with np.load(path) as f:
        points = {k[6:]: f[k] for k in f.files if k.startswith("param/")}
        results = {k[7:]: f[k] for k in f.files if k.startswith("metric/")}
    meta_path = path.with_suffix(".json")
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    return points, results, meta


def heatmap(path, points, values, *, x, y, title="", label="", feasible=None):
    """Heat map of ``values`` (N,) over a two-parameter :func:`grid` of ``x`` by ``y``;
    the best (smallest) feasible point is marked, infeasible points are hatched
    (``feasible`` (N,) bool). Writes ``path`` (png)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, ys = np.unique(points[x]), np.unique(points[y])
    if xs.size * ys.size != np.asarray(values).size:
        raise InvalidStudy(f"heatmap needs a full grid of {x} x {y}; use grid()")
    Z = np.full((ys.size, xs.size), np.nan)
    Z[np.searchsorted(ys, points[y]), np.searchsorted(xs, points[x])] = values
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    mesh = ax.pcolormesh(xs, ys, Z, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=label)
    ok = np.ones(Z.size, bool) if feasible is None else np.asarray(feasible, bool)
    if not ok.all():
        F = np.zeros((ys.size, xs.size))
        F[np.searchsorted(ys, points[y]), np.searchsorted(xs, points[x])] = ~ok
        ax.contourf(xs, ys, F, levels=[0.5, 1.5], colors="none", hatches=["//"])
    if ok.any():
        best = int(np.nanargmin(np.where(ok, values, np.nan)))
        ax.plot(points[x][best], points[y][best], "r*", ms=12, label="best feasible")
        ax.legend(loc="upper right")
    ax.set(xlabel=x, ylabel=y, title=title)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def distributed(coordinator=None, num_processes=None, process_id=None):
    """Join a ``jax.distributed`` run (before anything runs on a device) when a
    coordinator is given, here or as ``JAX_COORDINATOR_ADDRESS`` (with
    ``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID``; unset ones are left to JAX's cluster
    detection, e.g. SLURM's). Returns whether this is a multi-process run."""
    env = os.environ
    coordinator = coordinator or env.get("JAX_COORDINATOR_ADDRESS")
    if num_processes is None and env.get("JAX_NUM_PROCESSES"):
        num_processes = int(env["JAX_NUM_PROCESSES"])
    if process_id is None and env.get("JAX_PROCESS_ID"):
        process_id = int(env["JAX_PROCESS_ID"])
    if coordinator is None and num_processes is None and process_id is None:
        return False
    if not jax.distributed.is_initialized():
        jax.distributed.initialize(coordinator, num_processes, process_id)
    return jax.process_count() > 1
