"""The `loop` suite: registered with its settings; its true-state check on known programs."""

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks._registry import get
from benchmarks.suites import loop as suite


def test_registered_with_quick_and_full_settings():
    s = get("loop")
    assert s.settings["pixels"].quick is False and s.settings["pixels"].full is True
    assert {"demos", "horizon", "rounds", "agreement_steps", "ppo"} <= set(s.settings)


def test_true_state_check_counts_balanced_and_falling_episodes():
    from jaxabs import perceptor as pc

    env = pc.envs.CartPoleTwin(pc.envs.CartPoleParams(max_steps=50), observation="state",
                               force="continuous")
    lqr = suite._true_state_returns(env, pc.programs.lqr_force_jax(), jax.random.key(0), 4)
    np.testing.assert_array_equal(lqr, [50.0] * 4)  # the LQR balances every episode
    push = suite._true_state_returns(env, lambda s: jnp.full(s.shape[:1], 10.0),
                                     jax.random.key(0), 4)
    assert np.all(push < 50.0) and np.all(push >= 1.0)  # a constant push falls
