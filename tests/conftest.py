"""Test configuration: dtype from JAXCOLLAB_TEST_X64 (default float64), strict ranks."""

import os

import jax

jax.config.update("jax_enable_x64", os.environ.get("JAXCOLLAB_TEST_X64", "1") == "1")
jax.config.update("jax_numpy_rank_promotion", "raise")
