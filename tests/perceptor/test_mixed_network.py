"""MixedSymbols get one network per part: no symbol part's gradient reaches another's features.

Issue 23's root cause on the zoo's shapes task: with one shared trunk the Gaussian
part's score gradients (~1/std) took the trunk over and the categorical logits
followed the dot's position instead of its shape.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import perceptor as pc
from jaxabs.perceptor._train import default_network

MIXED = pc.MixedSymbols((pc.GaussianSymbols(2), pc.CategoricalSymbols((3,))))


def _setup(net, obs_shape):
    obs = jax.random.uniform(jax.random.key(1), (6, *obs_shape))
    params = jax.jit(net.init)(jax.random.key(0), obs[:1])
    return obs, params


@pytest.mark.parametrize("obs_shape", [(5,), (8, 8, 1)])
def test_gaussian_score_never_moves_the_categorical_logits(obs_shape):
    """Tiny batch: every parameter that the categorical logits depend on gets exactly zero
    gradient from the Gaussian part's REINFORCE term (eq. 40), so the Gaussian cannot drag
    the categorical's features; each part still gets its own nonzero gradient."""
    cfg = pc.TrainConfig(conv_features=(4,), hidden=8)
    net = default_network(obs_shape, MIXED, cfg)
    obs, params = _setup(net, obs_shape)
    sym, _ = MIXED.sample(jax.random.key(2), net.apply(params, obs)[0])
    adv = jnp.array([1.0, -2.0, 0.5, 3.0, -1.0, 0.25])
    gauss, cat = MIXED.parts

    def gauss_loss(p):
        return -jnp.mean(gauss.log_prob(net.apply(p, obs)[0][:, :4], sym[:, :2]) * adv)

    def cat_loss(p):
        return -jnp.mean(cat.log_prob(net.apply(p, obs)[0][:, 4:], sym[:, 2:]) * adv)

    gg, gc = jax.jit(jax.grad(gauss_loss))(params), jax.jit(jax.grad(cat_loss))(params)
    shared = sum(float(jnp.sum(jnp.abs(a * b))) for a, b in zip(
        jax.tree_util.tree_leaves(gg), jax.tree_util.tree_leaves(gc), strict=True))
    assert shared == 0.0
    norm = lambda t: float(sum(jnp.sum(x**2) for x in jax.tree_util.tree_leaves(t)))
    assert norm(gg) > 1e-8 and norm(gc) > 1e-8


def test_parts_net_is_the_part_networks_side_by_side():
    """Head = part heads concatenated in order; baseline = the first part's; a single-part
    MixedSymbols or a plain space keeps the one shared PerceptorNet."""
    cfg = pc.TrainConfig(hidden=8)
    net = default_network((5,), MIXED, cfg)
    assert isinstance(net, pc.PartsPerceptorNet) and net.part_outputs == (4, 3)
    obs, params = _setup(net, (5,))
    head, value = net.apply(params, obs)
    p = params["params"]
    h0, v0 = pc.PerceptorNet(obs_shape=(5,), num_outputs=4, hidden=8).apply(
        {"params": p["part0"]}, obs)
    h1, _ = pc.PerceptorNet(obs_shape=(5,), num_outputs=3, hidden=8).apply(
        {"params": p["part1"]}, obs)
    np.testing.assert_allclose(head, np.concatenate([h0, h1], -1), rtol=1e-6)
    np.testing.assert_allclose(value, v0, rtol=1e-6)
    one = pc.MixedSymbols((pc.GaussianSymbols(2),))
    assert type(default_network((5,), one, cfg)) is pc.PerceptorNet
    with pytest.raises(ValueError, match="PartsPerceptorNet: `part_outputs` must be"):
        pc.PartsPerceptorNet(obs_shape=(5,), part_outputs=(4, 0)).init(
            jax.random.key(0), obs[:1])


@pytest.mark.slow
def test_mixed_symbols_train_with_autoencoder_on_parts_net():
    """The first part carries the decoder of the whole latent; one iteration runs finite."""
    env = pc.envs.CartPoleTwin(pc.envs.CartPoleParams(max_steps=4), observation="state")
    sym = pc.MixedSymbols((pc.GaussianSymbols(3), pc.CategoricalSymbols((2,))))
    prog = lambda s: (s[:, 3] > 0).astype(jnp.int32)
    cfg = pc.TrainConfig(iterations=1, num_episodes=2, episode_length=4, hidden=8,
                         autoencode=True, verbose=False)
    state, hist = pc.train(env, prog, symbols=sym, key=jax.random.key(0), config=cfg)
    assert isinstance(state.network, pc.PartsPerceptorNet)
    parts = state.params["params"]
    assert "dec_dense1" in parts["part0"] and "dec_dense1" not in parts["part1"]
    assert np.isfinite(hist["recon_loss"]).all() and hist["recon_loss"][0] > 0
