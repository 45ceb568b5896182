"""Shared test helpers: tolerances by dtype, compile counting, small inline models."""

import contextlib
import logging

import jax
import jax.numpy as jnp

from jaxcollab import models

MODELS = models.root()
X64 = jax.config.jax_enable_x64
DTYPE = jnp.float64 if X64 else jnp.float32


def tol(x=None, *, f64=1e-10, f32=2e-5):
    """Tolerances: float64 vs a float64 reference is round-off only; float32 ~1e-7 x
    conditioning of the computation."""
    dtype = DTYPE if x is None else jnp.asarray(x).dtype
    t = f64 if dtype == jnp.float64 else f32
    return dict(rtol=t, atol=t)


@contextlib.contextmanager
def count_compilations():
    """Count XLA compilations inside the block (adapted from optax's test utils)."""
    counter = {"n": 0}

    class Handler(logging.Handler):
        def emit(self, record):
            if "Finished XLA compilation" in record.getMessage():
                counter["n"] += 1

    logger = logging.getLogger("jax._src.dispatch")
    handler = Handler()
    logger.addHandler(handler)
    old = logger.level
    logger.setLevel(logging.DEBUG)
    with jax.log_compiles(True):
        try:
            yield counter
        finally:
            logger.removeHandler(handler)
            logger.setLevel(old)


L1, L2 = 0.5, 0.4

# A planar 2R arm on no base: closed-form kinematics and manipulability.
PLANAR_2R = f"""
<mujoco>
  <compiler angle="radian"/>
  <worldbody>
    <body name="link1">
      <joint name="q1" axis="0 0 1" range="-3 3"/>
      <geom type="capsule" fromto="0 0 0 {L1} 0 0" size="0.02"/>
      <body name="link2" pos="{L1} 0 0">
        <joint name="q2" axis="0 0 1" range="-3 3"/>
        <geom type="capsule" fromto="0 0 0 {L2} 0 0" size="0.02"/>
        <site name="tcp" pos="{L2} 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <velocity joint="q1" kv="10" ctrlrange="-2 2"/>
    <velocity joint="q2" kv="10" ctrlrange="-3 3"/>
  </actuator>
</mujoco>
"""


def sphere_distances(robot, radius, q, q_base):
    """The TCP sphere's signed distance to each object at one sample, from its poses
    (what the distance constraint measures, for configs without it)."""
    from jaxcollab import geometry, kinematics

    p_world_base, R_world_base = kinematics.base_pose(robot, q_base)
    objects = geometry.to_base(robot.objects, R_world_base, p_world_base)
    return geometry.contacts(objects, kinematics.tcp_pose(robot, q)[0], radius).distance


# The command line's study (tests/test_multiprocess.py): a small program, quick to
# compile, that tunes two thresholds under a constraint each.
CLI_STUDY = """
[problem]
experiment = "manipulability"  # the plumbing, quick to compile
scenarios = 4  # split over 2 processes x 2 devices (tests/test_multiprocess.py)
duration = 0.3
dtype = "{dtype}"
[problem.controller]
constraints = ["manipulability", "distance"]  # d_th is tuned, distance_min constrained
[problem.params]
m_th = 0.09
d_th = 0.2
[loss]
tracking_transport = 20.0
base_jerk_transport = 0.5
[constraints]
base_travel_local = {{ max = 0.001 }}
distance_min = {{ min = 0.001 }}
[sweep]
chunk = 1  # per device: one call shape on 1 or 4 devices; on 4, two calls, the last padded
[sweep.grid]
m_th = {{ start = 0.05, stop = 0.1, num = 3 }}
d_th = [0.15, 0.3]
[tune]
params = ["m_th", "d_th"]
steps = 2
held_out = 2
operator = false
[tune.starts]
m_th = [0.09]
d_th = [0.2]
"""
