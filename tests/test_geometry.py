"""Tests for jaxcollab.geometry: closest points vs the coal GJK library, properties, gradients."""

import coal
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from jaxcollab import geometry as geo
from jaxcollab.errors import InvalidModel

X64 = jax.config.jax_enable_x64
DT = jnp.float64 if X64 else jnp.float32
# coal (float64) vs ours: round-off only in float64 (docs/method.md: 1e-9 m); float32 carries
# ~1e-7 relative error on positions of ~2 m through a few operations.
ATOL = 1e-9 if X64 else 1e-5
KINDS = ["sphere", "box", "halfspace", "capsule"]
SEEDS = range(25)
closest = jax.jit(geo.closest_points)
grad_distance = jax.jit(jax.grad(lambda *a: geo.closest_points(*a).distance, argnums=(0, 1, 2)))
jacobian = jax.jit(jax.jacrev(geo.closest_points, argnums=(0, 1, 2)))
vmap_centers = jax.jit(jax.vmap(geo.closest_points, in_axes=(None, 0, None)))
vmap_objects = jax.jit(jax.vmap(geo.closest_points, in_axes=(0, None, None)))


def rotation(rng, z=None):
    """Random rotation; with ``z`` given, its third column is ``z`` (unit)."""
    if z is None:
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        q = q * np.sign(np.diag(r))
        return q if np.linalg.det(q) > 0 else -q
    x = rng.normal(size=3)
    x = x - x.dot(z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def make(kind, rng, frame="base"):
    """Random primitive as (geometry object, coal shape, coal transform of the shape)."""
    a = lambda x: jnp.asarray(x, DT)
    c = rng.uniform(-1, 1, 3)
    radius = rng.uniform(0.05, 0.5)
    if kind == "sphere":
        return (
            geo.Sphere(a(c), a(radius), frame),
            coal.Sphere(radius),
            coal.Transform3s(np.eye(3), c),
        )
    if kind == "box":
        R, h = rotation(rng), rng.uniform(0.05, 0.6, 3)
        return geo.Box(a(c), a(R), a(h), frame), coal.Box(*(2 * h)), coal.Transform3s(R, c)
    if kind == "halfspace":
        n, off = rng.normal(size=3), rng.uniform(-0.5, 0.5)
        n /= np.linalg.norm(n)
        return geo.HalfSpace(a(n), a(off), frame), coal.Halfspace(n, off), coal.Transform3s()
    length, z = rng.uniform(0.1, 1.0), rng.normal(size=3)
    z /= np.linalg.norm(z)
    p0, p1 = c - 0.5 * length * z, c + 0.5 * length * z  # coal: along local z, centered
    obj = geo.Capsule(a(p0), a(p1), a(radius), frame)
    return obj, coal.Capsule(radius, length), coal.Transform3s(rotation(rng, z), c)


def coal_query(shape, T, center, r):
    """coal signed distance; point 1 is on the TCP sphere (o1), point 2 on the object."""
    res = coal.DistanceResult()
    s = coal.Sphere(r)
    coal.distance(s, coal.Transform3s(np.eye(3), center), shape, T, coal.DistanceRequest(), res)
    return res.min_distance, res.getNearestPoint1(), res.getNearestPoint2(), res.normal


def center_at(shape, T, r, d, rng):
    """A sphere center whose sphere is at signed distance ``d`` from the object.

    Project a random point onto the object with coal, then step back along the normal;
    for a convex object the projection stays the same.
    """
    _, _, p2, n = coal_query(shape, T, rng.uniform(-2, 2, 3), r)
    return p2 - (r + d) * n


def ref_sdf(obj, x):
    """Plain NumPy signed distance of point ``x`` to the object (independent reference)."""
    o = jax.tree_util.tree_map(lambda v: np.asarray(v, float), obj)
    if isinstance(obj, geo.Sphere):
        return np.linalg.norm(x - o.center) - o.radius
    if isinstance(obj, geo.Box):
        q = np.abs(o.R.T @ (x - o.center)) - o.half_size
        return np.linalg.norm(np.maximum(q, 0)) + min(q.max(), 0)
    if isinstance(obj, geo.HalfSpace):
        return o.normal @ x - o.offset
    a = o.p1 - o.p0
    t = np.clip((x - o.p0) @ a / (a @ a), 0, 1) if a @ a > 0 else 0.0
    return np.linalg.norm(x - o.p0 - t * a) - o.radius


def check_contact(got, want, atol=ATOL):
    d, p_sphere, p_obj, n = want
    np.testing.assert_allclose(got.distance, d, atol=atol, rtol=0)
    np.testing.assert_allclose(got.p_sphere, p_sphere, atol=atol, rtol=0)
    np.testing.assert_allclose(got.p_obj, p_obj, atol=atol, rtol=0)
    np.testing.assert_allclose(got.normal, n, atol=atol / 0.01, rtol=0)  # direction over >= 1 cm


# 1. Reference: coal --------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", SEEDS)
def test_matches_coal_out_of_contact(kind, seed):
    rng = np.random.default_rng(seed)
    obj, shape, T = make(kind, rng)
    r = rng.uniform(0.01, 0.2)
    for d in np.geomspace(0.01, 2.0, 6):
        c = center_at(shape, T, r, d, rng)
        want = coal_query(shape, T, c, r)
        assert abs(want[0] - d) < 1e-9  # the construction put it where intended
        check_contact(closest(obj, jnp.asarray(c, DT), jnp.asarray(r, DT)), want)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", SEEDS)
def test_matches_coal_in_penetration(kind, seed):
    # coal's sphere-vs-{sphere, box, capsule, halfspace} routines are analytic: in
    # penetration they return minus the depth, the nearest face for a center inside a box,
    # and p2 - p1 = min_distance * normal, as we do. The NumPy SDF double-checks the depth.
    rng = np.random.default_rng(seed)
    obj, shape, T = make(kind, rng)
    r = rng.uniform(0.05, 0.2)
    # Center outside with overlap (d > -r) or inside (d < -r), at least 2 cm off a
    # sphere's/capsule's core, where the direction is ill-conditioned (float32).
    depth = 0.3 if kind in ("box", "halfspace") else float(obj.radius) - 0.02
    for _ in range(8):
        c = center_at(shape, T, r, rng.uniform(-r - depth, 0), rng)
        want = coal_query(shape, T, c, r)
        got = closest(obj, jnp.asarray(c, DT), jnp.asarray(r, DT))
        if want[0] < -1e-6:
            check_contact(got, want)
        np.testing.assert_allclose(got.distance, ref_sdf(obj, c) - r, atol=ATOL, rtol=0)


# 2. Properties -------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", SEEDS)
def test_properties(kind, seed):
    rng = np.random.default_rng(seed)
    obj, shape, T = make(kind, rng)
    r = rng.uniform(0.01, 0.2)
    centers = [center_at(shape, T, r, d, rng) for d in (-0.3, -0.05, 0.0, 0.02, 0.5)]
    for c in centers + [rng.uniform(-2, 2, 3) for _ in range(5)]:
        got = closest(obj, jnp.asarray(c, DT), jnp.asarray(r, DT))
        assert all(v.dtype == DT for v in got)
        dp = np.asarray(got.p_obj - got.p_sphere)
        np.testing.assert_allclose(np.linalg.norm(got.normal), 1, atol=ATOL)
        np.testing.assert_allclose(dp, got.distance * got.normal, atol=ATOL)  # also inside
        if got.distance > 0:
            np.testing.assert_allclose(np.linalg.norm(dp), got.distance, atol=ATOL)
        np.testing.assert_allclose(np.linalg.norm(got.p_sphere - c), r, atol=ATOL)
        np.testing.assert_allclose(ref_sdf(obj, np.asarray(got.p_obj, float)), 0, atol=ATOL)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", range(10))
def test_transformed(kind, seed):
    rng = np.random.default_rng(seed)
    obj_base, _, _ = make(kind, rng)
    R = jnp.asarray(rotation(rng), DT)  # R_world_base
    p = jnp.asarray(rng.uniform(-2, 2, 3), DT)
    obj_world = obj_base.transformed(R, p, frame="world")
    assert obj_world.frame == "world" and hash(obj_world.frame) == hash("world")
    back = obj_world.transformed(R.T, -R.T @ p)  # base frame numbers, computed
    assert back.frame == "base" and type(back) is type(obj_base)
    jax.tree_util.tree_map(lambda x, y: np.testing.assert_allclose(x, y, atol=ATOL), back, obj_base)
    c_base = jnp.asarray(rng.uniform(-2, 2, 3), DT)
    r = jnp.asarray(0.1, DT)
    direct, via = closest(obj_base, c_base, r), closest(back, c_base, r)
    jax.tree_util.tree_map(lambda x, y: np.testing.assert_allclose(x, y, atol=ATOL), via, direct)
    world = closest(obj_world, R @ c_base + p, r)  # same query in the world frame
    np.testing.assert_allclose(R.T @ (world.p_obj - p), direct.p_obj, atol=ATOL)
    np.testing.assert_allclose(R.T @ (world.p_sphere - p), direct.p_sphere, atol=ATOL)
    np.testing.assert_allclose(R.T @ world.normal, direct.normal, atol=ATOL)
    np.testing.assert_allclose(world.distance, direct.distance, atol=ATOL)


def test_pytree_and_errors():
    obj = geo.Box(jnp.zeros(3), jnp.eye(3), jnp.ones(3), "world")
    leaves, treedef = jax.tree_util.tree_flatten(obj)
    assert len(leaves) == 3 and jax.tree_util.tree_unflatten(treedef, leaves) == obj
    with pytest.raises(InvalidModel, match="unsupported obstacle type tuple"):
        geo.closest_points((jnp.zeros(3), 1.0), jnp.zeros(3), 0.1)


def test_dtype_follows_inputs():
    obj = geo.Sphere(jnp.zeros(3, jnp.float32), jnp.asarray(1.0, jnp.float32))
    got = geo.closest_points(obj, jnp.ones(3, jnp.float32), jnp.asarray(0.1, jnp.float32))
    assert all(v.dtype == jnp.float32 for v in got)


# 3. Gradients --------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", SEEDS)
def test_gradient_matches_finite_differences(kind, seed):
    if not X64:
        pytest.skip("central differences need float64 (float32 round-off ~1e-7 / h)")
    rng = np.random.default_rng(seed)
    obj, shape, T = make(kind, rng)
    r = rng.uniform(0.01, 0.2)
    for d in (-0.04, 0.03, 0.7):  # center inside (for d < -r), overlapping, separated
        args = (obj, jnp.asarray(center_at(shape, T, r, d, rng)), jnp.asarray(r))
        x, unravel = ravel_pytree(args)  # every object leaf, the center and the radius
        f = lambda x: closest(*unravel(x)).distance
        h = 1e-6
        fd = [(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(x.size)]
        np.testing.assert_allclose(ravel_pytree(grad_distance(*args))[0], fd, rtol=1e-5, atol=1e-6)


def degenerate_cases():
    a = lambda x: jnp.asarray(x, DT)
    s = geo.Sphere(a([0.1, 0.2, 0.3]), a(0.5))
    cap = geo.Capsule(a([0.0, 0.0, 0.0]), a([0.0, 0.0, 1.0]), a(0.2))
    cap_x = geo.Capsule(a([0.0, 0.0, 0.0]), a([1.0, 0.0, 0.0]), a(0.2))
    dot = geo.Capsule(a([0.3, 0.3, 0.3]), a([0.3, 0.3, 0.3]), a(0.2))
    box = geo.Box(a([0.0, 0.0, 0.0]), a(np.eye(3)), a([0.5, 1.0, 1.5]))
    rbox = geo.Box(a([0.1, -0.2, 0.3]), a(rotation(np.random.default_rng(0))), a([0.5, 1.0, 1.5]))
    plane = geo.HalfSpace(a([0.0, 0.0, 1.0]), a(0.25))
    cases = [
        ("sphere_center", s, s.center),
        ("sphere_surface", s, a([0.6, 0.2, 0.3])),
        ("capsule_axis", cap, a([0.0, 0.0, 0.5])),
        ("capsule_end", cap, cap.p0),
        ("capsule_x_axis", cap_x, a([0.5, 0.0, 0.0])),
        ("capsule_surface", cap, a([0.2, 0.0, 0.5])),
        ("capsule_cap_surface", cap, a([0.0, 0.0, 1.2])),
        ("capsule_point", dot, dot.p0),
        ("capsule_point_generic", dot, a([1.0, 0.0, 0.0])),
        ("box_center", box, box.center),
        ("box_inside", box, a([0.1, 0.2, 0.3])),
        ("box_face", box, a([0.5, 0.2, 0.3])),
        ("box_edge", box, a([0.5, 1.0, 0.3])),
        ("box_corner", box, a([0.5, -1.0, 1.5])),
        ("box_inside_tie", box, a([0.0, 0.5, 1.0])),
        ("rbox_center", rbox, rbox.center),
        ("rbox_corner", rbox, rbox.center + rbox.R @ rbox.half_size),
        ("plane_surface", plane, a([0.3, 0.2, 0.25])),
    ]
    return [pytest.param(obj, c, id=name) for name, obj, c in cases]


@pytest.mark.parametrize("obj,c", degenerate_cases())
def test_degenerate_points_finite(obj, c):
    r = jnp.asarray(0.1, DT)
    finite = lambda v: np.testing.assert_array_equal(np.isfinite(v), True)
    got = closest(obj, c, r)
    jax.tree_util.tree_map(finite, got)
    np.testing.assert_allclose(np.linalg.norm(got.normal), 1, atol=ATOL)
    np.testing.assert_allclose(got.p_obj - got.p_sphere, got.distance * got.normal, atol=ATOL)
    np.testing.assert_allclose(got.distance, ref_sdf(obj, np.asarray(c, float)) - 0.1, atol=ATOL)
    jax.tree_util.tree_map(finite, jacobian(obj, c, r))  # every output wrt every input


def test_degenerate_directions():
    a = lambda x: jnp.asarray(x, DT)
    r = a(0.1)
    s = geo.Sphere(a([0.0, 0.0, 0.0]), a(0.5))
    np.testing.assert_array_equal(closest(s, s.center, r).normal, [1, 0, 0])
    cap_x = geo.Capsule(a([0.0, 0.0, 0.0]), a([2.0, 0.0, 0.0]), a(0.2))
    np.testing.assert_allclose(closest(cap_x, a([1.0, 0.0, 0.0]), r).normal, [0, 1, 0])
    box = geo.Box(a([0.0, 0.0, 0.0]), a(np.eye(3)), a([1.0, 1.0, 1.0]))
    got = closest(box, box.center, r)  # all faces tie: lowest axis, positive face
    np.testing.assert_array_equal(got.p_obj, [1, 0, 0])
    np.testing.assert_array_equal(got.normal, [-1, 0, 0])


# 4. jit + vmap -------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", range(5))
def test_vmap_matches_loop(kind, seed):
    rng = np.random.default_rng(seed)
    obj, _, _ = make(kind, rng)
    centers = jnp.asarray(rng.uniform(-2, 2, (16, 3)), DT)
    r = jnp.asarray(0.1, DT)
    batched = vmap_centers(obj, centers, r)
    for i, c in enumerate(centers):
        jax.tree_util.tree_map(
            lambda b, x: np.testing.assert_allclose(b[i], x, atol=ATOL), batched, closest(obj, c, r)
        )
    # Batch of objects too (leaves stacked), one center.
    objs = [make(kind, rng)[0] for _ in range(4)]
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *objs)
    batched = vmap_objects(stacked, centers[0], r)
    for i, o in enumerate(objs):
        jax.tree_util.tree_map(
            lambda b, x: np.testing.assert_allclose(b[i], x, atol=ATOL),
            batched,
            closest(o, centers[0], r),
        )
