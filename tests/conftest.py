"""Test configuration: dtype from JAXCOLLAB_TEST_X64 (default float64), strict ranks;
the fixtures every test file shares."""

# isort: off
import jaxcollab  # noqa: F401  (first: it sets the CPU XLA flag before jax is imported)
# isort: on

import os

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", os.environ.get("JAXCOLLAB_TEST_X64", "1") == "1")
jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture(scope="session")
def lwr():
    """The bundled robot (``models/mobile_lwr4.xml``): its one constraint object is the
    base's body box."""
    return jaxcollab.load_robot("mobile_lwr4")
