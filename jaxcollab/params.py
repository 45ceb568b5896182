"""Tunable controller parameters: pytrees of array leaves (vmap-able, differentiable).

Anything that changes the program (which constraints, options) lives in
:class:`jaxcollab.ControllerConfig` instead.
"""

import dataclasses
import functools
import json
import warnings
from collections.abc import Mapping
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import bounds, constraints, presets
from jaxcollab.bounds import Bound, group, leaf
from jaxcollab.errors import InvalidConfig, InvalidParams, RulesMismatch, available_dtype, read_file


@group
class DampingParams:
    """Damping control, Eq. (1)."""

    B: jax.Array = leaf(
        (50.0, 50.0, 50.0, 5.0, 5.0, 5.0),
        Bound(low=0.0, source="Eq. 1", label="damping B", note="in every direction"),
        unit="N s/m ×3, N m s/rad ×3",
        doc="diagonal of B; not given in the paper: 10 N -> 0.2 m/s",
    )


@group
class DlsParams:
    """Adaptive damped least squares, Eqs. (8)-(9)."""

    eps: jax.Array = leaf(
        0.1, Bound(low=0.0, source="Eq. 9"), doc="sigma_m below which damping starts", symbol="ε"
    )
    lambda_max: jax.Array = leaf(
        0.1, Bound(low=0.0, source="Eq. 9"), doc="λ̄: damping reached at sigma_m = 0"
    )


@group
class DeactivationParams:
    """Constraint deactivation, Eq. (21)."""

    T_deact: jax.Array = leaf(
        2.0, Bound(low=0.0, source="Eq. 21"), unit="s", doc="duration of the ramp back to 1"
    )


@jax.tree_util.register_pytree_node_class
class ConstraintParams(Mapping):
    """The constraints' ``Params``, by constraint name, in the config's order (a
    read-only mapping and a pytree; the names are static)."""

    def __init__(self, groups):
        self._groups = dict(groups)

    def __getitem__(self, name):
        return self._groups[name]

    def __iter__(self):
        return iter(self._groups)

    def __len__(self):
        return len(self._groups)

    def __repr__(self):
        return f"ConstraintParams({self._groups!r})"

    def tree_flatten(self):
        return tuple(self._groups.values()), tuple(self._groups)

    @classmethod
    def tree_unflatten(cls, names, groups):
        return cls(zip(names, groups))


def _spec(constraint_set=None) -> dict:
    """``{group name: its class}`` in flat order: the core's and those of
    ``constraint_set`` (default: the built-ins); leaf names must be unique."""
    cs = constraints.resolve(constraints.BUILTINS if constraint_set is None else constraint_set)
    spec = {"damping": DampingParams, "dls": DlsParams}
    for c in cs:
        if c.name in spec or c.name == "deactivation":
            raise InvalidConfig(f"constraint name {c.name!r} is taken by a core parameter group")
        spec[c.name] = c.Params
    spec["deactivation"] = DeactivationParams
    seen = {}
    for g, cls in spec.items():
        for name in bounds.fields(cls):
            if name in seen:
                raise InvalidConfig(
                    f"parameter {name!r} of {g!r} is already one of {seen[name]!r}'s: "
                    "leaf names must be unique (ControllerParams.replace names them)"
                )
            seen[name] = g
    return spec


def _table(spec, key) -> dict:
    """``{leaf: its metadata[key]}`` over the groups of ``spec``, in flat order."""
    return {n: meta[key] for cls in spec.values() for n, meta in bounds.fields(cls).items()}


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["damping", "dls", "constraints", "deactivation"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class ControllerParams:
    """Every tunable number of the controller: the core groups, and each constraint's
    ``Params`` under its name (``params.constraints["manipulability"]``, or as an
    attribute: ``params.manipulability.m_th``)."""

    damping: DampingParams
    dls: DlsParams
    constraints: ConstraintParams
    deactivation: DeactivationParams

    def __getattr__(self, name):  # only for names that are not fields
        groups = self.__dict__.get("constraints", {})
        if name in groups:
            return groups[name]
        raise AttributeError(
            f"ControllerParams has no group {name!r}; groups: damping, dls, "
            f"{', '.join(groups)}, deactivation (a constraint's group is there only if "
            "the parameters were made for it: ControllerParams.paper(constraints=...))"
        )

    def groups(self) -> dict:
        """``{group name: group}`` in flat order (core, constraints, deactivation)."""
        return {"damping": self.damping, "dls": self.dls, **self.constraints} | {
            "deactivation": self.deactivation
        }

    def spec(self) -> dict:
        """``{group name: group class}``: what :meth:`bounds` and :func:`validate` read."""
        return {g: type(v) for g, v in self.groups().items()}

    def bounds(self) -> dict:
        """``{leaf: Bound}`` of these parameters (the core's and their constraints')."""
        return _table(self.spec(), "bound")

    @classmethod
    def paper(cls, experiment="operator", *, dtype=None, constraints=None, **overrides):
        """Parameters of one of the paper's experiments (docs/method.md §10), validated.

        Args:
            experiment: one of ``singularity``, ``manipulability``, ``distance``,
                ``angular`` (Sec. IV-A) or ``operator`` (Sec. IV-C).
            dtype: float dtype of the leaves (default: JAX's default float); float64
                needs JAX's float64 (refused otherwise).
            constraints: the constraints whose thresholds to hold (instances or
                built-in names, e.g. ``config.constraints``); default: the four
                built-ins. Each leaf takes its default (its constraint's module), then
                the experiment's value if it has one.
            **overrides: any leaf by name, e.g. ``m_th=0.05``.
        """
        spec = _spec(constraints)
        values = _table(spec, "default")
        preset = presets.get(experiment).params  # UnknownExperiment if not one
        values.update({k: v for k, v in preset.items() if k in values})
        unknown = set(overrides) - set(values)
        if unknown:
            raise InvalidParams(
                f"unknown parameter(s) {sorted(unknown)}; expected some of {sorted(values)}"
            )
        values.update(overrides)
        # Strong (not weak) dtypes: a later value of another precision must not recompile.
        dtype = available_dtype(dtype, InvalidParams)
        groups = {
            g: c(**{n: jnp.asarray(values[n], dtype) for n in bounds.fields(c)})
            for g, c in spec.items()
        }
        return validate(cls._of(groups))

    @classmethod
    def _of(cls, groups: dict):
        core = ("damping", "dls", "deactivation")
        rest = ConstraintParams((g, v) for g, v in groups.items() if g not in core)
        return cls(groups["damping"], groups["dls"], rest, groups["deactivation"])

    def replace(self, **leaves):
        """Return a copy with leaves replaced by name, e.g. ``p.replace(m_th=0.05)``.

        New values take the dtype of the leaves they replace (so no recompilation).
        Not validated (it runs under ``jit``/``vmap``); call :func:`validate` on the host.
        """
        groups = self.groups()
        group_of = {n: g for g, v in groups.items() for n in bounds.fields(v)}
        unknown = set(leaves) - set(group_of)
        if unknown:
            raise InvalidParams(
                f"unknown parameter(s) {sorted(unknown)}; expected some of {sorted(group_of)}"
            )
        new = {}
        for name, v in leaves.items():
            g = group_of[name]
            old = getattr(groups[g], name)
            new.setdefault(g, {})[name] = jnp.asarray(v, getattr(old, "dtype", None))
        for g, kw in new.items():
            groups[g] = dataclasses.replace(groups[g], **kw)
        return self._of(groups)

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
        the preset ``experiment``; checked by :func:`read` and validated like :meth:`paper`,
        for the built-in constraints and any other of ``config.constraints``.

        Where the file records rules and ``config`` is given, the rules are checked and
        any that differs is named in a :class:`~jaxcollab.errors.RulesMismatch` warning:
        values tuned under one rule may not carry over to another.
        """
        cs = constraints.with_builtins(config.constraints if config else ())
        values, rules = read(path, cs)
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
            return cls.paper(experiment, dtype=dtype, constraints=cs, **values)
        except InvalidParams as e:
            raise InvalidParams(f"{path}: {e}") from None

    def flat(self):
        """The leaves as a ``{name: array}`` dict (names as in :meth:`replace`)."""
        return {n: getattr(v, n) for v in self.groups().values() for n in bounds.fields(v)}


def read(path, constraint_set=None) -> tuple[dict, dict | None]:
    """The ``{name: value}`` and the rules of a parameter file, checked on the host.

    The file holds ``{"params": {name: value}, "rules": {rule: value}}`` (what
    :meth:`ControllerParams.save` writes) or a plain ``{name: value}``. Each value must
    be a number (``B``: a list of 6) and name a leaf of the core or of ``constraint_set``
    (default: the built-ins). Anything else raises :class:`InvalidParams` as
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
    defaults = _table(_spec(constraint_set), "default")
    allowed = ", ".join(defaults)
    if not values:
        raise InvalidParams(f"{path}: {prefix or 'the file'} sets no parameter; allowed: {allowed}")
    checked = {}
    for name, v in values.items():
        where = f"{path}: {prefix}{name}"
        if name not in defaults:
            raise InvalidParams(f"{where}: unknown parameter; allowed: {allowed}")
        n = len(defaults[name]) if np.ndim(defaults[name]) else None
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


#: The one table of parameter bounds, of the core and the built-in constraints
#: (``ControllerParams.bounds()`` gives any parameters' own): host validation (with its
#: messages), the traced admissibility of ``step`` and the tuner's reparametrization
#: are all derived from the leaves' :class:`~jaxcollab.bounds.Bound`.
BOUNDS = _table(_spec(), "bound")


def admissible(p: ControllerParams):
    """``p.bounds()`` as a traced boolean (for ``step``'s ``ok`` flag), finite included."""
    f = p.flat()
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in f.values()]))
    return finite & jnp.all(jnp.stack([jnp.all(ok) for ok, _ in bounds.checks(p.bounds(), f, jnp)]))


def validate(params: ControllerParams) -> ControllerParams:
    """Check shapes, finiteness and ``params.bounds()``; raise :class:`InvalidParams`.

    Runs on the host with concrete values (batched parameters are checked elementwise:
    every leaf is its default's shape behind one shared batch shape, eps's).
    Returns ``params`` unchanged so it can wrap a constructor.
    """
    flat = {}
    for name, v in params.flat().items():
        if isinstance(v, jax.core.Tracer):
            raise InvalidParams("validate() needs concrete values; call it outside jit/vmap")
        flat[name] = np.asarray(v)
    shape = {n: np.shape(d) for n, d in _table(params.spec(), "default").items()}
    batch = np.shape(flat["eps"])
    for name, v in flat.items():
        if not shape[name] and v.shape != batch:
            raise InvalidParams(
                f"{name} has shape {v.shape}; every scalar parameter must share the shape "
                f"{batch} (eps's)"
            )
    for name, v in flat.items():
        if shape[name] and v.shape != batch + shape[name]:
            raise InvalidParams(f"{name} has shape {v.shape}; expected {batch + shape[name]}")
    for name, v in flat.items():
        if not np.all(np.isfinite(v)):
            raise InvalidParams(f"{name} must be finite, got {v}")

    for ok, message in bounds.checks(params.bounds(), flat, np):
        if not np.all(ok):
            raise InvalidParams(message())
    return params
