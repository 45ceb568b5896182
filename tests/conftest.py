"""Test configuration: dtype from JAXCOLLAB_TEST_X64 (default float64), strict ranks,
one compilation cache for the run, the ``once`` marker; the fixtures every test file
shares."""

import os
from pathlib import Path

# Many tests build the same programs (a new ``make_rollout`` closure, another xdist
# worker, a notebook's kernel, a CLI subprocess): JAX's persistent compilation cache
# compiles each once. Set before jax is imported, so subprocesses inherit it; the
# cache key holds the program, the XLA flags and the versions (docs/testing.md).
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".jax_cache")
)

# isort: off
import jaxcollab  # noqa: F401, E402  (first: it sets the CPU XLA flag before jax is imported)
# isort: on

import jax  # noqa: E402
import pytest  # noqa: E402

X64 = os.environ.get("JAXCOLLAB_TEST_X64", "1") == "1"
jax.config.update("jax_enable_x64", X64)
jax.config.update("jax_numpy_rank_promotion", "raise")


#: Appended to ``XLA_FLAGS`` for the README's parallel float64 pass (``-m "not
#: realtime"``): most tests compile a closed loop to run it for a few hundred samples,
#: and LLVM's optimization off compiles them faster (docs/testing.md has the figures).
#: The float32 pass, the notebooks' kernels, the realtime passes and a run without
#: ``-m`` keep the optimized machine code users run.
FAST_COMPILE = "--xla_backend_optimization_level=0"


def pytest_configure(config):
    """Before any test, so before JAX's CPU backend starts (it reads ``XLA_FLAGS``
    then); xdist's workers and every subprocess inherit the environment."""
    flags = os.environ.get("XLA_FLAGS", "")
    markexpr = config.option.markexpr or ""
    if X64 and "not realtime" in markexpr and "optimization_level" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {FAST_COMPILE}".strip()


def pytest_collection_modifyitems(config, items):
    """``@pytest.mark.once``: the float64 pass runs it, the float32 pass skips it."""
    if X64:
        return
    skip = pytest.mark.skip(
        reason="marked once: dtype-independent plumbing, or it compares float32 with "
        "float64 itself; the float64 pass runs it"
    )
    for item in items:
        if item.get_closest_marker("once"):
            item.add_marker(skip)


@pytest.fixture(scope="session")
def lwr():
    """The bundled robot (``models/mobile_lwr4.xml``): its one constraint object is the
    base's body box."""
    return jaxcollab.load_robot("mobile_lwr4")
