"""Test configuration: dtype from JAXCOLLAB_TEST_X64 (default float64), strict ranks."""

# isort: off
import jaxcollab  # noqa: F401  (first: it sets the CPU XLA flag before jax is imported)
# isort: on

import os

import jax  # noqa: E402

jax.config.update("jax_enable_x64", os.environ.get("JAXCOLLAB_TEST_X64", "1") == "1")
jax.config.update("jax_numpy_rank_promotion", "raise")
