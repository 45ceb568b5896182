"""Static structure of the controller: changing any field recompiles."""

import dataclasses
import enum

from jaxcollab import options, presets
from jaxcollab.constraints import BUILTINS, NAMES, Constraint, resolve
from jaxcollab.errors import InvalidConfig
from jaxcollab.options import AxisDistance, DeactivationStart, Merge, SingularValues

CONSTRAINTS = NAMES  # the built-in constraints' names, in the paper's order


def _rule(default):
    """A field that changes what parameter values mean: recorded with saved parameters
    and compared when they are loaded (:data:`jaxcollab.params.RULES`)."""
    return dataclasses.field(default=default, metadata={"rule": True})


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """Structure of the controller (hashable; pass it as a static argument).

    Attributes:
        constraints: the set C of Eq. (22), in order: :class:`~jaxcollab.constraints.Constraint`
            instances, or the names of built-ins (``CONSTRAINTS``), which stand for
            their default instances (``jaxcollab.constraints.resolve``). Only these
            are measured; ``names`` gives their names.
        merge: ``"product"`` (the paper's Eq. 22) or ``"min"``.
        axis_distance: Algorithm 1 per-axis distance, ``"paper"`` (|dp_i|) or
            ``"ray"`` (|dp|^2 / |dp_i|, continuous; for gradient tuning).
        ts: controller sample time Ts [s].
        deactivation: run the virtual arm and Eq. (21); off gives a = a_r.
        deactivation_start: where a ramp of Eq. (21) starts: ``"real"`` (a_r, docs/method.md §7)
            or ``"last"`` (the previous output; keeps ``a`` continuous when a ramp
            ends inside the band and re-triggers, an extension).
        deactivation_confirm: by how much [s of samples] Eq. (21)'s comparison must
            win (samples where the virtual arm leads less those where it lags) before
            it starts a ramp, or lose before it cancels one: an extension that keeps
            round-off and the hand's jitter from starting and cancelling ramps
            (docs/method.md §7). 0: the paper's rule, which acts on the first sample.
        compensate_base_rotation: subtract w_z ẑ × r from the base's linear command
            so the base pivots about the TCP (extension, docs/method.md §3).
        limit_velocities: scale joint and base commands uniformly to their limits.
        singular_values: each sample's linear algebra (``jaxcollab.dls.METHODS``):
            ``"jacobi"`` (plain jnp: one-sided Jacobi SVD of J, unrolled Cholesky;
            fuses on GPU), ``"gram"`` or ``"svd"`` (LAPACK/cuSOLVER calls), ``"auto"``
            (``"svd"`` on the CPU, ``"jacobi"`` elsewhere; docs/gpu.md).
        joint_limits: scale joint commands so no joint passes its position limit
            (``jaxcollab.safety.scale_to_joint_limits``, docs/safety.md).
        joint_limit_decel: the braking deceleration of that bound [rad/s^2], > 0.
        object_limits: scale the arm's command so the TCP sphere never closes on an
            object past ``d_min`` (``jaxcollab.safety.scale_to_objects``); on for the
            robot (``jaxcollab run``), off by default (the paper's controller).
        object_decel: the braking deceleration of that bound [m/s^2], > 0.
    """

    constraints: tuple[Constraint, ...] = _rule(BUILTINS)
    merge: Merge = _rule(Merge.PRODUCT)
    axis_distance: AxisDistance = _rule(AxisDistance.PAPER)
    ts: float = 1e-3
    deactivation: bool = _rule(True)
    deactivation_start: DeactivationStart = _rule(DeactivationStart.REAL)
    deactivation_confirm: float = _rule(0.05)
    compensate_base_rotation: bool = False
    limit_velocities: bool = True
    singular_values: SingularValues = SingularValues.AUTO
    joint_limits: bool = True
    joint_limit_decel: float = 5.0
    object_limits: bool = _rule(False)
    object_decel: float = 2.0

    def __post_init__(self):
        object.__setattr__(self, "constraints", resolve(self.constraints))
        for f in dataclasses.fields(self):  # the options, as their enums (checked once)
            if isinstance(f.type, type) and issubclass(f.type, enum.StrEnum):
                value = options.parse(f.type, getattr(self, f.name), f.name)
                object.__setattr__(self, f.name, value)
        if not self.deactivation_confirm >= 0:
            raise InvalidConfig(
                f"deactivation_confirm must be >= 0 [s], got {self.deactivation_confirm}"
            )
        if not self.object_decel > 0:
            raise InvalidConfig(f"object_decel must be > 0 [m/s^2], got {self.object_decel}")
        if not self.joint_limit_decel > 0:
            raise InvalidConfig(
                f"joint_limit_decel must be > 0 [rad/s^2], got {self.joint_limit_decel}"
            )
        if not self.ts > 0:
            raise InvalidConfig(f"ts must be > 0 [s], got {self.ts}")

    @property
    def names(self) -> tuple[str, ...]:
        """The constraints' names, in order (``diag.a_each``'s rows, ``diag.measures``)."""
        return tuple(c.name for c in self.constraints)

    def rules(self) -> dict:
        """The :data:`RULES` of this configuration, as JSON-ready values (constraints
        by name)."""

        def plain(v):
            if isinstance(v, tuple):
                return [getattr(c, "name", c) for c in v]
            return v.value if isinstance(v, enum.Enum) else v

        return {k: plain(getattr(self, k)) for k in RULES}

    def rules_differ(self, recorded: dict) -> list[str]:
        """``"rule: recorded -> this"`` for each rule of a saved file that differs from
        this configuration's; a rule the file does not record counts as its default.

        Raises:
            InvalidConfig: ``rules.KEY: ...`` for an unknown rule or a value a
                configuration would refuse.
        """
        for k, v in recorded.items():
            if k not in RULES:
                raise InvalidConfig(f"rules.{k}: unknown rule; allowed: {', '.join(RULES)}")
            if k == "constraints":  # by name: a constraint of the user's is no built-in
                if not (isinstance(v, list) and all(isinstance(c, str) for c in v)):
                    raise InvalidConfig(f"rules.{k}: must be a list of names, got {v!r}")
                continue
            try:
                ControllerConfig(**{k: tuple(v) if isinstance(v, list) else v})
            except (InvalidConfig, TypeError) as e:
                raise InvalidConfig(f"rules.{k}: {e}") from None
        now, default = self.rules(), ControllerConfig().rules()
        recorded = default | recorded
        return [f"{k}: {recorded[k]!r} -> {now[k]!r}" for k in RULES if recorded[k] != now[k]]

    @classmethod
    def paper(cls, experiment="operator", **fields):
        """The constraint set and deactivation rule of one of the paper's experiments
        (``jaxcollab.presets``, docs/method.md §10); ``fields`` override them."""
        preset = presets.get(experiment)  # UnknownExperiment if not one of presets.NAMES
        fields.setdefault("deactivation_start", preset.deactivation_start)
        fields.setdefault("constraints", preset.constraints)
        return cls(**fields)


#: The fields that change what parameter values mean (marked ``rule`` in their
#: metadata): recorded with saved parameters and compared when they are loaded.
RULES = tuple(f.name for f in dataclasses.fields(ControllerConfig) if f.metadata.get("rule"))
