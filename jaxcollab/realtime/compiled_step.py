"""One controller tick compiled ahead of time for the CPU, called with little overhead.

``step`` is compiled once for fixed shapes, with the robot and the parameters closed
over as constants, so few buffers cross the Python/XLA boundary per call: a packed
input vector in, a packed output vector out, and the state in a few vectors of at most
:data:`BUFFER_BYTES` that stay on the device (donated, so updated in place). The tick
includes the hardware safety layer (:mod:`jaxcollab.safety`) unless ``safety=None``.
See ``docs/realtime.md`` for where the time goes and why :func:`configure_cpu` matters.
"""

import os

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import controller, kinematics, linalg
from jaxcollab import safety as _safety
from jaxcollab.config import ControllerConfig
from jaxcollab.deactivation import DeactivationState
from jaxcollab.params import ControllerParams
from jaxcollab.robot import Robot
from jaxcollab.types import ControllerInputs, ControllerState

# XLA's CPU flags for a small program called once per tick: no Eigen thread pool (its
# workers, woken for every dot, cost more than the dots).
XLA_CPU_FLAGS = ("--xla_cpu_multi_thread_eigen=false",)


def configure_cpu(core: int | None = None) -> dict:
    """Set up this process for the real-time path; call before JAX's first computation.

    Pins the process to one CPU ``core`` (every thread made afterwards, XLA's included,
    inherits it: a wake-up across cores costs ~100 µs here), runs computations inline
    on the calling thread (``jax_cpu_enable_async_dispatch=False``) and adds
    :data:`XLA_CPU_FLAGS`. Returns what was applied.
    """
    from jax._src import xla_bridge

    if xla_bridge.backends_are_initialized():
        raise RuntimeError("configure_cpu() must run before JAX's first computation")
    flags = os.environ.get("XLA_FLAGS", "").split()
    os.environ["XLA_FLAGS"] = " ".join(flags + [f for f in XLA_CPU_FLAGS if f not in flags])
    jax.config.update("jax_cpu_enable_async_dispatch", False)
    if core is not None:
        os.sched_setaffinity(0, {core})
    return {
        "pinned_core": core,
        "async_dispatch": False,
        "xla_flags": os.environ["XLA_FLAGS"],
    }


def fifo(priority: int = 50) -> bool:
    """Run the calling thread under ``SCHED_FIFO`` at ``priority`` (threads made later
    keep the default policy). Call after compiling. False where not permitted."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
    except (PermissionError, OSError):
        return False
    return True


def input_size(robot: Robot) -> int:
    """Length of the packed input: q (nj), h_ext, xdot_ref_tool, xdot_ref_base (6 each),
    q_base (nb), fault (1: nonzero while the loop's watchdog sees a fault)."""
    return robot.nj + 18 + robot.base.n + 1


def pack_inputs(
    robot, q, h_ext=None, xdot_ref_tool=None, xdot_ref_base=None, q_base=None, fault=0, out=None
):
    """The packed input vector (float64; zeros where not given), into ``out`` if given."""
    out = np.zeros(input_size(robot)) if out is None else out
    nj, nb = robot.nj, robot.base.n
    out[:nj] = q
    for i, x in enumerate((h_ext, xdot_ref_tool, xdot_ref_base)):
        out[nj + 6 * i : nj + 6 * i + 6] = 0 if x is None else x
    out[nj + 18 : nj + 18 + nb] = 0 if q_base is None else q_base
    out[-1] = fault
    return out


def _unpack_inputs(robot, x):
    ends = np.cumsum([robot.nj, 6, 6, 6, robot.base.n])
    return ControllerInputs(*(x[a:b] for a, b in zip([0, *ends[:-1]], ends)))


# XLA's CPU runtime runs a program on the calling thread only while every buffer is at
# most this large; one larger buffer hands work to its thread pool, a wake-up per call.
BUFFER_BYTES = 512


def _fields(s):
    """Float fields, then int fields, of ``(ControllerState, SafetyState)``."""
    c, f = s
    d = c.deactivation
    return [c.R_ref, d.duration, d.a_start, d.a_last, f.h_filt, f.h_bias, f.cmd], [
        c.step,
        d.n_start,
        d.leads,
        d.lags,
        f.n_tare,
        f.clear,
    ]


def _groups(sizes, limit):
    """Consecutive fields grouped greedily into chunks of at most ``limit`` elements."""
    groups, n = [[]], 0
    for i, size in enumerate(sizes):
        if groups[-1] and n + size > limit:
            groups, n = groups + [[]], 0
        groups[-1].append(i)
        n += size
    return groups


def _layout(template, dtype):
    """Per chunk: (dtype, [(field index, size, shape)]), floats then ints."""
    out = []
    floats, ints = _fields(template)
    for base, (fields, dt) in zip((0, len(floats)), ((floats, dtype), (ints, np.int32))):
        sizes = [int(np.size(f)) for f in fields]
        for g in _groups(sizes, BUFFER_BYTES // np.dtype(dt).itemsize):
            out.append((dt, [(base + i, sizes[i], np.shape(fields[i])) for i in g]))
    return out


def _pack_state(s, layout):
    fields = sum(_fields(s), [])
    return tuple(
        jnp.concatenate([jnp.ravel(fields[i]).astype(dt) for i, _, _ in chunk])
        for dt, chunk in layout
    )


def _unpack_state(chunks, layout):
    fields = [None] * 13
    for c, (_, chunk) in zip(chunks, layout):
        start = 0
        for i, size, shape in chunk:
            fields[i] = c[start : start + size].reshape(shape)
            start += size
    R, duration, a_start, a_last, h_filt, h_bias, cmd = fields[:7]
    step, n_start, leads, lags, n_tare, clear = fields[7:]
    deactivation = DeactivationState(n_start, duration, a_start, a_last, leads, lags)
    return (
        ControllerState(step, R, deactivation),
        _safety.SafetyState(h_filt, h_bias, n_tare, clear, cmd),
    )


class CompiledStep:
    """``controller.step`` and the safety layer for one robot, parameters and config,
    compiled for the CPU.

    ``y = step(x)`` takes the packed inputs (:func:`pack_inputs`) and returns
    ``[qdot (nj), xdot_base (3), a (6), ok (1), held (1)]`` as one NumPy vector; the
    controller and safety states advance inside. With the safety layer, the commands are
    :func:`jaxcollab.safety.limit_commands`'s (a nonzero fault input brings them to zero
    at the layer's deceleration; the controller state is then kept as it was) and the
    wrench passes :func:`jaxcollab.safety.condition_wrench` first. Inputs of another
    shape raise ``ValueError`` (never a recompilation); a non-finite input gives
    ``ok = 0`` (zero commands without the layer; with it, a category-2 stop).

    Args:
        robot, params, config: as for :func:`jaxcollab.step`; baked in as constants.
        state: the first state (:func:`jaxcollab.init`); :meth:`reset` sets another.
        dtype: working precision; float64 (the default) needs ``jax_enable_x64``.
        safety: :class:`jaxcollab.safety.SafetyParams`; ``"default"`` for its defaults
            (docs/safety.md); ``None``: no hardware layer (commands as ``jc.step``'s).
    """

    def __init__(
        self,
        robot: Robot,
        params: ControllerParams,
        state: ControllerState,
        config: ControllerConfig = ControllerConfig(),
        dtype=np.float64,
        safety="default",
    ):
        self.dtype = np.dtype(dtype)
        if self.dtype == np.float64 and not jax.config.jax_enable_x64:
            raise ValueError(f"{self.dtype} is not available: enable jax_enable_x64 for float64")
        if isinstance(safety, str) and safety == "default":
            safety = _safety.SafetyParams.create(self.dtype)
        if safety is not None:
            _safety.validate(safety, robot, config.joint_limit_decel)
        self.robot, self.params, self.config, self.safety = robot, params, config, safety
        self.k = len(config.constraints)
        self.shape = (input_size(robot),)
        self.device = jax.devices("cpu")[0]
        nj, dtype, sp, ts = robot.nj, self.dtype, safety, config.ts
        layout = self._layout = _layout((state, _safety.initial_state(nj, dtype)), dtype)

        def tick(x, *chunks):
            s, f = _unpack_state(chunks, layout)
            inputs = _unpack_inputs(robot, x)
            fault = x[-1] != 0
            if sp is not None:
                f, h = _safety.condition_wrench(sp, f, inputs.h_ext, ts)
                inputs = inputs._replace(h_ext=h)
            s_new, out = controller.step(robot, params, s, inputs, config)
            qdot, xdot_base, held = out.qdot, out.xdot_base, jnp.zeros((), bool)
            if sp is not None:
                s_new = jax.tree.map(lambda a, b: jnp.where(fault, b, a), s_new, s)
                f, qdot, xdot_base, held = _safety.limit_commands(
                    robot, sp, f, inputs.q, qdot, xdot_base, out.diag.twist_cmd,
                    fault | ~out.ok, ts, config.joint_limit_decel,
                )  # fmt: skip
            flags = jnp.stack([out.ok, held]).astype(dtype)
            y = jnp.concatenate([qdot, xdot_base, out.a, flags])
            return y, *_pack_state((s_new, f), layout)

        self.reset(state)
        x = jax.ShapeDtypeStruct(self.shape, dtype)
        donate = tuple(range(1, 1 + len(layout)))
        tick = linalg.full_precision(tick)  # full float32 matmuls (docs/gpu.md)
        self._exe = jax.jit(tick, donate_argnums=donate).lower(x, *self._state).compile()
        fresh = lambda q: _pack_state(
            (
                controller.initial_state(kinematics.tcp_pose(robot, q)[1], config, dtype),
                _safety.initial_state(nj, dtype),
            ),
            layout,
        )
        fresh = linalg.full_precision(fresh)
        self._fresh = jax.jit(fresh).lower(jax.ShapeDtypeStruct((nj,), dtype)).compile()
        self._scratch = self._fresh(np.asarray(robot.q_home, dtype))
        self(pack_inputs(robot, robot.q_home))  # warm up
        self.reset(state)

    def reset(self, state: ControllerState, safety_state=None):
        """Make ``state`` (and ``safety_state``, default: as at start) the current one
        (host -> device once, not per call)."""
        f = (
            _safety.initial_state(self.robot.nj, self.dtype)
            if safety_state is None
            else safety_state
        )
        self._state = jax.device_put(_pack_state((state, f), self._layout), self.device)

    def restart(self, q0):
        """The state of :func:`jaxcollab.init` at arm joints ``q0`` (θ* = the TCP
        orientation there; the safety layer as at start: tare, hold, ramp), from a
        compiled function: fast enough inside the loop."""
        q0 = np.asarray(q0, self.dtype)
        if q0.shape != (self.robot.nj,) or not np.isfinite(q0).all():
            raise ValueError(f"q0 must be {self.robot.nj} finite joint positions, got {q0}")
        self._state = self._fresh(q0)

    @property
    def state(self) -> ControllerState:
        """The current controller state (a copy, for inspection)."""
        return _unpack_state([np.asarray(a) for a in self._state], self._layout)[0]

    @property
    def safety_state(self) -> _safety.SafetyState:
        """The current safety-layer state (a copy, for inspection)."""
        return _unpack_state([np.asarray(a) for a in self._state], self._layout)[1]

    def __call__(self, x) -> np.ndarray:
        """One tick: packed inputs (nj + 19 + nb,) in, packed outputs (nj + 11,) out."""
        if not (isinstance(x, np.ndarray) and x.dtype == self.dtype):
            x = np.asarray(x, self.dtype)
        if x.shape != self.shape:
            raise ValueError(
                f"packed inputs have shape {x.shape}; expected {self.shape} "
                f"(q {self.robot.nj}, h_ext 6, xdot_ref_tool 6, xdot_ref_base 6, "
                f"q_base {self.robot.base.n}, fault 1)"
            )
        y, *self._state = self._exe(x, *self._state)
        return np.asarray(y)

    def warm(self, x):
        """Run the tick on ``x`` against a scratch state, outputs thrown away: the
        current state is untouched; the program's code and data stay in the caches
        (the loop calls it while it would otherwise spin before a deadline)."""
        self._scratch = self._exe(x, *self._scratch)[1:]

    def split(self, y):
        """``(qdot, xdot_base, a, ok)`` of a packed output."""
        nj = self.robot.nj
        return y[:nj], y[nj : nj + 3], y[nj + 3 : nj + 9], bool(y[nj + 9])

    def held(self, y) -> bool:
        """Whether the safety layer held the commands toward zero at this tick."""
        return bool(y[self.robot.nj + 10])
