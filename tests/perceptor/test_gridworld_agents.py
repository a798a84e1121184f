"""Grid-world agents: program absorbed into the env, Gumbel-softmax gradients, stacked perceptors
with a learning-rate split, confusion matrices, decoder generation, small learning runs."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxabs.perceptor._gridworld_agents import (
    ProgramEnv,
    StackedConfig,
    StackedPerceptorNet,
    confusion_matrices,
    evaluate,
    generate,
    init_stacked,
    refine_decoder,
    stacked_optimizer,
    train_stacked,
)
from jaxabs.perceptor._networks import PerceptorNet
from jaxabs.perceptor._symbols import CategoricalSymbols
from jaxabs.perceptor._train import (
    PerceptorState,
    TrainConfig,
    make_loss,
    perceive,
    rollout,
    train,
)
from jaxabs.perceptor.envs._gridworld import GridWorld
from jaxabs.perceptor.programs._astar import astar, astar_jax


def test_program_env_runs_the_program_with_the_goal():
    env = GridWorld(observation="symbols")
    penv = ProgramEnv(env, astar_jax())
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), 16))
    wrong = jnp.zeros_like(s.info["symbols"])  # perceive [0, 0, 0] everywhere
    got = jax.jit(jax.vmap(penv.step))(s, wrong)
    rows = jnp.concatenate([wrong, s.info["goal"]], -1)
    want = jax.jit(lambda s, r: jax.vmap(env.step)(s, astar_jax()(r)))(s, rows)
    np.testing.assert_array_equal(np.asarray(got.info["symbols"]), np.asarray(want.info["symbols"]))
    np.testing.assert_array_equal(np.asarray(got.reward), np.asarray(want.reward))
    assert penv.action_size == 3 and penv.observation_size == env.observation_size


def test_program_env_host_program_one_call_per_step():
    prog = astar()
    penv = ProgramEnv(GridWorld(observation="symbols"), prog)
    s = jax.jit(jax.vmap(penv.reset))(jax.random.split(jax.random.key(1), 32))

    def body(s, _):
        s = jax.vmap(penv.step)(s, s.info["symbols"])
        return s, s.reward

    _, rewards = jax.jit(lambda s: jax.lax.scan(body, s, None, length=12))(s)
    assert prog.calls == 12
    # Perfect perception + A*: every episode gets the optimal return 0.5 d + 10 - 0.5 [wrong].
    sym, goal = np.asarray(s.info["symbols"]), np.asarray(s.info["goal"])
    d = np.abs(sym[:, :2] - goal[:, :2]).sum(1)
    np.testing.assert_allclose(np.asarray(rewards.sum(0)), 0.5 * d + 10 - 0.5 * (sym[:, 2] !=
                                                                                goal[:, 2]))


def test_gumbel_softmax_gradients_flow_to_the_encoder(key):
    """The reconstruction term alone (eq. 45) gives the encoder a gradient, through the
    straight-through Gumbel-softmax sample of the very symbols the program acted on."""
    env = ProgramEnv(GridWorld(observation="symbols"), astar_jax())
    obs_shape = env.observation_size
    sp = CategoricalSymbols((5, 5, 4))
    net = PerceptorNet(obs_shape=obs_shape, num_outputs=14, hidden=32, decoder=True,
                       latent_size=14)
    params = jax.jit(net.init)(key, jnp.zeros((1, *obs_shape)))
    traj = jax.jit(lambda p, k: rollout(env, lambda s: s, net, sp, p, k, num_episodes=4,
                                        episode_length=3))(params, jax.random.key(1))
    cfg = TrainConfig(autoencode=True, baseline_coef=0.0, normalize_advantages=False)
    recon_only = lambda p, t: make_loss(net, sp, cfg)(p, t._replace(reward=t.reward * 0))
    grads = jax.jit(jax.grad(lambda p: recon_only(p, traj)[0]))(params)
    g_conv = np.abs(np.asarray(grads["params"]["trunk_dense"]["kernel"])).max()
    g_head = np.abs(np.asarray(grads["params"]["symbol_head"]["kernel"])).max()
    assert g_conv > 0 and g_head > 0
    # Without the relaxation (hard one-hot under stop_gradient) nothing reaches the encoder.
    def hard_recon(p):
        t, n = traj.reward.shape
        obs = traj.obs.reshape((t * n, *obs_shape))
        head, _ = net.apply(p, obs)
        z = jax.lax.stop_gradient(sp.relaxed(head, traj.noise.reshape(t * n, -1)))
        logits = net.apply(p, z, method="decode")
        return optax.sigmoid_binary_cross_entropy(logits, obs).mean()

    g_hard = jax.jit(jax.grad(hard_recon))(params)
    assert np.abs(np.asarray(g_hard["params"]["trunk_dense"]["kernel"])).max() == 0.0
    # The relaxed sample is exactly the one-hot of the symbols the program saw.
    head, _ = jax.jit(net.apply)(params, traj.obs[0])
    z = sp.relaxed(head, traj.noise[0])
    np.testing.assert_array_equal(np.asarray(sp.mode(z)), np.asarray(traj.symbols[0]))


def test_learning_rate_split_applies(key):
    net = StackedPerceptorNet(obs_shape=(14,), hidden=16)
    params = jax.jit(net.init)(key, jnp.zeros((1, 14)))
    cfg = StackedConfig(train=TrainConfig(learning_rate=1e-2, max_grad_norm=0.0),
                        pretrained_learning_rate=1e-4)
    tx = stacked_optimizer(cfg)
    grads = jax.tree_util.tree_map(lambda p: jnp.ones_like(p) * 0.3, params)
    updates, _ = jax.jit(lambda g, p: tx.update(g, tx.init(p), p))(grads, params)
    pose = np.concatenate([np.abs(np.ravel(u)) for u in
                           jax.tree_util.tree_leaves(updates["params"]["pose"])])
    wood = np.concatenate([np.abs(np.ravel(u)) for u in
                           jax.tree_util.tree_leaves(updates["params"]["wood"])])
    # Adam's first step is lr * g / (|g| + eps) = lr for every coordinate.
    np.testing.assert_allclose(pose, 1e-4, rtol=1e-4)
    np.testing.assert_allclose(wood, 1e-2, rtol=1e-4)


def test_stacked_net_loads_the_pretrained_pose_perceptor(key):
    env = GridWorld("collect_wood", observation="symbols")  # obs [24]
    pose_net = PerceptorNet(obs_shape=(24,), num_outputs=14, hidden=16, decoder=True,
                            latent_size=14)
    pose_params = jax.jit(pose_net.init)(key, jnp.zeros((1, 24)))
    cfg = StackedConfig(train=TrainConfig(hidden=16, autoencode=True))
    st = init_stacked(env, key=jax.random.key(3), config=cfg, pose_params=pose_params)
    obs = jax.random.uniform(key, (5, 24))
    head, _ = jax.jit(st.network.apply)(st.params, obs)
    ref, _ = jax.jit(pose_net.apply)(pose_params, obs)
    np.testing.assert_allclose(np.asarray(head[:, :14]), np.asarray(ref), rtol=1e-5, atol=1e-6)
    assert head.shape == (5, 24) and st.symbols.sizes == (5, 5, 4, 5, 5)
    assert "dec_dense1" not in st.params["params"]["pose"]  # the pose decoder is dropped
    with pytest.raises(ValueError, match="lacks"):
        init_stacked(env, key=key, config=cfg, pose_params={"params": {"conv0": {}}})


def _pattern_perceptor(key):
    """A (4, 4, 3)-image autoencoding perceptor whose symbol head is solved so that it
    perceives pattern k as category k, and the three patterns (bright square k)."""
    pats = np.full((3, 4, 4, 3), 0.1, np.float32)
    for k, (r, c) in enumerate([(0, 0), (0, 2), (2, 1)]):
        pats[k, r : r + 2, c : c + 2] = 0.9
    net = PerceptorNet(obs_shape=(4, 4, 3), num_outputs=3, conv_features=(16,), hidden=32,
                       decoder=True, latent_size=3)
    params = jax.jit(net.init)(key, jnp.zeros((1, 4, 4, 3)))
    feats = np.asarray(net.apply(params, jnp.asarray(pats), method="features"))
    w = np.linalg.lstsq(feats, 10.0 * np.eye(3), rcond=None)[0]
    inner = dict(params["params"])
    inner["symbol_head"] = {"kernel": jnp.asarray(w, jnp.float32), "bias": jnp.zeros(3)}
    st = PerceptorState(params={"params": inner}, opt_state=(), step=jnp.asarray(7, jnp.int32),
                        key=jnp.zeros(2, jnp.uint32), network=net,
                        symbols=CategoricalSymbols((3,)))
    return st, pats


def test_refine_decoder_fits_the_perceived_codes_and_nothing_else(key):
    """Known answer: with each pattern perceived as its own category, the decoder's
    Bernoulli optimum for code k is pattern k; encoder, head, baseline, step unchanged."""
    st, pats = _pattern_perceptor(key)
    np.testing.assert_array_equal(np.asarray(perceive(st, jnp.asarray(pats))), [[0], [1], [2]])
    obs = np.repeat(pats, 20, axis=0)
    before = np.asarray(generate(st, jnp.arange(3)[:, None]))
    assert np.abs(before - pats).max() > 0.3
    new, losses = refine_decoder(st, obs, key=jax.random.key(1), steps=400, batch_size=32,
                                 learning_rate=1e-2)
    after = np.asarray(generate(new, jnp.arange(3)[:, None]))
    np.testing.assert_allclose(after, pats, atol=0.05)
    assert losses.shape == (400,) and losses[-50:].mean() < losses[:50].mean()
    changed = jax.tree_util.tree_map_with_path(
        lambda p, a, b: (jax.tree_util.keystr(p), bool(np.any(np.asarray(a) != np.asarray(b)))),
        st.params, new.params)
    flags = dict(jax.tree_util.tree_leaves(changed, is_leaf=lambda x: isinstance(x, tuple)))
    assert all(v for k, v in flags.items() if "dec" in k)
    assert not any(v for k, v in flags.items() if "dec" not in k)
    assert int(new.step) == 7 and new.opt_state == ()


def test_refine_decoder_on_stacked_perceptors_fits_only_the_joint_decoder(key):
    env = GridWorld("collect_wood", observation="symbols")  # one-hot obs [24] in [0, 1]
    st = init_stacked(env, key=key, config=StackedConfig(train=TrainConfig(hidden=16,
                                                                           autoencode=True)))
    obs = jax.vmap(env.reset)(jax.random.split(key, 64)).obs
    new, losses = refine_decoder(st, obs, key=key, steps=20, batch_size=16)
    assert losses.shape == (20,) and np.all(np.isfinite(losses))
    for part in ("pose", "wood"):
        for name, leaf in st.params["params"][part].items():
            same = jax.tree_util.tree_all(jax.tree_util.tree_map(
                lambda a, b: bool(np.array_equal(a, b)), leaf, new.params["params"][part][name]))
            assert same == (not name.startswith("dec")), (part, name)


def test_refine_decoder_rejects_bad_input(key):
    st, pats = _pattern_perceptor(key)
    with pytest.raises(ValueError, match="`obs` must be \\[D, 4, 4, 3\\]"):
        refine_decoder(st, pats[:, :3], key=key)
    with pytest.raises(ValueError, match="`obs` must lie in \\[0, 1\\]"):
        refine_decoder(st, pats * 255.0, key=key)
    with pytest.raises(ValueError, match="`steps` must be a positive int"):
        refine_decoder(st, pats, key=key, steps=0)
    with pytest.raises(ValueError, match="`learning_rate` must be > 0"):
        refine_decoder(st, pats, key=key, learning_rate=0.0)
    plain = PerceptorNet(obs_shape=(4, 4, 3), num_outputs=3, conv_features=(16,), hidden=32)
    no_dec = st.replace(params=jax.jit(plain.init)(key, jnp.zeros((1, 4, 4, 3))), network=plain)
    with pytest.raises(ValueError, match="`state` has no decoder"):
        refine_decoder(no_dec, pats, key=key)


def test_stacked_training_resumes_from_a_checkpoint(tmp_path):
    env = ProgramEnv(GridWorld("collect_wood", observation="symbols"), astar_jax("collect_wood"))
    base = dict(num_episodes=4, episode_length=16, hidden=8, autoencode=True, chunk_size=2,
                verbose=False)
    cfg = lambda n, **kw: StackedConfig(train=TrainConfig(iterations=n, **base, **kw),
                                        pretrained_learning_rate=1e-4)
    straight, h = train_stacked(env, key=jax.random.key(0), config=cfg(4))
    train_stacked(env, key=jax.random.key(0),
                  config=cfg(2, checkpoint_dir=str(tmp_path), checkpoint_every=2))
    assert [p.name for p in tmp_path.glob("*.msgpack")] == ["ckpt_2.msgpack"]
    resumed, h2 = train_stacked(env, key=jax.random.key(0),
                                config=cfg(4, checkpoint_dir=str(tmp_path)))
    np.testing.assert_array_equal(h2["iteration"], [3, 4])
    np.testing.assert_allclose(h2["mean_return"], h["mean_return"][2:], rtol=1e-5)
    for a, b in zip(jax.tree_util.tree_leaves(resumed.params),
                    jax.tree_util.tree_leaves(straight.params), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
    with pytest.raises(TypeError, match="StackedConfig"):
        train_stacked(env, key=jax.random.key(0), config=TrainConfig())


def test_confusion_matrices_brute_force():
    rng = np.random.default_rng(0)
    true = rng.integers(0, [5, 4], size=(200, 2))
    pred = rng.integers(0, [5, 4], size=(200, 2))
    mask = rng.integers(0, 2, size=200)
    conf = confusion_matrices(true, pred, (5, 4), mask)
    for i, n in enumerate((5, 4)):
        ref = np.array([[np.sum(mask * (true[:, i] == a) * (pred[:, i] == b)) for b in range(n)]
                        for a in range(n)])
        np.testing.assert_array_equal(conf[i], ref)
    with pytest.raises(ValueError, match="true"):
        confusion_matrices(true, pred[:, :1], (5, 4))


def _learn(iterations, key):
    env = ProgramEnv(GridWorld(observation="symbols"), astar_jax())
    cfg = TrainConfig(iterations=iterations, num_episodes=32, episode_length=12,
                      learning_rate=1e-2, gamma=0.95, hidden=32, autoencode=True,
                      chunk_size=50, verbose=False)
    st, hist = train(env, None, symbols=CategoricalSymbols((5, 5, 4)), key=key, config=cfg)
    return env, st, hist


@pytest.mark.slow
def test_it_starts_learning_to_perceive():
    _, _, hist = _learn(100, jax.random.key(0))
    r = hist["mean_return"]
    assert r[:10].mean() < 4.0 and r[-10:].mean() > r[:10].mean() + 2.0


@pytest.mark.slow
def test_it_learns_to_perceive_from_symbolic_observations():
    """Perceptor gradients with a decoder on one-hot observations reach near-optimal greedy
    returns and ground the position symbols exactly through the A* program."""
    env, st, hist = _learn(300, jax.random.key(0))
    ev = evaluate(env, None, st, key=jax.random.key(1), num_episodes=200, episode_length=12,
                  chunk=200)
    assert ev["mean_return"] > 10.0
    assert min(ev["accuracy"][:2]) > 0.95


@pytest.mark.slow
def test_stacked_training_runs_and_improves():
    env = ProgramEnv(GridWorld("collect_wood", observation="symbols"), astar_jax("collect_wood"))
    cfg = StackedConfig(train=TrainConfig(iterations=150, num_episodes=32, episode_length=16,
                                          learning_rate=1e-2, gamma=0.95, hidden=32,
                                          autoencode=True, chunk_size=50, verbose=False),
                        pretrained_learning_rate=1e-2)
    st, hist = train_stacked(env, key=jax.random.key(0), config=cfg)
    assert hist["mean_return"].shape == (150,) and hist["env_steps"][-1] > 0
    assert hist["mean_return"][-20:].mean() > hist["mean_return"][:20].mean() + 1.0


class _PaddedGoToPose(ProgramEnv):
    """Go to pose on the symbolic view, padded with 10 zeros to collect wood's `[24]`
    observation (the one-hot wood block absent), so its perceptor loads into the stack."""

    def _pad(self, s):
        return s.replace(obs=jnp.concatenate([s.obs, jnp.zeros((10,), s.obs.dtype)]))

    def reset(self, rng):
        return self._pad(super().reset(rng))

    def step(self, state, action):
        return self._pad(super().step(state.replace(obs=state.obs[:14]), action))

    @property
    def observation_size(self):
        return (24,)


@pytest.mark.slow
def test_stacked_perceptors_solve_collect_wood_from_symbolic_observations():
    """Sec. 4.5.3 end to end on the one-hot view: pose perceptor pre-trained on go to pose,
    then stacked with a new wood perceptor (30x lower learning rate for the pose): greedy
    returns within 5% of the optimum (4.87: the perfect-perception A* agent's mean return,
    the perceptor-gridworld suite's 20000-episode estimate) and every symbol grounded. With
    128 episodes per iteration this takes ~400 stacked iterations (with 32, ~3000)."""
    def cfg(iterations, length):
        return TrainConfig(iterations=iterations, num_episodes=128, episode_length=length,
                           learning_rate=1e-2, gamma=0.95, entropy_coef=0.02, hidden=32,
                           chunk_size=50, verbose=False)

    go = _PaddedGoToPose(GridWorld("go_to_pose", observation="symbols"), astar_jax("go_to_pose"))
    pose, _ = train(go, None, symbols=CategoricalSymbols((5, 5, 4)), key=jax.random.key(1),
                    config=cfg(500, 12))
    cw = ProgramEnv(GridWorld("collect_wood", observation="symbols"), astar_jax("collect_wood"))
    stacked = StackedConfig(train=cfg(600, 16), pretrained_learning_rate=1e-2 / 30)
    st, _ = train_stacked(cw, key=jax.random.key(3), pose_params=pose.params, config=stacked)
    ev = evaluate(cw, None, st, key=jax.random.key(4), num_episodes=500, episode_length=16)
    assert ev["mean_return"] > 0.95 * 4.87
    assert min(ev["accuracy"]) > 0.95
