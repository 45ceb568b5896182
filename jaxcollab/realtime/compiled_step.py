"""One controller tick compiled ahead of time for the CPU, called with little overhead.

``step`` is compiled once for fixed shapes, with the robot and the parameters closed
over as constants, so few buffers cross the Python/XLA boundary per call: a packed
input vector in, a packed output vector out, and the state in a few vectors of at most
:data:`BUFFER_BYTES` that stay on the device (donated, so updated in place). The tick
is :func:`jaxcollab.hardware.step`: the controller inside the safety layer, unless
``safety=None``.
See ``docs/realtime.md`` for where the time goes and why :func:`configure_cpu` matters.
"""

import os

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import controller, hardware, kinematics, linalg
from jaxcollab import safety as _safety
from jaxcollab.config import ControllerConfig
from jaxcollab.errors import InvalidConfig, InvalidInputs, available_dtype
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
    q_base (nb), then the loop's three: fault (its watchdog code, ``hardware.WATCHDOG``),
    dt (robot time since the measurement before [s], 0 if the same one), resume (1 at
    the tick a resume message arrived)."""
    return robot.nj + 18 + robot.base.n + 3


def pack_inputs(
    robot,
    q,
    h_ext=None,
    xdot_ref_tool=None,
    xdot_ref_base=None,
    q_base=None,
    fault=0,
    out=None,
    *,
    dt=0.0,
    resume=0,
):
    """The packed input vector (float64; zeros where not given), into ``out`` if given."""
    out = np.zeros(input_size(robot)) if out is None else out
    nj, nb = robot.nj, robot.base.n
    out[:nj] = q
    for i, x in enumerate((h_ext, xdot_ref_tool, xdot_ref_base)):
        out[nj + 6 * i : nj + 6 * i + 6] = 0 if x is None else x
    out[nj + 18 : nj + 18 + nb] = 0 if q_base is None else q_base
    out[-3:] = fault, dt, resume
    return out


def _unpack_inputs(robot, x):
    ends = np.cumsum([robot.nj, 6, 6, 6, robot.base.n])
    return ControllerInputs(*(x[a:b] for a, b in zip([0, *ends[:-1]], ends)))


def output_size(robot: Robot) -> int:
    """Length of the packed output: qdot (nj), xdot_base (3), a (6), then ok, held,
    faults (bits of ``sensing.CHECKS``), tare (``sensing.TARE``), latched, resume
    (``hardware.RESUME``)."""
    return robot.nj + 15


# XLA's CPU runtime runs a program on the calling thread only while every buffer is at
# most this large; one larger buffer hands work to its thread pool, a wake-up per call.
BUFFER_BYTES = 512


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
    """``(treedef, chunks)``: the state's leaves as chunks of at most BUFFER_BYTES, floats
    (in ``dtype``) then ints; per chunk ``(dtype, [(leaf index, size, shape)])``."""
    leaves, treedef = jax.tree.flatten(template)
    is_int = [np.issubdtype(np.asarray(x).dtype, np.integer) for x in leaves]
    chunks = []
    for want, dt in ((False, dtype), (True, np.int32)):
        idx = [i for i, k in enumerate(is_int) if k == want]
        sizes = [int(np.size(leaves[i])) for i in idx]
        for g in _groups(sizes, BUFFER_BYTES // np.dtype(dt).itemsize):
            chunks.append((dt, [(idx[j], sizes[j], np.shape(leaves[idx[j]])) for j in g]))
    return treedef, chunks


def _pack_state(s, layout):
    leaves = jax.tree.leaves(s)
    return tuple(
        jnp.concatenate([jnp.ravel(leaves[i]).astype(dt) for i, _, _ in chunk])
        for dt, chunk in layout[1]
    )


def _unpack_state(chunks, layout):
    treedef, spec = layout
    leaves = [None] * treedef.num_leaves
    for c, (_, chunk) in zip(chunks, spec):
        start = 0
        for i, size, shape in chunk:
            leaves[i] = c[start : start + size].reshape(shape)
            start += size
    return treedef.unflatten(leaves)


class CompiledStep:
    """:func:`jaxcollab.hardware.step` (the controller and the safety layer) for one
    robot, parameters and config, compiled for the CPU.

    ``y = step(x)`` takes the packed inputs (:func:`pack_inputs`) and returns the packed
    outputs (:func:`output_size`) as one NumPy vector; the controller and safety states
    advance inside. With the safety layer, a fault (the input's watchdog code, an
    implausible measurement, ``ok = 0``) brings the commands to zero at the layer's
    deceleration and latches the stop (docs/safety.md). Inputs of another shape raise
    ``ValueError`` (never a recompilation); another dtype is cast.

    Args:
        robot, params, config: as for :func:`jaxcollab.step`; baked in as constants.
        state: the first state (:func:`jaxcollab.init`); :meth:`reset` sets another.
        dtype: working precision; float64 (the default) needs ``jax_enable_x64``.
        safety: :class:`jaxcollab.safety.SafetyParams`; ``"default"`` for its defaults
            (docs/safety.md, with the robot's base corners); ``None``: no hardware layer
            (the commands are ``jc.step``'s, for comparisons and timing only).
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
        self.dtype = available_dtype(dtype, InvalidConfig)
        if isinstance(safety, str) and safety == "default":
            safety = _safety.SafetyParams.create(self.dtype, robot)
        if safety is not None:
            _safety.validate(safety, robot, config.joint_limit_decel)
        self.robot, self.params, self.config, self.safety = robot, params, config, safety
        self.k = len(config.constraints)
        self.shape = (input_size(robot),)
        self.device = jax.devices("cpu")[0]
        nj, dtype, sp = robot.nj, self.dtype, safety
        q_home = np.asarray(robot.q_home, dtype)
        layout = self._layout = _layout((state, hardware.initial_state(q_home, nj, dtype)), dtype)

        def tick(x, *chunks):
            s, f = _unpack_state(chunks, layout)
            inputs = _unpack_inputs(robot, x)
            if sp is None:
                s, out = controller.step(robot, params, s, inputs, config)
                z = jnp.zeros(4, dtype)
                flags = jnp.stack([out.ok, jnp.zeros((), bool)]).astype(dtype)
                y = jnp.concatenate([out.qdot, out.xdot_base, out.a, flags, z])
                return y, *_pack_state((s, f), layout)
            hw = hardware.HardwareInputs(inputs, x[-3], x[-2], x[-1])
            s, f, o = hardware.step(robot, params, sp, config, s, f, hw)
            flags = jnp.stack([o.ok, o.held, o.faults, o.tare, o.latched, o.resume]).astype(dtype)
            y = jnp.concatenate([o.qdot, o.xdot_base, o.a, flags])
            return y, *_pack_state((s, f), layout)

        def initial(q0):
            R_ref = kinematics.tcp_pose(robot, q0)[1]
            return controller.initial_state(R_ref, config, dtype)

        def start(q0):
            return _pack_state((initial(q0), hardware.initial_state(q0, nj, dtype)), layout)

        def restart(q0, *chunks):
            _, f = _unpack_state(chunks, layout)
            return _pack_state((initial(q0), hardware.restarted(f, q0)), layout)

        self.reset(state)
        x = jax.ShapeDtypeStruct(self.shape, dtype)
        q = jax.ShapeDtypeStruct((nj,), dtype)
        donate = tuple(range(1, 1 + len(layout[1])))
        full = linalg.full_precision  # full float32 matmuls (docs/gpu.md)
        self._exe = jax.jit(full(tick), donate_argnums=donate).lower(x, *self._state).compile()
        self._start = jax.jit(full(start)).lower(q).compile()
        self._restart = (
            jax.jit(full(restart), donate_argnums=donate).lower(q, *self._state).compile()
        )
        self._scratch = self._fresh(q_home)
        self(pack_inputs(robot, robot.q_home))  # warm up
        self.reset(state)

    def reset(self, state: ControllerState, safety_state=None):
        """Make ``state`` (and ``safety_state``, default: as at start at the robot's home
        joints) the current one (host -> device once, not per call)."""
        if safety_state is None:
            safety_state = hardware.initial_state(self.robot.q_home, self.robot.nj, self.dtype)
        self._state = jax.device_put(_pack_state((state, safety_state), self._layout), self.device)

    def _q0(self, q0):
        q0 = np.asarray(q0, self.dtype)
        if q0.shape != (self.robot.nj,) or not np.isfinite(q0).all():
            raise InvalidInputs(f"q0 must be {self.robot.nj} finite joint positions, got {q0}")
        return q0

    def start(self, q0):
        """A fresh start at arm joints ``q0``: the state of :func:`jaxcollab.init` there
        (θ* = the TCP orientation) and the safety layer as at start (a tare due,
        commands zero); from a compiled function (~µs)."""
        self._state = self._fresh(self._q0(q0))

    def _fresh(self, q0):
        # Copies: XLA may hand back the same buffer for a constant output of two calls,
        # and the tick donates (overwrites) its state, so the scratch state would be
        # the current one (the warm-up calls then advanced it).
        return tuple(c.copy() for c in self._start(q0))

    def restart(self, q0):
        """The robot restarted at arm joints ``q0``: the controller starts afresh there;
        the safety layer keeps its command (it ramps down from it, never a step), re-tares
        (accepting no applied force) and latches a protective stop if it was running
        (:func:`jaxcollab.hardware.restarted`)."""
        self._state = self._restart(self._q0(q0), *self._state)

    @property
    def state(self) -> ControllerState:
        """The current controller state (a copy, for inspection)."""
        return _unpack_state([np.asarray(a) for a in self._state], self._layout)[0]

    @property
    def safety_state(self) -> hardware.SafetyState:
        """The current safety-layer state (a copy, for inspection)."""
        return _unpack_state([np.asarray(a) for a in self._state], self._layout)[1]

    def _cast(self, x):
        if not (isinstance(x, np.ndarray) and x.dtype == self.dtype):
            with np.errstate(over="ignore"):  # beyond float32: an infinity, a fault
                x = np.asarray(x, self.dtype)
        if x.shape != self.shape:
            raise InvalidInputs(
                f"packed inputs have shape {x.shape}; expected {self.shape} "
                f"(q {self.robot.nj}, h_ext 6, xdot_ref_tool 6, xdot_ref_base 6, "
                f"q_base {self.robot.base.n}, fault 1, dt 1, resume 1)"
            )
        return x

    def __call__(self, x) -> np.ndarray:
        """One tick: packed inputs (:func:`input_size`) in, packed outputs out."""
        y, *self._state = self._exe(self._cast(x), *self._state)
        return np.asarray(y)

    def warm(self, x):
        """Run the tick on ``x`` against a scratch state, outputs thrown away: the
        current state is untouched; the program's code and data stay in the caches
        (the loop calls it while it would otherwise spin before a deadline)."""
        self._scratch = self._exe(self._cast(x), *self._scratch)[1:]

    def split(self, y):
        """``(qdot, xdot_base, a, ok)`` of a packed output."""
        nj = self.robot.nj
        return y[:nj], y[nj : nj + 3], y[nj + 3 : nj + 9], bool(y[nj + 9])

    def held(self, y) -> bool:
        """Whether the safety layer held the commands toward zero at this tick."""
        return bool(y[self.robot.nj + 10])

    def status(self, y):
        """``(faults, tare, latched, resume)`` of a packed output: the checks' bits
        (``sensing.CHECKS``), the tare's condition (``sensing.TARE``), whether a stop is
        latched, what a resume did (``hardware.RESUME``)."""
        f, t, latched, r = (int(v) for v in y[self.robot.nj + 11 : self.robot.nj + 15])
        return f, t, bool(latched), r
