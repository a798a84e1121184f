"""Test configuration: CPU only, strict rank promotion, a `key` fixture.

XLA's expensive optimisation passes are off by default in tests (compiling dominates the
suite: ~25% faster on 2 cores); `JAX_DISABLE_MOST_OPTIMIZATIONS=0 pytest` runs the tests
with the optimised programs users get. Set here, before jax is imported, so the
subprocesses that tests start inherit it.
"""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_platforms", "cpu")
jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture
def key():
    """A fresh PRNG key; split it, never reuse it."""
    return jax.random.key(0)
