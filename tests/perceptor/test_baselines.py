"""Baselines and latent analysis: PPO learns, beta-VAE fits, alignment, R^2, DCI."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from jaxabs import perceptor as pc
from tests.perceptor.test_train import Point, _point_program


def test_similarity_alignment_recovers_scale_and_rotation():
    rng = np.random.default_rng(0)
    y = rng.normal(size=(200, 4))
    rot = scipy.stats.special_ortho_group.rvs(4, random_state=1)
    z = (y @ rot.T) / 3.0  # y = 3 z rot
    m = pc.align_similarity(z, y)
    np.testing.assert_allclose(m.weight, 3.0 * rot, atol=1e-8)
    np.testing.assert_allclose(pc.r2_score(y, m(z)), 1.0)
    np.testing.assert_allclose(pc.mae(y, m(z)), 0.0, atol=1e-10)
    noise = 0.5 * rng.normal(size=y.shape)
    noisy = pc.r2_score(y, m(z) + noise)
    # m(z) = y exactly, so R^2 = 1 - sum(noise^2) / sum((y - mean y)^2) per factor (float64).
    want = 1 - (noise**2).sum(0) / ((y - y.mean(0)) ** 2).sum(0)
    np.testing.assert_allclose(noisy, want, rtol=1e-12)
    assert np.all(np.abs(noisy - (1 - 0.25 / y.var(0))) < 4 * 0.025)  # E[R^2], 4 SE at n = 200


def test_linear_probe_and_std():
    rng = np.random.default_rng(1)
    z = rng.normal(size=(100, 3))
    w = rng.normal(size=(3, 2))
    m = pc.linear_probe(z, z @ w + [1.0, -2.0])
    np.testing.assert_allclose(m.weight, w, atol=1e-10)
    np.testing.assert_allclose(m.bias, [1.0, -2.0], atol=1e-10)
    np.testing.assert_allclose(m.std(np.ones((1, 3))), np.sqrt((w**2).sum(0))[None])


def test_dci_extremes():
    rng = np.random.default_rng(2)
    y = rng.normal(size=(500, 3))
    perfect = pc.dci(y[:, [2, 0, 1]] * [2.0, -1.0, 0.5], y)
    assert perfect["disentanglement"] > 0.99 and perfect["completeness"] > 0.99
    mixed = pc.dci(y @ np.ones((3, 3)) / 3 + 0.01 * rng.normal(size=(500, 3)), y)
    assert mixed["disentanglement"] < 0.5


@pytest.mark.slow  # ~15 s on 2 cores; PPO's update stays in the default run (next test)
def test_ppo_learns_point_task(key):
    cfg = pc.PPOConfig(iterations=40, num_episodes=16, episode_length=10, learning_rate=3e-3,
                       hidden=16, minibatches=2, epochs=4, chunk_size=20, verbose=False,
                       num_actions=2)
    state, hist = pc.train_ppo(Point(), key=key, config=cfg)
    r = hist["mean_return"]
    assert r[:3].mean() < -3.5 and r[-10:].mean() > -2.0
    assert hist["env_steps"][-1] == 40 * 16 * 10


def test_ppo_update_trains_a_perceptor_through_a_program(key):
    cfg = pc.PPOConfig(iterations=40, num_episodes=16, episode_length=10, learning_rate=3e-3,
                       hidden=16, minibatches=2, epochs=4, chunk_size=20, verbose=False,
                       ent_coef=0.0)
    state, hist = pc.train_ppo(Point(), _point_program, symbols=pc.GaussianSymbols(1), key=key,
                               config=cfg)
    r = hist["mean_return"]
    assert r[:3].mean() < -3.5 and r[-10:].mean() > -2.0
    xs = jnp.linspace(-0.9, 0.9, 7)[:, None]
    perceived = np.asarray(pc.perceive(state, xs))[:, 0]
    assert np.corrcoef(perceived, np.asarray(xs[:, 0]))[0, 1] > 0.9  # the symbol tracks x
    with pytest.raises(TypeError, match="symbols"):
        pc.train_ppo(Point(), _point_program, key=key, config=cfg)
    with pytest.raises(ValueError, match="symbols"):
        pc.train_ppo(Point(), symbols=pc.GaussianSymbols(1), key=key, config=cfg)


@pytest.mark.slow  # ~20-30 s on 2 cores (a scan of conv updates is slow on XLA:CPU)
def test_beta_vae_fits_frames(key):
    states = jax.random.uniform(key, (64, 4), minval=-0.5, maxval=0.5)
    frames = jax.vmap(pc.envs.render_frame)(states)[..., None]
    cfg = pc.VAEConfig(latent_dim=2, steps=60, batch_size=16, conv_features=(4, 8),
                       hidden=16, learning_rate=3e-3)
    vae = pc.train_beta_vae(frames, key=key, config=cfg)
    assert vae.history["loss"][-10:].mean() < 0.5 * vae.history["loss"][:5].mean()
    mean, std = pc.vae_encode(vae, frames)
    assert mean.shape == (64, 2) and std.shape == (64, 2) and np.all(std > 0)
    with pytest.raises(ValueError, match="obs"):
        pc.train_beta_vae(jnp.zeros(3), key=key, config=cfg)
