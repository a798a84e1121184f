"""Known answers for the RL plumbing: returns, GAE(lambda), and the loss of eq. 39-41.

Every expected value is worked out by hand in the comments (small T x N arrays). The
configs are always passed in full for the fields the loss reads, so the tests check the
documented maths, not today's `TrainConfig` defaults.

Tolerances: the computations are a handful of float32 operations on values of order 1, so
`rtol=1e-6` (about 8 float32 epsilons, eps = 1.19e-7) unless a comment says otherwise; the
`+ 1e-6` in `normalize_advantages`' denominator moves a standardised value by at most
1e-6 / std, stated where it applies.
"""

import math

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import perceptor as pc
from jaxabs.perceptor._ppo import _gae, _ppo_loss

RTOL = 1e-6  # ~8 float32 eps over a few operations of order-1 values

# Two episodes (columns n = 0, 1) of T = 3 steps, time-major [T, N].
# Episode 0 runs to the horizon (truncated: nothing is bootstrapped past step 2);
# episode 1 ends after step 1 (mask 0 at step 2), and its reward and value at step 2 are junk
# that must not leak into anything.
REWARD = jnp.array([[1.0, 1.0], [0.0, 2.0], [2.0, 50.0]])
VALUE = jnp.array([[0.5, 2.0], [1.0, 1.0], [0.25, 100.0]])
MASK = jnp.array([[1.0, 1.0], [1.0, 1.0], [1.0, 0.0]])


def test_discounted_returns_by_hand_with_mask_and_truncation():
    # gamma = 0.5. Episode 0: R_2 = 2, R_1 = 0 + 0.5 * 2 = 1, R_0 = 1 + 0.5 * 1 = 1.5.
    # Episode 1 (ends after step 1): R_2 = 0 (masked), R_1 = 2, R_0 = 1 + 0.5 * 2 = 2.
    want = [[1.5, 2.0], [1.0, 2.0], [2.0, 0.0]]
    np.testing.assert_allclose(pc.discounted_returns(REWARD, MASK, 0.5), want, rtol=RTOL)
    # gamma = 1: plain sums of the rewards still to come (ep 0: 3, 2, 2; ep 1: 3, 2, 0).
    np.testing.assert_allclose(pc.discounted_returns(REWARD, MASK, 1.0),
                               [[3.0, 3.0], [2.0, 2.0], [2.0, 0.0]], rtol=RTOL)
    # gamma = 0: the reward itself, zero after the end.
    np.testing.assert_allclose(pc.discounted_returns(REWARD, MASK, 0.0),
                               [[1.0, 1.0], [0.0, 2.0], [2.0, 0.0]], rtol=RTOL)


def test_discounted_returns_mask_drops_reward_after_a_gap():
    # A mask that is 0 at step 1 cuts the sum there: R_0 = r_0 + gamma * 0 = 1 (the step-2
    # reward of 4 does not reach step 0 through the masked step), R_2 = 4.
    r = jnp.array([[1.0], [3.0], [4.0]])
    m = jnp.array([[1.0], [0.0], [1.0]])
    np.testing.assert_allclose(pc.discounted_returns(r, m, 0.5), [[1.0], [0.0], [4.0]],
                               rtol=RTOL)


def test_gae_lambda_by_hand_with_mask_and_truncation():
    g, lam = 0.5, 0.5
    # Episode 0: V_next = [1.0, 0.25, 0 (truncated at the horizon)].
    #   delta = [1 + 0.5 * 1 - 0.5, 0 + 0.5 * 0.25 - 1, 2 + 0 - 0.25] = [1, -0.875, 1.75];
    #   A_2 = 1.75, A_1 = -0.875 + 0.25 * 1.75 = -0.4375, A_0 = 1 + 0.25 * -0.4375 = 0.890625.
    # Episode 1: V_next = [1, 0 (the episode ended), 0];
    #   delta = [1 + 0.5 - 2, 2 + 0 - 1, masked] = [-0.5, 1, 0];
    #   A_1 = 1 (nothing after the end), A_0 = -0.5 + 0.25 * 1 = -0.25.
    want = [[0.890625, -0.25], [-0.4375, 1.0], [1.75, 0.0]]
    np.testing.assert_allclose(pc.gae_advantages(REWARD, VALUE, MASK, g, lam), want, rtol=RTOL)
    # lambda = 0: the one-step TD errors delta.
    np.testing.assert_allclose(pc.gae_advantages(REWARD, VALUE, MASK, g, 0.0),
                               [[1.0, -0.5], [-0.875, 1.0], [1.75, 0.0]], rtol=RTOL)
    # lambda = 1: Monte Carlo returns minus the value: ep 0 [1.5 - 0.5, 1 - 1, 2 - 0.25],
    # ep 1 [2 - 2, 2 - 1, 0].
    np.testing.assert_allclose(pc.gae_advantages(REWARD, VALUE, MASK, g, 1.0),
                               [[1.0, 0.0], [0.0, 1.0], [1.75, 0.0]], rtol=RTOL, atol=1e-7)
    # gamma = 1, lambda = 0.5, episode 0 only: delta = [1 + 1 - 0.5, 0 + 0.25 - 1, 1.75]
    # = [1.5, -0.75, 1.75]; A_1 = -0.75 + 0.5 * 1.75 = 0.125, A_0 = 1.5 + 0.5 * 0.125 = 1.5625.
    np.testing.assert_allclose(pc.gae_advantages(REWARD, VALUE, MASK, 1.0, 0.5)[:, 0],
                               [1.5625, 0.125, 1.75], rtol=RTOL)


def test_ppo_gae_returns_are_advantages_plus_value():
    adv, ret = _gae(REWARD, VALUE, MASK, 0.5, 0.5)
    np.testing.assert_allclose(adv, [[0.890625, -0.25], [-0.4375, 1.0], [1.75, 0.0]], rtol=RTOL)
    # ret = A + V: ep 0 [1.390625, 0.5625, 2.0], ep 1 [1.75, 2.0, 0 + 100 (V past the end)].
    np.testing.assert_allclose(ret, [[1.390625, 1.75], [0.5625, 2.0], [2.0, 100.0]], rtol=RTOL)


class _Free(nn.Module):
    """Head `[mu, raw std]` and the baseline b as free parameters (the observation unused)."""

    @nn.compact
    def __call__(self, obs):
        mu = self.param("mu", lambda k: jnp.zeros((1,), jnp.float32))
        raw = self.param("raw", lambda k: jnp.zeros((1,), jnp.float32))
        b = self.param("b", lambda k: jnp.full((), 0.5, jnp.float32))
        n = obs.shape[0]
        return jnp.broadcast_to(jnp.concatenate([mu, raw]), (n, 2)), jnp.broadcast_to(b, (n,))


# T = 2 steps, N = 2 episodes, gamma = 0.5, all steps valid.
# Returns: ep 0 r = [3, 2] -> R = [4, 2]; ep 1 r = [0, 4] -> R = [2, 4].
# The return scale is 1 / (1 + 0.5) = 2/3, so the baseline's targets are
#   target = [[8/3, 4/3], [4/3, 8/3]]  ([T, N]),
# and with b = 0.5 the raw advantages target - b are [[13/6, 5/6], [5/6, 13/6]]:
# mean 3/2, deviations +-2/3, std 2/3.
# Symbols sigma = [[1, 0], [0, 2]] under N(mu = 0, std = exp(0) = 1): log psi = -s^2/2 - c,
# c = log(2 pi) / 2.
_SIGMA = jnp.array([[[1.0], [0.0]], [[0.0], [2.0]]])
_REWARD = jnp.array([[3.0, 0.0], [2.0, 4.0]])
_C = 0.5 * math.log(2 * math.pi)
_LOGP = np.array([[-0.5, 0.0], [0.0, -2.0]]) - _C


def _traj():
    return pc.Trajectory(obs=jnp.zeros((2, 2, 1)), symbols=_SIGMA, noise=_SIGMA,
                         actions=_SIGMA[..., 0], reward=_REWARD, mask=jnp.ones((2, 2)),
                         true_symbols=jnp.zeros((2, 2, 0)))


def _config(**kw):
    base = dict(num_episodes=2, episode_length=2, gamma=0.5, baseline_coef=0.5,
                entropy_coef=0.0, normalize_advantages=True, advantage_floor=0.0,
                time_baseline=False, gae_lambda=1.0, autoencode=False, epochs=1)
    return pc.TrainConfig(**{**base, **kw})


def _loss_and_grads(cfg):
    net, sp = _Free(), pc.GaussianSymbols(1, std_floor=0.0, init_log_std=0.0)
    params = net.init(jax.random.key(0), jnp.zeros((1, 1)))
    fn = pc.make_loss(net, sp, cfg)
    (loss, aux), grads = jax.value_and_grad(lambda p: fn(p, _traj()), has_aux=True)(params)
    return float(loss), aux, grads["params"]


def test_make_loss_standardised_centred_advantages_and_baseline_gradient():
    loss, aux, g = _loss_and_grads(_config())
    # Standardised advantages (A - 3/2) / (2/3) = [[1, -1], [-1, 1]] (the + 1e-6 in the
    # denominator changes them by 1.5e-6 relative: rtol 1e-5 below).
    adv = np.array([[1.0, -1.0], [-1.0, 1.0]])
    # Policy loss -mean(log psi * A): the constant c cancels (the A sum to 0), leaving
    # (1/4) * (0.5 - 0 - 0 + 2) = 0.625.
    np.testing.assert_allclose(aux["policy_loss"], -np.mean(_LOGP * adv), rtol=1e-5)
    np.testing.assert_allclose(aux["policy_loss"], 0.625, rtol=1e-5)
    # Baseline loss mean((target - b)^2) = (2 (13/6)^2 + 2 (5/6)^2) / 4 = 388/144.
    np.testing.assert_allclose(aux["baseline_loss"], 388 / 144, rtol=RTOL)
    np.testing.assert_allclose(loss, 0.625 + 0.5 * 388 / 144, rtol=1e-5)
    # d/d mu of -mean(log psi * A) with d log psi / d mu = s - mu = s:
    #   -(1 * 1 + 0 + 0 + 2 * 1) / 4 = -0.75.
    np.testing.assert_allclose(g["mu"], [-0.75], rtol=1e-5)
    # d/d raw (log std = raw): d log psi / d raw = s^2 - 1 = [[0, -1], [-1, 3]]:
    #   -(0 * 1 + (-1)(-1) + (-1)(-1) + 3 * 1) / 4 = -1.25.
    np.testing.assert_allclose(g["raw"], [-1.25], rtol=1e-5)
    # The baseline's gradient is only eq. 41's (the advantages are stop-gradient):
    #   0.5 * d/db mean((target - b)^2) = 0.5 * -2 * mean(target - b) = -0.5 * 2 * 3/2 = -1.5.
    np.testing.assert_allclose(g["b"], -1.5, rtol=RTOL)


def test_make_loss_std_floor_relative_to_the_target_rms():
    # floor 1: std = max(2/3, 1 * rms(target)); rms = sqrt((2 (8/3)^2 + 2 (4/3)^2) / 4)
    # = sqrt(40) / 3 = 2.108 > 2/3, so the advantages are +-(2/3) / (sqrt(40) / 3) = +-2/sqrt(40)
    # and the policy loss is 0.625 * 2 / sqrt(40).
    _, aux, g = _loss_and_grads(_config(advantage_floor=1.0))
    np.testing.assert_allclose(aux["policy_loss"], 0.625 * 2 / math.sqrt(40), rtol=1e-5)
    np.testing.assert_allclose(g["mu"], [-0.75 * 2 / math.sqrt(40)], rtol=1e-5)
    # A floor below the std changes nothing (0.3 * 2.108 = 0.63 < 2/3).
    _, aux, _ = _loss_and_grads(_config(advantage_floor=0.3))
    np.testing.assert_allclose(aux["policy_loss"], 0.625, rtol=1e-5)


def test_make_loss_raw_and_time_centred_advantages():
    # No standardising: A = [[13/6, 5/6], [5/6, 13/6]],
    #   -mean(log psi * A) = (1/4) ((1/2 + c) 13/6 + c 5/6 + c 5/6 + (2 + c) 13/6)
    #                      = (1/4) (65/12 + 6 c) = 65/48 + 1.5 c.
    _, aux, g = _loss_and_grads(_config(normalize_advantages=False))
    np.testing.assert_allclose(aux["policy_loss"], 65 / 48 + 1.5 * _C, rtol=RTOL)
    # d/d mu = -mean(s * A) = -(13/6 + 2 * 13/6) / 4 = -13/8.
    np.testing.assert_allclose(g["mu"], [-13 / 8], rtol=RTOL)
    np.testing.assert_allclose(g["b"], -1.5, rtol=RTOL)  # baseline gradient unchanged
    # Per-step baseline: each step's advantages minus their mean over episodes (3/2 at both
    # steps) = [[2/3, -2/3], [-2/3, 2/3]]; the policy loss is (2/3) * 0.625.
    _, aux, _ = _loss_and_grads(_config(normalize_advantages=False, time_baseline=True))
    np.testing.assert_allclose(aux["policy_loss"], 0.625 * 2 / 3, rtol=1e-5)
    # Both: time-centred then standardised: the +-2/3 have mean 0, std 2/3 -> +-1 again.
    _, aux, _ = _loss_and_grads(_config(time_baseline=True))
    np.testing.assert_allclose(aux["policy_loss"], 0.625, rtol=1e-5)


def test_make_loss_gae_branch_and_entropy_weight():
    # gae_lambda = 0: A = one-step TD errors on the scaled rewards (scale 2/3), V = b = 0.5,
    # nothing bootstrapped after the last step:
    #   t0: [3 * 2/3 + 0.5 * 0.5 - 0.5, 0 + 0.25 - 0.5] = [1.75, -0.25]
    #   t1: [2 * 2/3 - 0.5, 4 * 2/3 - 0.5]           = [5/6, 13/6]
    adv = np.array([[1.75, -0.25], [5 / 6, 13 / 6]])
    _, aux, g = _loss_and_grads(_config(normalize_advantages=False, gae_lambda=0.0))
    np.testing.assert_allclose(aux["policy_loss"], -np.mean(_LOGP * adv), rtol=RTOL)
    np.testing.assert_allclose(g["mu"], [-(1.75 + 2 * 13 / 6) / 4], rtol=RTOL)
    # lambda = 0.5: A_0 = delta_0 + gamma lambda delta_1 = adv[0] + 0.25 * adv[1].
    adv_half = np.array([adv[0] + 0.25 * adv[1], adv[1]])
    _, aux, _ = _loss_and_grads(_config(normalize_advantages=False, gae_lambda=0.5))
    np.testing.assert_allclose(aux["policy_loss"], -np.mean(_LOGP * adv_half), rtol=RTOL)
    # The baseline still regresses on the Monte Carlo targets: gradient -1.5 as before.
    np.testing.assert_allclose(g["b"], -1.5, rtol=RTOL)
    # Entropy bonus: N(0, 1) has entropy (1 + log 2 pi) / 2; the total subtracts 0.25 of it.
    base, _, _ = _loss_and_grads(_config())
    loss, aux, _ = _loss_and_grads(_config(entropy_coef=0.25))
    h = 0.5 * (1 + math.log(2 * math.pi))
    np.testing.assert_allclose(aux["entropy"], h, rtol=RTOL)
    np.testing.assert_allclose(loss, base - 0.25 * h, rtol=1e-5)


def test_make_loss_masked_steps_do_not_count():
    # Episode 1 ends after step 0: its step-1 reward (4) and symbol are junk. Valid steps:
    # ep 0 targets (2/3) [4, 2] = [8/3, 4/3], ep 1 step 0 target 0 (reward 0, nothing after).
    traj = _traj()._replace(mask=jnp.array([[1.0, 1.0], [1.0, 0.0]]))
    net, sp = _Free(), pc.GaussianSymbols(1, std_floor=0.0, init_log_std=0.0)
    params = net.init(jax.random.key(0), jnp.zeros((1, 1)))
    cfg = _config(normalize_advantages=False)
    (_, aux), g = jax.value_and_grad(lambda p: pc.make_loss(net, sp, cfg)(p, traj),
                                     has_aux=True)(params)
    # target - b over the 3 valid steps: [8/3 - 1/2, 4/3 - 1/2, -1/2] = [13/6, 5/6, -1/2].
    res = np.array([13 / 6, 5 / 6, -0.5])
    np.testing.assert_allclose(aux["baseline_loss"], np.mean(res**2), rtol=RTOL)
    np.testing.assert_allclose(g["params"]["b"], 0.5 * -2 * np.mean(res), rtol=RTOL)
    # log psi at the valid steps: s = 1 (t0, ep0), 0 (t1, ep0), 0 (t0, ep1).
    logp = np.array([-0.5, 0.0, 0.0]) - _C
    np.testing.assert_allclose(aux["policy_loss"], -np.mean(logp * res), rtol=RTOL)


@pytest.mark.parametrize("bad", [-0.1, 1.5])
def test_gamma_and_lambda_ranges_are_checked(bad):
    with pytest.raises(ValueError, match=r"TrainConfig: `gamma` must be in \[0, 1\]"):
        pc.TrainConfig(gamma=bad)
    with pytest.raises(ValueError, match=r"`gae_lambda` in \[0, 1\]"):
        pc.TrainConfig(gae_lambda=bad)


def _ppo_case(mask):
    net, sp = _Free(), pc.GaussianSymbols(1, std_floor=0.0, init_log_std=0.0)
    params = net.init(jax.random.key(0), jnp.zeros((1, 1)))
    cfg = pc.PPOConfig(num_episodes=2, episode_length=2, minibatches=1, clip_eps=0.2,
                       vf_coef=0.5, ent_coef=0.01)
    act = jnp.array([[1.0], [0.0], [0.0], [2.0]])
    logp_now = jnp.asarray(np.array([-0.5, 0.0, 0.0, -2.0]) - _C, jnp.float32)
    old_logp = logp_now - jnp.array([0.5, -0.5, 0.1, 0.0])   # log ratios 0.5, -0.5, 0.1, 0
    adv, ret = jnp.array([3.0, 1.0, 1.0, 3.0]), jnp.array([1.0, 0.0, 0.5, 2.0])
    fn = _ppo_loss(net, sp, cfg)
    args = (jnp.zeros((4, 1)), act, old_logp, adv, ret, jnp.asarray(mask, jnp.float32))
    return jax.value_and_grad(lambda p: fn(p, *args), has_aux=True)(params)


def test_ppo_loss_clipped_surrogate_value_and_entropy_by_hand():
    (loss, (pg, vf, ent)), g = _ppo_case([1.0, 1.0, 1.0, 1.0])
    # Standardised advantages: mean 2, std 1 -> [1, -1, -1, 1]. Ratios e^[0.5, -0.5, 0.1, 0]
    # = [1.649, 0.607, 1.105, 1], clipped to [0.8, 1.2]: [1.2, 0.8, 1.105, 1]. The surrogate
    # min(r A, clip(r) A) = [1.2, -0.8, -e^0.1, 1] (A > 0 takes the clipped 1.2; A < 0 the
    # clipped -0.8 and, inside the clip range, -e^0.1), so pg = -(1.4 - e^0.1) / 4.
    np.testing.assert_allclose(pg, -(1.4 - math.exp(0.1)) / 4, rtol=1e-5)
    # Value loss mean((b - ret)^2) with b = 0.5: (0.25 + 0.25 + 0 + 2.25) / 4 = 0.6875.
    np.testing.assert_allclose(vf, 0.6875, rtol=RTOL)
    h = 0.5 * (1 + math.log(2 * math.pi))
    np.testing.assert_allclose(ent, h, rtol=RTOL)
    np.testing.assert_allclose(loss, -(1.4 - math.exp(0.1)) / 4 + 0.5 * 0.6875 - 0.01 * h,
                               rtol=1e-5)
    # d/db of 0.5 * mean((b - ret)^2) = mean(b - ret) = (-0.5 + 0.5 + 0 - 1.5) / 4.
    np.testing.assert_allclose(g["params"]["b"], -0.375, rtol=RTOL)
    # d/d mu of pg: only unclipped terms carry gradient (index 2: r = e^0.1 inside [0.8, 1.2];
    # index 3: r = 1), d r / d mu = r (s - mu): -(-1 * e^0.1 * 0 + 1 * 1 * 2) / 4 = -0.5.
    np.testing.assert_allclose(g["params"]["mu"], [-0.5], rtol=1e-5)


def test_ppo_loss_masked_entries_do_not_count():
    (_, (pg, vf, _)), _ = _ppo_case([1.0, 1.0, 1.0, 0.0])
    # Over the first three: advantages [3, 1, 1], mean 5/3, std sqrt(8/9) -> [sqrt 2,
    # -1/sqrt 2, -1/sqrt 2]; surrogate [1.2 sqrt 2, -0.8/sqrt 2, -e^0.1/sqrt 2].
    r2 = math.sqrt(2.0)
    np.testing.assert_allclose(pg, -(1.2 * r2 - 0.8 / r2 - math.exp(0.1) / r2) / 3, rtol=1e-5)
    np.testing.assert_allclose(vf, (0.25 + 0.25 + 0.0) / 3, rtol=RTOL)


def test_ppo_config_bounds():
    # The smallest valid sizes are accepted as given; one below is refused by name.
    cfg = pc.PPOConfig(num_actions=1, hidden=1, epochs=1, minibatches=1, iterations=0,
                       gamma=1.0, gae_lambda=0.0)
    assert (cfg.num_actions, cfg.hidden, cfg.epochs, cfg.iterations) == (1, 1, 1, 0)
    for name in ("num_actions", "hidden", "epochs", "minibatches", "num_episodes"):
        with pytest.raises(ValueError, match=rf"^PPOConfig: `{name}` must be an int >= 1, got "
                                             r"int 0\."):
            pc.PPOConfig(**{name: 0})
    with pytest.raises(ValueError, match=r"^PPOConfig: `minibatches` must divide "
                                         r"num_episodes \* episode_length\."):
        pc.PPOConfig(num_episodes=3, episode_length=5, minibatches=2)
    with pytest.raises(ValueError, match=r"^PPOConfig: `clip_eps` must be"):
        pc.PPOConfig(clip_eps=0.0)


def test_train_ppo_feeds_its_gamma_and_lambda_to_gae(key, monkeypatch):
    # The wiring the known answers above cannot see: a PPO iteration calls GAE with the
    # config's gamma and lambda on the [T, N] rewards, and builds its loss from the config.
    from jaxabs.perceptor import _ppo
    from tests.perceptor.test_train import Point

    seen, losses = [], []
    real_gae, real_loss = _ppo._gae, _ppo._ppo_loss

    def spy_gae(reward, value, mask, gamma, lam):
        seen.append((gamma, lam, reward.shape))
        return real_gae(reward, value, mask, gamma, lam)

    def spy_loss(network, symbols, config):
        losses.append(config)
        return real_loss(network, symbols, config)

    monkeypatch.setattr(_ppo, "_gae", spy_gae)
    monkeypatch.setattr(_ppo, "_ppo_loss", spy_loss)
    cfg = pc.PPOConfig(iterations=1, num_episodes=4, episode_length=3, hidden=4, minibatches=1,
                       epochs=1, gamma=0.9, gae_lambda=0.7, chunk_size=1, verbose=False)
    _, hist = pc.train_ppo(Point(), key=key, config=cfg)
    assert seen == [(0.9, 0.7, (3, 4))] and losses == [cfg]
    assert hist["env_steps"][-1] == 4 * 3
