"""Tunable controller parameters: pytrees of array leaves (vmap-able, differentiable).

Anything that changes the program (which constraints, options) lives in
:class:`jaxcollab.ControllerConfig` instead.
"""

import dataclasses
import json
import warnings
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import presets
from jaxcollab.errors import InvalidConfig, InvalidParams, RulesMismatch, read_file


def _pytree(cls):
    cls = dataclasses.dataclass(frozen=True)(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    return jax.tree_util.register_dataclass(cls, data_fields=names, meta_fields=[])


@_pytree
class DampingParams:
    """Damping control, Eq. (1)."""

    B: jax.Array  # (6,) diagonal of B [N s/m x3, N m s/rad x3], > 0


@_pytree
class DlsParams:
    """Adaptive damped least squares, Eqs. (8)-(9)."""

    eps: jax.Array  # ε: sigma_m below which damping starts [-]
    lambda_max: jax.Array  # λ̄: damping reached at sigma_m = 0 [-]


@_pytree
class ManipulabilityParams:
    """Manipulability constraint, Eqs. (13)-(15)."""

    m_min: jax.Array  # manipulability where the arm stops (a = 0)
    m_th: jax.Array  # manipulability where the base starts taking over (a = 1)
    alpha: jax.Array  # weight of the joint-limit penalty beta(q), in [0, 1]


@_pytree
class DistanceParams:
    """Distance-to-objects constraint, Algorithm 1 and Eq. (16)."""

    d_min: jax.Array  # distance where the axis locks (a = 0) [m], > 0
    d_th: jax.Array  # distance where the base starts taking over (a = 1) [m]
    radius: jax.Array  # radius of the virtual sphere around the TCP [m]
    axis_tol: jax.Array  # |dp_i| <= axis_tol counts as "axis unconstrained" [m]


@_pytree
class AngularParams:
    """Angular-deviation constraint, Eq. (17)."""

    dtheta_th: jax.Array  # deviation where the base starts taking over (a = 1) [rad]
    dtheta_max: jax.Array  # deviation where the arm stops rotating (a = 0) [rad]


@_pytree
class DeactivationParams:
    """Constraint deactivation, Eq. (21)."""

    T_deact: jax.Array  # duration t_end - t_start of the ramp back to 1 [s]


_GROUPS = {
    "damping": DampingParams,
    "dls": DlsParams,
    "manipulability": ManipulabilityParams,
    "distance": DistanceParams,
    "angular": AngularParams,
    "deactivation": DeactivationParams,
}
_GROUP_OF = {f.name: g for g, c in _GROUPS.items() for f in dataclasses.fields(c)}


@_pytree
class ControllerParams:
    """Every tunable number of the controller, grouped by the paper's concepts."""

    damping: DampingParams
    dls: DlsParams
    manipulability: ManipulabilityParams
    distance: DistanceParams
    angular: AngularParams
    deactivation: DeactivationParams

    @classmethod
    def paper(cls, experiment="operator", *, dtype=None, **overrides):
        """Parameters of one of the paper's experiments (docs/method.md §10), validated.

        Args:
            experiment: one of ``singularity``, ``manipulability``, ``distance``,
                ``angular`` (Sec. IV-A) or ``operator`` (Sec. IV-C).
            dtype: float dtype of the leaves (default: JAX's default float).
            **overrides: any leaf by name, e.g. ``m_th=0.05``.
        """
        values = dict(presets.get(experiment).params)  # UnknownExperiment if not one
        unknown = set(overrides) - set(values)
        if unknown:
            raise InvalidParams(
                f"unknown parameter(s) {sorted(unknown)}; expected some of {sorted(values)}"
            )
        values.update(overrides)
        # Strong (not weak) dtypes: a later value of another precision must not recompile.
        dtype = jnp.dtype(dtype) if dtype is not None else jnp.result_type(float)
        groups = {g: {} for g in _GROUPS}
        for name, v in values.items():
            groups[_GROUP_OF[name]][name] = jnp.asarray(v, dtype)
        return validate(cls(**{g: _GROUPS[g](**kw) for g, kw in groups.items()}))

    def replace(self, **leaves):
        """Return a copy with leaves replaced by name, e.g. ``p.replace(m_th=0.05)``.

        New values take the dtype of the leaves they replace (so no recompilation).
        Not validated (it runs under ``jit``/``vmap``); call :func:`validate` on the host.
        """
        unknown = set(leaves) - set(_GROUP_OF)
        if unknown:
            raise InvalidParams(
                f"unknown parameter(s) {sorted(unknown)}; expected some of {sorted(_GROUP_OF)}"
            )
        new = {}
        for name, v in leaves.items():
            g = _GROUP_OF[name]
            old = getattr(getattr(self, g), name)
            new.setdefault(g, {})[name] = jnp.asarray(v, getattr(old, "dtype", None))
        return dataclasses.replace(
            self,
            **{g: dataclasses.replace(getattr(self, g), **kw) for g, kw in new.items()},
        )

    def save(self, path, config=None):
        """Write ``{"params": {name: value}, "rules": {...}}`` as JSON (what :meth:`load`
        reads). ``rules`` records ``config.rules()`` (a ``ControllerConfig``'s
        :data:`~jaxcollab.config.RULES`), the controller the values were chosen under."""
        doc = {"params": {k: np.asarray(v).tolist() for k, v in self.flat().items()}}
        if config is not None:
            doc["rules"] = config.rules()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(doc, indent=2) + "\n")
        return path

    @classmethod
    def load(cls, path, *, experiment="operator", dtype=None, config=None):
        """Parameters from a JSON file (e.g. ``jaxcollab tune``'s ``params.json``) over
        the preset ``experiment``; checked by :func:`read` and validated like :meth:`paper`.

        Where the file records rules and ``config`` is given, the rules are checked and
        any that differs is named in a :class:`~jaxcollab.errors.RulesMismatch` warning:
        values tuned under one rule may not carry over to another.
        """
        values, rules = read(path)
        if rules is not None and config is not None:
            try:
                differ = config.rules_differ(rules)
            except InvalidConfig as e:
                raise InvalidParams(f"{path}: {e}") from None
            if differ:
                warnings.warn(
                    f"{path} was chosen under other controller rules than it now runs "
                    f"under ({'; '.join(differ)}); its values may not carry over",
                    RulesMismatch,
                    stacklevel=2,
                )
        try:
            return cls.paper(experiment, dtype=dtype, **values)
        except InvalidParams as e:
            raise InvalidParams(f"{path}: {e}") from None

    def flat(self):
        """The leaves as a ``{name: array}`` dict (names as in :meth:`replace`)."""
        return {
            f.name: getattr(getattr(self, g), f.name)
            for g, c in _GROUPS.items()
            for f in dataclasses.fields(c)
        }


def read(path) -> tuple[dict, dict | None]:
    """The ``{name: value}`` and the rules of a parameter file, checked on the host.

    The file holds ``{"params": {name: value}, "rules": {rule: value}}`` (what
    :meth:`ControllerParams.save` writes) or a plain ``{name: value}``. Each value must
    be a number (``B``: a list of 6). Anything else raises :class:`InvalidParams` as
    ``FILE: KEY: what is wrong; what is allowed``. Returns ``(values, rules)``,
    ``rules`` None where the file records none (``ControllerConfig.rules_differ``
    checks them).
    """
    doc = read_file(path, json.loads, "JSON", "parameters", InvalidParams)
    if not isinstance(doc, dict):
        raise InvalidParams(f"{path}: must hold a JSON object, got {_kind(doc)}")
    if "params" in doc:
        extra = sorted(set(doc) - {"params", "rules"})
        if extra:
            raise InvalidParams(f"{path}: {extra[0]}: unknown key; allowed: params, rules")
        values, prefix = doc["params"], "params."
        if not isinstance(values, dict):
            raise InvalidParams(f"{path}: params: must be an object {{name: value}}")
    else:
        values, prefix = doc, ""
    if not values:
        raise InvalidParams(f"{path}: {prefix or 'the file'} sets no parameter; allowed: {_LEAVES}")
    checked = {}
    for name, v in values.items():
        where = f"{path}: {prefix}{name}"
        if name not in _GROUP_OF:
            raise InvalidParams(f"{where}: unknown parameter; allowed: {_LEAVES}")
        n = 6 if name == "B" else None
        good = (
            _is_number(v)
            if n is None
            else (isinstance(v, list) and len(v) == n and all(map(_is_number, v)))
        )
        if not good:
            want = "a number" if n is None else f"a list of {n} numbers"
            raise InvalidParams(f"{where}: must be {want}, got {_kind(v)}")
        checked[name] = v
    rules = doc.get("rules") if "params" in doc else None
    if rules is not None and not isinstance(rules, dict):
        raise InvalidParams(f"{path}: rules: must be an object {{rule: value}}, got {_kind(rules)}")
    return checked, rules


_LEAVES = ", ".join(_GROUP_OF)


def _is_number(v):
    return isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)


def _kind(v):
    """How a message names a JSON value: its type, and the value where it is short."""
    kind = {
        type(None): "null",
        bool: "a boolean",
        str: "a string",
        list: "a list",
        dict: "an object",
    }.get(type(v), "a number")
    if isinstance(v, list):
        return f"a list of {len(v)}"
    return kind if v is None or isinstance(v, dict) else f"{kind} {json.dumps(v)}"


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


#: The one table of parameter bounds: host validation (with its messages), the traced
#: admissibility of ``step`` and the tuner's reparametrization are all derived from it.
BOUNDS = {
    "B": Bound(low=0.0, source="Eq. 1", label="damping B", note="in every direction"),
    "eps": Bound(low=0.0, source="Eq. 9"),
    "lambda_max": Bound(low=0.0, source="Eq. 9"),
    "m_min": Bound(low=0.0, low_closed=True),
    "m_th": Bound(above="m_min", order_source="Eq. 15"),
    "alpha": Bound(low=0.0, high=1.0, low_closed=True, source="Eq. 14"),
    "d_min": Bound(low=0.0, source="Alg. 1", note="so that |dp_i| = 0 means 'unconstrained'"),
    "d_th": Bound(above="d_min", order_source="Eq. 16"),
    "radius": Bound(low=0.0, low_closed=True),
    "axis_tol": Bound(low=0.0, low_closed=True),
    "dtheta_th": Bound(low=0.0, low_closed=True),
    "dtheta_max": Bound(above="dtheta_th", order_source="Eq. 17"),
    "T_deact": Bound(low=0.0, source="Eq. 21"),
}


def _checks(flat, np_or_jnp):
    """``(ok, message)`` per bound, in table order; ``ok`` is elementwise."""
    xp = np_or_jnp
    for name, b in BOUNDS.items():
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


def admissible(p: ControllerParams):
    """:data:`BOUNDS` as a traced boolean (for ``step``'s ``ok`` flag), finite included."""
    f = p.flat()
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in f.values()]))
    return finite & jnp.all(jnp.stack([jnp.all(ok) for ok, _ in _checks(f, jnp)]))


def validate(params: ControllerParams) -> ControllerParams:
    """Check shapes, finiteness and :data:`BOUNDS`; raise :class:`InvalidParams`.

    Runs on the host with concrete values (batched parameters are checked elementwise).
    Returns ``params`` unchanged so it can wrap a constructor.
    """
    flat = {}
    for name, v in params.flat().items():
        if isinstance(v, jax.core.Tracer):
            raise InvalidParams("validate() needs concrete values; call it outside jit/vmap")
        flat[name] = np.asarray(v)
    B = flat.pop("B")
    batch = np.shape(flat["eps"])
    for name, v in flat.items():
        if v.shape != batch:
            raise InvalidParams(
                f"{name} has shape {v.shape}; every scalar parameter must share the shape "
                f"{batch} (eps's)"
            )
    if B.shape != batch + (6,):
        raise InvalidParams(f"B has shape {B.shape}; expected {batch + (6,)}")
    for name, v in {"B": B, **flat}.items():
        if not np.all(np.isfinite(v)):
            raise InvalidParams(f"{name} must be finite, got {v}")

    for ok, message in _checks(flat | {"B": B}, np):
        if not np.all(ok):
            raise InvalidParams(message())
    return params
