"""Pytree structures know their type: jit's cache, which looks programs up by
structure, cannot run one class's program for another of the same fields
(jaxcollab/pytrees.py: seen in this suite, a half-space's distance computed as a
sphere's on a hash-table collision)."""

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcollab import geometry, pytrees

from helpers import DTYPE


def same_structure(a, b):
    return jax.tree.structure(a) == jax.tree.structure(b)


def _two(register):
    """Two classes of the same fields (one leaf, one static), registered by ``register``."""
    out = []
    for name in ("A", "B"):
        cls = dataclasses.make_dataclass(name, [("x", object), ("frame", str)], frozen=True)
        out.append(register(cls, data_fields=["x"], meta_fields=["frame"])(1.0, "base"))
    return out


def test_register_gives_each_type_its_own_structure():
    a, b = _two(pytrees.register)
    assert not same_structure(a, b) and same_structure(a, type(a)(2.0, "base"))
    assert not same_structure(a, type(a)(1.0, "world")), "the static field is structure"
    with pytest.raises(TypeError, match="must split"):
        pytrees.register(type(a), data_fields=["x"])  # frame forgotten


def test_the_check_can_fail():
    """jax's own registration (0.10.2) gives two such classes equal structures: the
    check above sees it, and it is why pytrees.register exists."""
    a, b = _two(jax.tree_util.register_dataclass)
    if not same_structure(a, b):
        pytest.skip("this jax's register_dataclass keeps types apart: pytrees.register could go")
    assert jax.tree.structure(a) != jax.tree.structure(_two(pytrees.register)[0])


def test_obstacles_of_equal_leaves_have_unequal_structures():
    v, s, m = jnp.ones(3, DTYPE), jnp.asarray(0.5, DTYPE), jnp.eye(3, dtype=DTYPE)
    objects = [
        geometry.Sphere(v, s),
        geometry.HalfSpace(v / jnp.sqrt(3.0), s),  # the same leaves as the sphere
        geometry.Box(v, m, v),
        geometry.Capsule(v, 2 * v, s),
    ]
    for a, b in itertools.combinations(objects, 2):
        assert not same_structure(a, b), (type(a).__name__, type(b).__name__)


def test_jit_runs_each_obstacles_own_program():
    """One jitted function, a sphere then a half-space of the same leaves: each its
    own closed form. (A wrong cache hit needs a hash collision, so this rarely fails
    with jax's registration; the structure tests above are what catch a revert.)"""
    closest = jax.jit(geometry.closest_points)
    n, off = jnp.asarray([0.0, 0.0, 1.0], DTYPE), jnp.asarray(0.2, DTYPE)
    c, r = jnp.asarray([0.3, 0.0, 0.5], DTYPE), jnp.asarray(0.1, DTYPE)
    d_sphere = float(closest(geometry.Sphere(n, off), c, r).distance)
    d_plane = float(closest(geometry.HalfSpace(n, off), c, r).distance)
    assert d_sphere == pytest.approx(np.hypot(0.3, 0.5) - 0.2 - 0.1, rel=1e-6)
    assert d_plane == pytest.approx(0.5 - 0.2 - 0.1, rel=1e-6)


def test_robots_that_differ_in_an_obstacles_type_differ_in_structure(lwr):
    """jc.step jitted with the robot as an argument: a robot whose sphere became a
    half-space of the same leaves is another program."""
    sphere = geometry.Sphere(jnp.asarray([0.0, 0.0, 1.0], DTYPE), jnp.asarray(0.2, DTYPE))
    plane = geometry.HalfSpace(sphere.center, sphere.radius)
    a, b = (lwr.with_objects((o,), ("thing",)) for o in (sphere, plane))
    assert not same_structure(a, b)
    leaves, treedef = jax.tree.flatten(b)
    assert type(jax.tree.unflatten(treedef, leaves).objects[0]) is geometry.HalfSpace
