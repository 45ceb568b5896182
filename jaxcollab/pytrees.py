"""Dataclasses as pytree nodes whose structure knows their type.

``jax.tree_util.register_dataclass`` (jax 0.10.2) gives two classes with the same
fields structures that compare *equal* while their hashes differ:
``tree_structure(Sphere(c, r)) == tree_structure(HalfSpace(n, o))``. jit's cache looks
programs up by structure, so on a hash-table collision it ran the sphere's distance
for a half-space (seen in the test suite: 1.79 m for 0.01 m). :func:`register` uses a
per-type custom node instead, whose structures compare unequal across types
(``tests/test_pytrees.py``). Used where classes of the same fields stand in one place
(the obstacles of ``Robot.objects``); elsewhere each place holds one class, and jax's
registration flattens faster (C++).
"""

import dataclasses

import jax
from jax.tree_util import GetAttrKey


def register(cls, data_fields, meta_fields=()):
    """Registers the dataclass ``cls`` as a pytree node: ``data_fields`` are children
    (traced), ``meta_fields`` static (hashable) data of the structure. Rebuilt by
    ``cls(**fields)``, as ``jax.tree_util.register_dataclass`` does. Returns ``cls``."""
    data_fields, meta_fields = tuple(data_fields), tuple(meta_fields)
    fields = {f.name for f in dataclasses.fields(cls)}
    if set(data_fields) | set(meta_fields) != fields or set(data_fields) & set(meta_fields):
        raise TypeError(f"{cls.__name__}: data and meta fields must split {sorted(fields)}")

    def flatten_with_keys(x):
        children = [(GetAttrKey(n), getattr(x, n)) for n in data_fields]
        return children, tuple(getattr(x, n) for n in meta_fields)

    def flatten(x):
        return [getattr(x, n) for n in data_fields], tuple(getattr(x, n) for n in meta_fields)

    def unflatten(meta, children):
        return cls(**dict(zip(meta_fields, meta)), **dict(zip(data_fields, children)))

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls
