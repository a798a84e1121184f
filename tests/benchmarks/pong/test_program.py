"""Induced programs as JAX policies: same thetas as `pm.execute`, greedy actions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks import pong
from jaxabs import pimachine as pm

if not hasattr(pm, "parse"):
    pytest.skip("the pi-machine core is not in this tree", allow_module_level=True)


def _trace(key, t=50):
    pos = np.asarray(jax.random.uniform(key, (t, len(pong.SYMBOL_NAMES)), minval=-4.0,
                                     maxval=32.0))
    variables = {n: pos[:, i : i + 1] for i, n in enumerate(pong.SYMBOL_NAMES)}
    return pos, pm.Trace(variables, ["move"] * t, np.zeros((t, 1), np.float32))


@pytest.mark.parametrize("text", [
    "(move (* (- ball-y agent) 0.25))",
    "(move (- (* 0.3 ball-y) (* 0.32 agent)))",
    "(move (+ (* 0.1 opponent) (- ball-x 3.0)))",
    "(move (+ (* 0.08 (- ball-y agent)) (* 0.28 ball-vy)))",
    "(move (- ball-vx 1.0))",
    "(move (sat (* 0.5 (- (+ ball-y (* 2.0 ball-vy)) agent))))",
    "(move (* (sat (- ball-y agent)) (sat (* 0.3 ball-vy))))",
])
def test_program_theta_fn_matches_execute(key, text):
    prog = pm.parse(text, functions=pong.PONG_FUNCTIONS)
    pos, tr = _trace(key)
    _, ref = pm.execute(prog, tr, functions=pong.PONG_FUNCTIONS)
    fn = pong.program_theta_fn(prog)
    out = jax.jit(fn)(jnp.asarray(pos))
    assert out.shape == (50,)
    np.testing.assert_allclose(np.asarray(out), ref[:, 0], rtol=1e-5, atol=1e-5)


def test_program_policy_plays_like_tracker(key):
    """A proportional controller on detected symbols beats the opponent, random does not."""
    env = pong.Pong(pong.PongConfig(points_to_win=3))
    pol = pong.detector_policy(pong.program_theta_fn(pm.parse("(move (* (- ball-y agent) 0.5))")))
    res = pong.play(env, pol, key=key, num_games=4)
    rnd = pong.play(env, pong.random_policy, key=key, num_games=4)
    assert np.asarray(res.score).mean() > 1.0 > -1.0 > np.asarray(rnd.score).mean()


def test_program_theta_fn_rejects_unknown_variable():
    fn = pong.program_theta_fn(pm.parse("(move (* 2.0 paddle))"))
    with pytest.raises(ValueError, match="paddle"):
        fn(jnp.zeros((3, 4)))


def test_saturation_function():
    """`sat` clips to the paddle's range, is a value in a set, and has gradient 1 inside."""
    assert pong.PONG_FUNCTIONS == pm.THESIS_FUNCTIONS.extend(pong.SAT)
    assert "sat" not in pm.FUNCTIONS
    fn = pong.PONG_FUNCTIONS["sat"]
    x = jnp.asarray([[-3.0], [-0.4], [0.0], [0.7], [2.0]])
    one = jnp.asarray(1, jnp.int32)
    np.testing.assert_allclose(fn.impl(x, (one,))[:, 0], [-1.0, -0.4, 0.0, 0.7, 1.0])
    g = jax.grad(lambda v: fn.impl(v, (one,)).sum())(x)
    np.testing.assert_allclose(g[:, 0], [0.0, 1.0, 1.0, 1.0, 0.0])
    # a saturating program's greedy action: full speed towards the ball beyond 1 px
    theta = pong.program_theta_fn(pm.parse("(move (sat (- ball-y agent)))",
                                           functions=pong.PONG_FUNCTIONS))
    pos = np.zeros((3, 6), np.float32)
    pos[:, 0], pos[:, 3] = 16.0, [10.0, 16.4, 20.0]
    np.testing.assert_array_equal(pong.nearest_action(theta(jnp.asarray(pos))), [2, 0, 1])
