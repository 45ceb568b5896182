"""Closest points between the virtual TCP sphere and convex primitives (Alg. 1, Eq. 16).

Closed-form replacement for the paper's GJK query. Every primitive first reduces to
the closest point on its surface to the sphere center, the signed distance of the
center (negative inside) and the unit ``normal`` pointing from the center into the
object (minus the outward surface normal at that point); ``_contact`` then adds the
sphere radius. With this convention ``p_obj - c = dist * normal`` holds on both sides
of the surface, so ``normal`` is continuous through it and, inside, points *away* from
the nearest surface point: it is the direction of motion the object resists. This is
also ``coal``'s convention (``p2 - p1 = min_distance * normal``).

Degenerate cases (values and gradients stay finite): a center exactly at a sphere's
center or on a capsule's axis takes +x, or for a capsule the direction perpendicular
to its axis in the plane of the axis and the coordinate axis least aligned with it; a
center inside a box takes the nearest face, ties going to the lowest axis index and
to the positive face. Gradients are undefined (one-sided) at these points.
"""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxcollab import pytrees
from jaxcollab.errors import InvalidModel
from jaxcollab.spatial import safe_norm

Scalar = Float[Array, ""]
Vec3 = Float[Array, "3"]
Mat3 = Float[Array, "3 3"]


def _pytree_dataclass(data_fields):
    # Frozen dataclass registered as a pytree; `frame` is static (hashable) metadata.
    def wrap(cls):
        cls = dataclasses.dataclass(frozen=True)(cls)
        return pytrees.register(cls, data_fields, meta_fields=["frame"])

    return wrap


@_pytree_dataclass(["center", "radius"])
class Sphere:
    """Solid ball."""

    center: Vec3  # [m]
    radius: Scalar  # [m]
    frame: str = "base"  # "base" or "world": where the numbers are expressed

    def transformed(self, R: Mat3, p: Vec3, frame: str = "base") -> "Sphere":
        """Maps the sphere by ``x -> R @ x + p`` and labels it with ``frame``."""
        return Sphere(R @ self.center + p, self.radius, frame)


@_pytree_dataclass(["center", "R", "half_size"])
class Box:
    """Oriented box."""

    center: Vec3  # [m]
    R: Mat3  # rotation box -> frame
    half_size: Vec3  # [m], half side lengths along the box axes
    frame: str = "base"

    def transformed(self, R: Mat3, p: Vec3, frame: str = "base") -> "Box":
        """Maps the box by ``x -> R @ x + p`` and labels it with ``frame``."""
        return Box(R @ self.center + p, R @ self.R, self.half_size, frame)


@_pytree_dataclass(["normal", "offset"])
class HalfSpace:
    """Solid ``{x : normal . x <= offset}`` (a plane and everything behind it)."""

    normal: Vec3  # unit outward normal
    offset: Scalar  # [m]
    frame: str = "base"

    def transformed(self, R: Mat3, p: Vec3, frame: str = "base") -> "HalfSpace":
        """Maps the half-space by ``x -> R @ x + p`` and labels it with ``frame``."""
        normal = R @ self.normal
        return HalfSpace(normal, self.offset + jnp.dot(normal, p), frame)


@_pytree_dataclass(["p0", "p1", "radius"])
class Capsule:
    """Segment ``[p0, p1]`` swept by a ball (``p0 == p1`` gives a sphere)."""

    p0: Vec3  # [m]
    p1: Vec3  # [m]
    radius: Scalar  # [m]
    frame: str = "base"

    def transformed(self, R: Mat3, p: Vec3, frame: str = "base") -> "Capsule":
        """Maps the capsule by ``x -> R @ x + p`` and labels it with ``frame``."""
        return Capsule(R @ self.p0 + p, R @ self.p1 + p, self.radius, frame)


Obstacle = Sphere | Box | HalfSpace | Capsule


class Contact(NamedTuple):
    """Closest points between the TCP sphere and one object, in the object's frame."""

    p_obj: Vec3  # [m] closest point on the object's surface
    p_sphere: Vec3  # [m] closest point on the sphere's surface, c + r * normal
    distance: Scalar  # [m] signed: > 0 separated, <= 0 touching/penetrating
    normal: (
        Vec3  # unit, from the sphere center into the object; p_obj - p_sphere = distance * normal
    )


def _safe_div(num: Float[Array, "*s"], den: Scalar) -> Float[Array, "*s"]:
    # Double `where`, like safe_norm: 0 (and zero gradient) where den == 0.
    ok = den != 0
    return jnp.where(ok, num / jnp.where(ok, den, 1), 0)


def _unit(x: Vec3, fallback: Vec3) -> Vec3:
    """``x / |x|``, or ``fallback`` where ``x == 0``."""
    n = safe_norm(x)
    return jnp.where(n > 0, _safe_div(x, n), fallback)


def _contact(center: Vec3, radius: Scalar, p_obj: Vec3, dist: Scalar, normal: Vec3) -> Contact:
    """Inflates a point query (center's closest surface point) by the sphere radius."""
    return Contact(p_obj, center + radius * normal, dist - radius, normal)


def _rounded_point(
    center: Vec3, core: Vec3, core_radius: Scalar, fallback: Vec3
) -> tuple[Vec3, Scalar, Vec3]:
    """Closest surface point of the ball ``|x - core| <= core_radius`` to ``center``.

    Returns the point, the signed distance of ``center`` and the inward normal.
    """
    normal = _unit(core - center, fallback)
    dist = safe_norm(core - center) - core_radius
    return core - core_radius * normal, dist, normal


def sphere_closest_point(obj: Sphere, point: Vec3) -> tuple[Vec3, Scalar, Vec3]:
    """Closest surface point, signed distance and inward normal for ``point``.

    At the sphere's center the normal is +x.
    """
    return _rounded_point(point, obj.center, obj.radius, jnp.zeros_like(point).at[0].set(1))


def capsule_closest_point(obj: Capsule, point: Vec3) -> tuple[Vec3, Scalar, Vec3]:
    """Closest surface point, signed distance and inward normal for ``point``.

    On the axis the normal is perpendicular to it (see module docstring); a degenerate
    capsule (``p0 == p1``) behaves as a sphere at ``p0``.
    """
    axis = obj.p1 - obj.p0
    aa = jnp.dot(axis, axis)
    t = jnp.clip(_safe_div(jnp.dot(point - obj.p0, axis), aa), 0, 1)
    e = jnp.zeros_like(point).at[jnp.argmin(jnp.abs(axis))].set(1)
    perpendicular = _unit(e - _safe_div(jnp.dot(e, axis) * axis, aa), e)
    return _rounded_point(point, obj.p0 + t * axis, obj.radius, perpendicular)


def halfspace_closest_point(obj: HalfSpace, point: Vec3) -> tuple[Vec3, Scalar, Vec3]:
    """Closest surface point, signed distance and inward normal (``-normal``) for ``point``."""
    dist = jnp.dot(obj.normal, point) - obj.offset
    return point - dist * obj.normal, dist, -obj.normal


def box_closest_point(obj: Box, point: Vec3) -> tuple[Vec3, Scalar, Vec3]:
    """Closest surface point, signed distance and inward normal for ``point``.

    Inside, the nearest face wins (ties: lowest axis, positive face). The distance is
    continuous; its gradient jumps where the nearest face or clamped axes change.
    """
    h = obj.half_size
    x = obj.R.T @ (point - obj.center)  # box frame
    q = jnp.clip(x, -h, h)
    # Outside: clamping gives the surface point.
    n_out = _unit(q - x, jnp.zeros_like(x))
    d_out = safe_norm(q - x)
    # Inside: push the nearest face's coordinate out to the face.
    gap = h - jnp.abs(x)
    k = jnp.argmin(gap)
    e = jnp.zeros_like(x).at[k].set(1)
    s = jnp.where(x[k] >= 0, 1, -1).astype(x.dtype)
    q_in = x + e * (s * h[k] - x[k])
    inside = jnp.all(gap >= 0)
    q = jnp.where(inside, q_in, q)
    n_local = jnp.where(inside, -s * e, n_out)
    dist = jnp.where(inside, -gap[k], d_out)
    return obj.R @ q + obj.center, dist, obj.R @ n_local


_CLOSEST_POINT = {
    Sphere: sphere_closest_point,
    Box: box_closest_point,
    HalfSpace: halfspace_closest_point,
    Capsule: capsule_closest_point,
}


def closest_points(obj: Obstacle, center: Vec3, radius: Scalar) -> Contact:
    """Closest points between the TCP sphere and ``obj`` (Alg. 1), closed form.

    Dispatches on the Python type of ``obj`` (static under ``jit``). Values and
    gradients are finite for every finite input; see the module docstring for the
    degenerate directions. Single instance: ``vmap`` for batches.

    Args:
        obj: the object, in the same frame as ``center``.
        center: sphere center [m], shape (3,).
        radius: sphere radius [m].

    Returns:
        The :class:`Contact`, in the frame of ``obj``.
    """
    try:
        closest_point = _CLOSEST_POINT[type(obj)]
    except KeyError:
        raise InvalidModel(
            f"closest_points: unsupported obstacle type {type(obj).__name__}"
        ) from None
    assert center.shape == (3,), center.shape
    return _contact(center, radius, *closest_point(obj, center))


def to_base(objects, R_world_base, p_world_base):
    """Express world-attached objects in B (base-attached ones are returned as is)."""
    R_base_world = R_world_base.T
    p_base_world = -R_base_world @ p_world_base
    return tuple(
        o.transformed(R_base_world, p_base_world, frame="base") if o.frame == "world" else o
        for o in objects
    )


def contacts(objects, p_base_tcp, radius) -> Contact:
    """Closest points between the TCP sphere and each object, stacked on axis 0."""
    dtype = p_base_tcp.dtype
    if not objects:
        z = jnp.zeros((0, 3), dtype)
        return Contact(p_obj=z, p_sphere=z, distance=jnp.zeros(0, dtype), normal=z)
    each = [closest_points(o, p_base_tcp, radius) for o in objects]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *each)


def validate(obj, name="object"):
    """Host-side checks of a primitive; raises ``ValueError`` naming what is wrong."""
    import numpy as np

    if not isinstance(obj, Sphere | Box | HalfSpace | Capsule):
        raise InvalidModel(f"{name}: unsupported constraint object {obj!r}")
    if obj.frame not in ("base", "world"):
        raise InvalidModel(f"{name}: frame must be 'base' or 'world', got {obj.frame!r}")
    leaves = {k: np.asarray(v, float) for k, v in vars(obj).items() if k != "frame"}
    for k, v in leaves.items():
        if not np.all(np.isfinite(v)):
            raise InvalidModel(f"{name}: {k} must be finite, got {v}")
    if "radius" in leaves and not leaves["radius"] >= 0:
        raise InvalidModel(f"{name}: radius must be >= 0, got {leaves['radius']}")
    if isinstance(obj, Box):
        R = leaves["R"]
        if not np.all(leaves["half_size"] > 0):
            raise InvalidModel(f"{name}: half_size must be > 0, got {leaves['half_size']}")
        if not (np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
            raise InvalidModel(f"{name}: R must be a rotation matrix, got {R}")
    if isinstance(obj, HalfSpace) and not np.isclose(
        np.linalg.norm(leaves["normal"]), 1, atol=1e-6
    ):
        raise InvalidModel(f"{name}: normal must be a unit vector, got {leaves['normal']}")
