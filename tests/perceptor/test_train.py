"""Perceptor gradients: REINFORCE == analytic gradient, jit/vmap, it learns, checkpoints."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import Env, State

from jaxabs import perceptor as pc
from jaxabs.perceptor._train import make_iteration
from jaxabs.testing import check_jit_vmap


class Bandit(Env):
    """One-step Gaussian bandit: constant observation, reward -(a - c)^2 summed over dims."""

    def __init__(self, centre):
        self.centre = jnp.asarray(centre, jnp.float32)

    def reset(self, rng):
        del rng
        z = jnp.zeros((), jnp.float32)
        return State(None, jnp.ones((1,), jnp.float32), z, z, {}, {})

    def step(self, state, action):
        reward = -jnp.sum((action - self.centre) ** 2)
        return state.replace(reward=reward, done=jnp.ones((), jnp.float32))

    observation_size = 1
    action_size = 2
    backend = "jax"


class FreeGaussian(nn.Module):
    """Head `[mu, log_std]` as free parameters (independent of the observation)."""

    mu0: tuple = (0.5, -1.0)
    log_std0: tuple = (0.0, np.log(0.5))

    @nn.compact
    def __call__(self, obs):
        mu = self.param("mu", lambda k: jnp.asarray(self.mu0, jnp.float32))
        ls = self.param("log_std", lambda k: jnp.asarray(self.log_std0, jnp.float32))
        b = self.param("b", lambda k: jnp.full((), -2.0, jnp.float32))
        head = jnp.concatenate([mu, ls])
        n = obs.shape[0]
        return jnp.broadcast_to(head, (n, 4)), jnp.broadcast_to(b, (n,))


def test_reinforce_gradient_equals_analytic_on_gaussian_bandit(key):
    c = np.array([1.5, 0.25])
    env, net, sym = Bandit(c), FreeGaussian(), pc.GaussianSymbols(2, std_floor=0.0)
    n = 20000
    # The literal eq. 40 estimator (no entropy bonus, no per-step baseline, no standardising).
    cfg = pc.TrainConfig.thesis(num_episodes=n, episode_length=1, baseline_coef=0.0)
    state = pc.init(env, sym, key=key, config=cfg, network=net)
    traj = jax.jit(lambda p, k: pc.rollout(env, lambda s: s, net, sym, p, k, num_episodes=n,
                                           episode_length=1))(state.params, jax.random.key(1))
    grads = jax.jit(jax.grad(lambda p: pc.make_loss(net, sym, cfg)(p, traj)[0]))(state.params)
    grads = grads["params"]
    mu, s = np.asarray(net.mu0), np.exp(np.asarray(net.log_std0))
    # J = E[-(sigma - c)^2] = -(mu - c)^2 - s^2 -> the loss gradient is -dJ.
    want_mu = 2 * (mu - c)
    want_log_std = 2 * s**2
    np.testing.assert_allclose(traj.reward[0], -((np.asarray(traj.symbols[0]) - c) ** 2).sum(-1),
                               rtol=1e-5)
    # Standard errors of the per-episode score-function terms.
    sig = np.asarray(traj.symbols[0])
    adv = np.asarray(traj.reward[0]) - (-2.0)
    g_mu = -((sig - mu) / s**2) * adv[:, None]
    g_ls = -(((sig - mu) / s) ** 2 - 1.0) * adv[:, None]
    se_mu, se_ls = g_mu.std(0) / np.sqrt(n), g_ls.std(0) / np.sqrt(n)
    # The loss's gradient is the float32 mean of the per-episode terms: at most 1e-7 relative
    # from the float64 mean over 5 seeds, rtol 1e-6 (8 float32 eps). Against the analytic
    # gradient: 4 Monte Carlo SE (the worst of 5 seeds is 2.1 SE).
    np.testing.assert_allclose(grads["mu"], g_mu.mean(0), rtol=1e-6)
    np.testing.assert_allclose(grads["log_std"], g_ls.mean(0), rtol=1e-6)
    assert np.all(np.abs(np.asarray(grads["mu"]) - want_mu) < 4 * se_mu)
    assert np.all(np.abs(np.asarray(grads["log_std"]) - want_log_std) < 4 * se_ls)
    assert float(jnp.abs(grads["b"])) == 0.0  # baseline_coef = 0: b only acts as control variate


class Point(Env):
    """1D point that must be driven to 0: obs is its position, program moves it by -sign."""

    def reset(self, rng):
        x = jax.random.uniform(rng, (1,), jnp.float32, -1.0, 1.0)
        z = jnp.zeros((), jnp.float32)
        return State(None, x, z, z, {}, {"symbols": x, "steps": jnp.zeros((), jnp.int32)})

    def step(self, state, action):
        x = state.obs + 0.2 * (2.0 * action.astype(jnp.float32) - 1.0)
        steps = state.info["steps"] + 1
        done = jnp.where((steps >= 10) | (state.done > 0), 1.0, 0.0)
        info = {"symbols": x, "steps": steps}
        return state.replace(obs=x, reward=-jnp.abs(x[0]), done=done, info=info)

    observation_size = 1
    action_size = 1
    backend = "jax"


def _point_program(sym):
    return (sym[:, 0] < 0).astype(jnp.int32)  # move right when left of 0 (needs sigma ~ x)


SMALL = dict(num_episodes=32, episode_length=10, learning_rate=1e-2, hidden=16, chunk_size=20,
             verbose=False)


def test_iteration_jit_vmap_no_retrace(key):
    env, sym = Point(), pc.GaussianSymbols(1)
    cfg = pc.TrainConfig(iterations=1, **SMALL)
    states = [pc.init(env, sym, key=k, config=cfg) for k in jax.random.split(key, 2)]
    it = make_iteration(env, _point_program, sym, cfg, states[0].network)
    # `it` is jitted inside: calling it eagerly op by op would take minutes on CPU.
    check_jit_vmap(jax.jit(it), [(s,) for s in states], rtol=1e-4, atol=1e-5)


def test_perceptor_learns_point_task(key):
    env, sym = Point(), pc.GaussianSymbols(1)
    cfg = pc.TrainConfig(iterations=120, **SMALL)
    state, hist = pc.train(env, _point_program, symbols=sym, key=key, config=cfg)
    r = hist["mean_return"]
    assert r.shape == (120,)
    # Random play drifts (about -5); the oracle reaches about -1.3.
    assert r[:5].mean() < -3.5
    assert r[-20:].mean() > -1.8
    xs = jnp.linspace(-0.9, 0.9, 7)[:, None]
    perceived = np.asarray(pc.perceive(state, xs))[:, 0]
    assert np.corrcoef(perceived, np.asarray(xs[:, 0]))[0, 1] > 0.9  # it perceives x
    assert hist["env_steps"][-1] == 120 * 32 * 10
    assert np.all(np.diff(hist["wall_s"]) >= 0)


def test_policy_gradient_baseline_learns_point_task(key):
    env, sym = Point(), pc.CategoricalSymbols((2,))
    cfg = pc.TrainConfig(iterations=120, **SMALL)
    _, hist = pc.train(env, None, symbols=sym, key=key, config=cfg)
    assert hist["mean_return"][-20:].mean() > -2.0


def test_host_program_trains_like_pure_jax(key):
    env, sym = pc.envs.CartPoleTwin(), pc.GaussianSymbols(4)
    cfg = pc.TrainConfig(iterations=2, num_episodes=2, episode_length=8, conv_features=(4,),
                         hidden=8, chunk_size=2, verbose=False)
    s_host, h_host = pc.train(env, pc.programs.lqr(), symbols=sym, key=key, config=cfg)
    s_jax, h_jax = pc.train(env, pc.programs.lqr_jax(), symbols=sym, key=key, config=cfg)
    np.testing.assert_allclose(h_host["loss"], h_jax["loss"], rtol=1e-5)
    np.testing.assert_array_equal(h_host["mean_return"], h_jax["mean_return"])
    obs = env.reset(key).obs
    mean, std = pc.perceive(s_host, obs, return_std=True)
    assert mean.shape == (4,) and std.shape == (4,) and bool(jnp.all(std > 0))


def test_checkpoint_resume_matches_straight_run(key, tmp_path):
    env, sym = Point(), pc.GaussianSymbols(1)
    # A constant learning rate: the default decays over `iterations`, which this test changes.
    base = dict(SMALL, chunk_size=2, lr_end_fraction=1.0)
    straight, h = pc.train(env, _point_program, symbols=sym, key=key,
                           config=pc.TrainConfig(iterations=6, **base))
    cfg4 = pc.TrainConfig(iterations=4, checkpoint_dir=str(tmp_path), checkpoint_every=2, **base)
    pc.train(env, _point_program, symbols=sym, key=key, config=cfg4)
    assert sorted(p.name for p in tmp_path.glob("*.msgpack")) == ["ckpt_2.msgpack",
                                                                  "ckpt_4.msgpack"]
    cfg6 = pc.TrainConfig(iterations=6, checkpoint_dir=str(tmp_path), **base)
    resumed, h2 = pc.train(env, _point_program, symbols=sym, key=key, config=cfg6)
    np.testing.assert_array_equal(h2["iteration"], [5, 6])
    np.testing.assert_allclose(h2["mean_return"], h["mean_return"][4:], rtol=1e-5)
    for a, b in zip(jax.tree_util.tree_leaves(resumed.params),
                    jax.tree_util.tree_leaves(straight.params), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert int(resumed.step) == 6


def test_autoencoding_perceptor_reconstructs(key):
    env, sym = Point(), pc.CategoricalSymbols((4,))
    cfg = pc.TrainConfig(iterations=60, autoencode=True, recon_coef=1.0, **SMALL)
    _, hist = pc.train(env, lambda s: (s[:, 0] < 2).astype(jnp.int32), symbols=sym, key=key,
                       config=cfg)
    assert hist["recon_loss"][-10:].mean() < hist["recon_loss"][:5].mean()


def test_bad_arguments(key):
    env = Point()
    with pytest.raises(TypeError, match="symbols"):
        pc.train(env, _point_program, symbols=4, key=key)
    with pytest.raises(TypeError, match="config"):
        pc.train(env, _point_program, symbols=pc.GaussianSymbols(1), key=key, config={})
    with pytest.raises(ValueError, match="gamma"):
        pc.TrainConfig(gamma=1.5)
    with pytest.raises(ValueError, match="num_episodes"):
        pc.TrainConfig(num_episodes=0)
    with pytest.raises(TypeError, match="learning_rate"):
        pc.TrainConfig(learning_rate="0.1")
    with pytest.raises(TypeError, match="conv_features` must be a tuple of positive ints, got str"):
        pc.TrainConfig(conv_features="16")
    with pytest.raises(TypeError, match="key"):
        pc.train(env, _point_program, symbols=pc.GaussianSymbols(1), key=0)


def test_train_checks_env_and_program_before_tracing(key):
    env, sym = Point(), pc.GaussianSymbols(1)
    cfg = pc.TrainConfig(iterations=1, **SMALL)
    with pytest.raises(TypeError, match="env"):
        pc.train(Point, _point_program, symbols=sym, key=key, config=cfg)
    with pytest.raises(ValueError, match=r"must return actions \[N, \*A\] with N=32"):
        pc.train(env, lambda s: s[0, 0] > 0, symbols=sym, key=key, config=cfg)


def test_nan_actions_stop_training_with_a_clear_error(key):
    env, sym = Point(), pc.GaussianSymbols(1)
    cfg = pc.TrainConfig(iterations=2, **dict(SMALL, chunk_size=1))

    def nan_program(s):
        return jnp.full((s.shape[0],), jnp.nan, jnp.float32)

    with pytest.raises(ValueError, match=r"non-finite action entries in iteration 1"):
        pc.train(env, nan_program, symbols=sym, key=key, config=cfg)
