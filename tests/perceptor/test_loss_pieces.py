"""The pieces of the default learning rule, each against a value computed by hand."""

import math

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from jaxabs import perceptor as pc
from jaxabs.perceptor._train import _optimizer


def test_normalize_advantages_floor_by_hand():
    adv, mask = jnp.array([[1.0, 5.0]]), jnp.ones((1, 2))
    target = jnp.full((1, 2), 8.0)
    # mean 3, std 2; floor 0.5 * rms(target) = 4 > 2, so (A - 3) / 4.
    np.testing.assert_allclose(pc.normalize_advantages(adv, mask, target, 0.5),
                               [[-0.5, 0.5]], rtol=1e-5)
    np.testing.assert_allclose(pc.normalize_advantages(adv, mask, target, 0.0),
                               [[-1.0, 1.0]], rtol=1e-5)
    # Masked steps do not count: the third entry is ignored in the statistics.
    out = pc.normalize_advantages(jnp.array([[1.0, 5.0, 100.0]]), jnp.array([[1.0, 1.0, 0.0]]),
                                  jnp.zeros((1, 3)), 0.0)
    np.testing.assert_allclose(out[0, :2], [-1.0, 1.0], rtol=1e-5)


def test_time_centred_by_hand():
    adv = jnp.array([[1.0, 3.0, 5.0], [2.0, 9.0, 4.0]])
    mask = jnp.array([[1.0, 1.0, 1.0], [1.0, 0.0, 1.0]])
    # step 0: mean 3 -> [-2, 0, 2]; step 1: mean of (2, 4) = 3 -> [-1, 0 (masked), 1].
    np.testing.assert_allclose(pc.time_centred(adv, mask), [[-2, 0, 2], [-1, 0, 1]], atol=1e-6)


def test_gae_by_hand_and_lambda_one_is_monte_carlo():
    r = jnp.array([[1.0], [0.0], [2.0]])
    v = jnp.array([[0.5], [1.0], [0.25]])
    m = jnp.array([[1.0], [1.0], [0.0]])  # the episode ends after step 1
    # delta_1 = 0 + 0 - 1 = -1 (no bootstrap past the end); delta_0 = 1 + 0.5 * 1 - 0.5 = 1.
    # A_1 = -1; A_0 = 1 + 0.5 * 0.5 * (-1) = 0.75; A_2 masked.
    np.testing.assert_allclose(pc.gae_advantages(r, v, m, 0.5, 0.5), [[0.75], [-1.0], [0.0]],
                               atol=1e-6)
    ret = pc.discounted_returns(r, m, 0.5)
    np.testing.assert_allclose(pc.gae_advantages(r, v, m, 0.5, 1.0), (ret - v) * m, atol=1e-6)


def test_gaussian_std_floor_parameterisation():
    sp = pc.GaussianSymbols(1, std_floor=0.1)
    head = jnp.array([[0.3, 0.0], [0.3, -50.0], [0.3, 50.0]])
    std = np.asarray(sp.std(head))[:, 0]
    np.testing.assert_allclose(std[0], 1.0, rtol=1e-5)  # raw 0 gives exp(init_log_std)
    np.testing.assert_allclose(std[1], 0.1, rtol=1e-5)  # never below the floor
    np.testing.assert_allclose(std[2], math.exp(2.0), rtol=1e-5)  # capped at exp(max_log_std)
    # softplus: std = 0.1 + log(1 + exp(raw + c)), c = log(expm1(0.9)).
    raw = 0.7
    want = 0.1 + math.log1p(math.exp(raw + math.log(math.expm1(0.9))))
    np.testing.assert_allclose(sp.std(jnp.array([[0.0, raw]]))[0, 0], want, rtol=1e-5)
    lp = sp.log_prob(jnp.array([[0.3, raw]]), jnp.array([[1.1]]))
    np.testing.assert_allclose(lp[0], scipy.stats.norm(0.3, want).logpdf(1.1), rtol=1e-5)
    # The gradient does not vanish far below the floor (a clip's would be exactly 0).
    g = jax.grad(lambda r: sp.log_prob(jnp.array([[0.0, r]]), jnp.array([[0.5]]))[0])(-8.0)
    assert g != 0.0
    with pytest.raises(ValueError, match=r"GaussianSymbols: `std_floor` must be in"):
        pc.GaussianSymbols(1, std_floor=1.5)


def test_mixed_symbols_is_the_sum_of_its_parts(key):
    g, c = pc.GaussianSymbols(2), pc.CategoricalSymbols((3,))
    sp = pc.MixedSymbols((g, c))
    head = jax.random.normal(key, (4, sp.num_outputs))
    sym, noise = sp.sample(jax.random.key(1), head)
    assert sym.shape == (4, 3) and sym.dtype == jnp.float32 and noise.shape == (4, 5)
    lp = sp.log_prob(head, sym)
    want = g.log_prob(head[:, :4], sym[:, :2]) + c.log_prob(head[:, 4:], sym[:, 2:].astype(int))
    np.testing.assert_allclose(lp, want, rtol=1e-5)
    np.testing.assert_allclose(sp.entropy(head), g.entropy(head[:, :4]) + c.entropy(head[:, 4:]),
                               rtol=1e-5)
    np.testing.assert_array_equal(sp.mode(head)[:, 2], jnp.argmax(head[:, 4:], -1))
    assert set(np.unique(np.asarray(sym[:, 2]))) <= {0.0, 1.0, 2.0}
    with pytest.raises(ValueError, match=r"MixedSymbols: `parts` must be a non-empty"):
        pc.MixedSymbols(())


class _Free(nn.Module):
    """Head `[mu, raw std]` and baseline as free parameters."""

    @nn.compact
    def __call__(self, obs):
        mu = self.param("mu", lambda k: jnp.zeros((1,), jnp.float32))
        ls = self.param("ls", lambda k: jnp.zeros((1,), jnp.float32))
        b = self.param("b", lambda k: jnp.zeros((), jnp.float32))
        n = obs.shape[0]
        return jnp.broadcast_to(jnp.concatenate([mu, ls]), (n, 2)), jnp.broadcast_to(b, (n,))


def _tiny_traj(symbols, reward):
    t, n = reward.shape
    return pc.Trajectory(obs=jnp.zeros((t, n, 1)), symbols=symbols, noise=symbols,
                         actions=symbols[..., 0], reward=reward, mask=jnp.ones((t, n)),
                         true_symbols=jnp.zeros((t, n, 0)))


def test_clipped_surrogate_and_entropy_by_hand():
    net, sp = _Free(), pc.GaussianSymbols(1)
    cfg = pc.TrainConfig(num_episodes=2, episode_length=1, normalize_advantages=False,
                         baseline_coef=0.0, entropy_coef=0.5, clip_eps=0.2, time_baseline=False)
    params = net.init(jax.random.key(0), jnp.zeros((1, 1)))
    traj = _tiny_traj(jnp.array([[[1.0], [-1.0]]]), jnp.array([[2.0, -1.0]]))
    # Advantages = returns (baseline 0, gamma irrelevant for one step, scale 1).
    # Old log-probs 0.5 lower than now for sample 0 (ratio e^0.5 = 1.65 -> clipped to 1.2
    # since A > 0) and 0.5 higher for sample 1 (ratio e^-0.5 = 0.61; A < 0: min picks the
    # clipped 0.8 * A = -0.8 over 0.61 * A = -0.61).
    logp_now = scipy.stats.norm(0, 1).logpdf(1.0)
    old = jnp.array([[logp_now - 0.5, logp_now + 0.5]])
    loss, aux = pc.make_loss(net, sp, cfg)(params, traj, old)
    want_pg = -np.mean([1.2 * 2.0, 0.8 * -1.0])
    np.testing.assert_allclose(aux["policy_loss"], want_pg, rtol=1e-5)
    entropy = 0.5 * math.log(2 * math.pi * math.e)
    np.testing.assert_allclose(aux["entropy"], entropy, rtol=1e-5)
    np.testing.assert_allclose(loss, want_pg - 0.5 * entropy, rtol=1e-5)
    # Without old log-probs it is eq. 40: -mean(log psi * A).
    _, aux = pc.make_loss(net, sp, cfg)(params, traj)
    np.testing.assert_allclose(aux["policy_loss"], -np.mean([logp_now * 2.0, logp_now * -1.0]),
                               rtol=1e-5)


def test_linear_lr_schedule_and_thesis_preset():
    cfg = pc.TrainConfig(iterations=4, learning_rate=1.0, lr_end_fraction=0.25,
                         max_grad_norm=0.0)
    tx = _optimizer(cfg)
    p = jnp.zeros(())
    state = tx.init(p)
    steps = []
    for _ in range(5):  # Adam's first steps are -lr * sign(g) for a constant gradient
        u, state = tx.update(jnp.ones(()), state, p)
        steps.append(-float(u))
    np.testing.assert_allclose(steps, [1.0, 0.8125, 0.625, 0.4375, 0.25], rtol=1e-4)
    lit = pc.TrainConfig.thesis(learning_rate=3e-3)
    assert (lit.normalize_advantages, lit.max_grad_norm, lit.entropy_coef, lit.epochs,
            lit.lr_end_fraction, lit.time_baseline, lit.gae_lambda, lit.learning_rate) == (
        False, 0.0, 0.0, 1, 1.0, False, 1.0, 3e-3)
    with pytest.raises(ValueError, match=r"TrainConfig: `lr_end_fraction` must be in \(0, 1\]"):
        pc.TrainConfig(lr_end_fraction=0.0)


def test_functional_env_truncates_and_absorbs():
    env = pc.envs.FunctionalEnv(
        lambda k: {"symbols": jnp.zeros((1,))},
        lambda k, z, a, t: ({"symbols": z["symbols"] + 1}, jnp.float32(t + 1), t == 5),
        lambda z: z["symbols"], horizon=3)
    s = env.reset(jax.random.key(0))
    rewards, dones, truncs = [], [], []
    for _ in range(5):
        s = env.step(s, jnp.int32(0))
        rewards.append(float(s.reward))
        dones.append(float(s.done))
        truncs.append(float(s.info["truncation"]))
    assert rewards == [1.0, 2.0, 3.0, 0.0, 0.0]  # reward t + 1, then absorbing
    assert dones == [0.0, 0.0, 1.0, 1.0, 1.0]
    assert truncs == [0.0, 0.0, 1.0, 1.0, 1.0]  # the horizon is a truncation, not a terminal
    assert float(s.obs[0]) == 3.0 and env.observation_size == (1,)
    with pytest.raises(ValueError, match=r"FunctionalEnv: `horizon` must be an int >= 1"):
        pc.envs.FunctionalEnv(lambda k: {}, lambda *a: a, lambda z: z, horizon=0)
