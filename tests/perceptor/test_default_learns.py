"""The default learning rule learns a task nobody tuned it for (the issue-23 dot task)."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs import perceptor as pc


def _dot_env(horizon=10):
    cols = jnp.arange(24, dtype=jnp.float32)
    rows = jnp.arange(8, dtype=jnp.float32)

    def init(k):
        return {"symbols": jax.random.uniform(k, (1,), minval=-1.0, maxval=1.0)}

    def observe(z):
        c = (z["symbols"][0] + 1.0) / 2.0 * 23.0
        return jnp.exp(-0.5 * ((cols[None, :] - c) ** 2 + (rows[:, None] - 3.5) ** 2))[..., None]

    def step(k, z, a, t):
        return init(k), (jnp.reshape(a, ()) == (z["symbols"][0] > 0)).astype(jnp.float32), \
            jnp.bool_(False)

    return pc.envs.FunctionalEnv(init, step, observe, horizon=horizon, name="dot")


def test_default_rule_learns_the_dot_task_from_pixels(key):
    """8x24 image of a dot at p; a host program returns symbol > 0; reward 1 when it matches
    p > 0. `GaussianSymbols(1)` and the default learning rule: greedy return >= 9.5 of 10
    and no collapse at the end of training."""
    env = _dot_env()
    prog = pc.host_program(lambda s: (np.asarray(s)[:, 0] > 0).astype(np.int32), (), np.int32)
    # The default learning rule; only the task's horizon, a budget and a small network.
    cfg = pc.TrainConfig(iterations=100, episode_length=10, conv_features=(8, 16), hidden=64,
                         verbose=False)
    state, hist = pc.train(env, prog, symbols=pc.GaussianSymbols(1), key=key, config=cfg)
    r = hist["mean_return"]
    assert r[:5].mean() < 7.0  # starts near chance (5 of 10)
    traj = jax.jit(lambda p, k: pc.rollout(env, prog, state.network, state.symbols, p, k,
                                           num_episodes=256, episode_length=10, greedy=True)
                   )(state.params, jax.random.key(1))
    greedy = float(traj.reward.sum(0).mean())
    assert greedy >= 9.5, greedy
    assert r[-8:].mean() >= 0.95 * max(np.convolve(r, np.ones(8) / 8, "valid")), r
