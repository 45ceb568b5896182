"""Static structure of the controller: changing any field recompiles."""

import dataclasses

from jaxcollab import presets
from jaxcollab.constraints import REGISTRY
from jaxcollab.errors import InvalidConfig

CONSTRAINTS = tuple(REGISTRY)  # every constraint the controller knows, in the paper's order


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """Structure of the controller (hashable; pass it as a static argument).

    Attributes:
        constraints: the set C of Eq. (22), any subset of ``CONSTRAINTS``, in order.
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
            ``"jacobi"`` (plain jnp: fixed Jacobi sweeps on J J^T, unrolled Cholesky;
            fuses on GPU), ``"gram"`` or ``"svd"`` (LAPACK/cuSOLVER calls), ``"auto"``
            (``"gram"`` on the CPU, ``"jacobi"`` elsewhere; docs/gpu.md).
        joint_limits: scale joint commands so no joint passes its position limit
            (``jaxcollab.safety.scale_to_joint_limits``, docs/safety.md).
        joint_limit_decel: the braking deceleration of that bound [rad/s^2], > 0.
        object_limits: scale the arm's command so the TCP sphere never closes on an
            object past ``d_min`` (``jaxcollab.safety.scale_to_objects``); on for the
            robot (``jaxcollab run``), off by default (the paper's controller).
        object_decel: the braking deceleration of that bound [m/s^2], > 0.
    """

    constraints: tuple[str, ...] = CONSTRAINTS
    merge: str = "product"
    axis_distance: str = "paper"
    ts: float = 1e-3
    deactivation: bool = True
    deactivation_start: str = "real"
    deactivation_confirm: float = 0.05
    compensate_base_rotation: bool = False
    limit_velocities: bool = True
    singular_values: str = "auto"
    joint_limits: bool = True
    joint_limit_decel: float = 5.0
    object_limits: bool = False
    object_decel: float = 2.0

    def __post_init__(self):
        object.__setattr__(self, "constraints", tuple(self.constraints))
        unknown = [c for c in self.constraints if c not in REGISTRY]
        if unknown or len(set(self.constraints)) != len(self.constraints):
            raise InvalidConfig(
                f"constraints must be distinct names from {tuple(REGISTRY)}, got {self.constraints}"
            )
        if self.merge not in ("product", "min"):
            raise InvalidConfig(f"merge must be 'product' or 'min', got {self.merge!r}")
        if self.axis_distance not in ("paper", "ray"):
            raise InvalidConfig(
                f"axis_distance must be 'paper' or 'ray', got {self.axis_distance!r}"
            )
        if self.deactivation_start not in ("real", "last"):
            raise InvalidConfig(
                f"deactivation_start must be 'real' or 'last', got {self.deactivation_start!r}"
            )
        if not self.deactivation_confirm >= 0:
            raise InvalidConfig(
                f"deactivation_confirm must be >= 0 [s], got {self.deactivation_confirm}"
            )
        if self.singular_values not in ("auto", "jacobi", "gram", "svd"):
            raise InvalidConfig(
                "singular_values must be 'auto', 'jacobi', 'gram' or 'svd', "
                f"got {self.singular_values!r}"
            )
        if not self.object_decel > 0:
            raise InvalidConfig(f"object_decel must be > 0 [m/s^2], got {self.object_decel}")
        if not self.joint_limit_decel > 0:
            raise InvalidConfig(
                f"joint_limit_decel must be > 0 [rad/s^2], got {self.joint_limit_decel}"
            )
        if not self.ts > 0:
            raise InvalidConfig(f"ts must be > 0 [s], got {self.ts}")

    @classmethod
    def paper(cls, experiment="operator", **options):
        """The constraint set and deactivation rule of one of the paper's experiments
        (``jaxcollab.presets``, docs/method.md §10)."""
        preset = presets.get(experiment)  # UnknownExperiment if not one of presets.NAMES
        options.setdefault("deactivation_start", preset.deactivation_start)
        return cls(constraints=preset.constraints, **options)
