"""Parameter groups and their bounds: each leaf's default, admissible range and unit,
declared once on its field (:func:`leaf`), and the checks derived from them.

A group is a frozen pytree dataclass of array leaves (:func:`group`): the core's
(``jaxcollab.params``) and each constraint's ``Params`` (``jaxcollab.constraints``).
``jaxcollab.params.ControllerParams`` gathers them; host validation (with its
messages), the traced admissibility of ``step`` and the tuner's reparametrization all
read the bounds from there.
"""

import dataclasses
from typing import NamedTuple

import jax


class Bound(NamedTuple):
    """The admissible range of one leaf, and the equation that asks for it.

    ``value > low`` (``>=`` where ``low_closed``), ``value <= high``, and
    ``value > leaf[above]`` (the orderings ``x- < x+`` of the interpolator, Eq. 10).
    """

    low: float | None = None
    high: float | None = None
    low_closed: bool = False
    above: str | None = None  # the leaf this one must exceed
    source: str = ""  # cited in the message, e.g. "Eq. 9"
    order_source: str = ""  # the equation behind ``above``
    label: str = ""  # how the message names the leaf (default: its name)
    note: str = ""  # why, in words, after the bound


def leaf(default, bound=Bound(), *, unit="-", doc="", symbol=None):
    """A parameter field: its preset ``default`` (a number, or a tuple for a vector
    leaf; the shape of one sample), its :class:`Bound`, its ``unit``, a ``doc`` line
    and the ``symbol`` the figures draw its threshold line with (default: its name)."""
    meta = dict(default=default, bound=bound, unit=unit, doc=doc, symbol=symbol)
    return dataclasses.field(metadata=meta)


def group(cls):
    """``cls`` as a frozen dataclass registered as a pytree whose fields are all leaves."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    return jax.tree_util.register_dataclass(cls, data_fields=names, meta_fields=[])


def fields(cls) -> dict:
    """``{leaf name: its metadata}`` of a group (class or instance), in field order."""
    return {f.name: f.metadata for f in dataclasses.fields(cls)}


def checks(bounds: dict, flat: dict, xp):
    """``(ok, message)`` per bound, in table order; ``ok`` is elementwise (``xp`` is
    ``numpy`` on the host, ``jax.numpy`` traced)."""
    for name, b in bounds.items():
        v, label = flat[name], b.label or name
        src = f" ({b.source})" if b.source else ""
        if b.low is not None and b.high is not None:
            ok = (v >= b.low if b.low_closed else v > b.low) & (v <= b.high)
            lo = "[" if b.low_closed else "("
            yield (
                ok,
                lambda v=v, n=label, lo=lo, b=b, src=src: (
                    f"{n} must be in {lo}{b.low:g}, {b.high:g}]{src}, got {v!s}"
                ),
            )
        elif b.low is not None:
            op = ">=" if b.low_closed else ">"
            ok = v >= b.low if b.low_closed else v > b.low
            note = f" {b.note}" if b.note else ""
            yield (
                ok,
                lambda v=v, n=label, op=op, b=b, src=src, note=note: (
                    f"{n} must be {op} {b.low:g}{note}{src}, got {v!s}"
                ),
            )
        if b.above is not None:
            w = flat[b.above]
            yield (
                xp.asarray(w < v),
                lambda v=v, w=w, name=name, b=b: (
                    f"{b.above} ({w!s}) must be < {name} ({v!s}) ({b.order_source}: x- < x+)"
                ),
            )
