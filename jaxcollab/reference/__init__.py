"""An independent transcription of the paper's equations (Navarro et al., IROS 2017,
Eqs. (1)-(22) and Algorithm 1, with the resolutions of docs/method.md) in plain NumPy
float64, one sample at a time, in loops and ifs that read like the paper, written from
the paper and docs/method.md, not from the JAX code.

It is the tests' oracle (the JAX controller must equal it sample by sample) and the
baseline of the step benchmark (``benchmarks/step_latency.py``). Its modules import only
numpy, mujoco (C MuJoCo's kinematics) and coal (closest points, GJK), never jaxcollab's
JAX code, so that nothing it computes comes from the code under test; ``reference_for``
only reads a jaxcollab robot, parameters and config into plain arguments. coal is in the
test extra (``pip install 'jaxcollab[test]'``) and imported at first use.

- :mod:`.equations`: one function per equation (interpolation, damping, DLS, the log
  map, Eq. (21)'s state machine, velocity scaling);
- :mod:`.distance`: objects in the base frame and their distance to the tool sphere;
- :mod:`.controller`: :class:`ReferenceController`, one controller sample per ``step()``;
- :mod:`.adapter`: :func:`reference_for`, the oracle of a jaxcollab setup.
"""

from jaxcollab.reference.adapter import object_dicts, reference_for
from jaxcollab.reference.controller import ReferenceController
from jaxcollab.reference.distance import coal_shape, object_in_base, sphere_object_distance
from jaxcollab.reference.equations import (
    base_velocity_scale,
    damping_factor,
    deactivation_update,
    dls,
    interpolate,
    rotation_vector,
    velocity_scale,
)

__all__ = [
    "ReferenceController",
    "base_velocity_scale",
    "coal_shape",
    "damping_factor",
    "deactivation_update",
    "dls",
    "interpolate",
    "object_dicts",
    "object_in_base",
    "reference_for",
    "rotation_vector",
    "sphere_object_distance",
    "velocity_scale",
]
