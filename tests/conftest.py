"""Test configuration: dtype from JAXCOLLAB_TEST_X64 (default float64), strict ranks."""

import os

# XLA's CPU fusion emitters make MJX ~100x slower on jax 0.10 (measured); set before jax.
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", os.environ.get("JAXCOLLAB_TEST_X64", "1") == "1")
jax.config.update("jax_numpy_rank_promotion", "raise")
