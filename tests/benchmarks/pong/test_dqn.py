"""DQN pieces: the patch-conv network, the replay buffer, one update, checkpoints."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks import pong
from benchmarks.pong._dqn import space_to_depth

SMALL = pong.DQNConfig(num_envs=2, buffer_size=5, batch_size=4, learning_starts=2,
                       target_every=3, features=(4, 8), hidden=16)


def test_space_to_depth_dense_equals_strided_conv(key):
    """Our 2x2/stride-2 layer is the same function as flax's Conv with those settings."""
    x = jax.random.normal(key, (2, 8, 8, 3))
    conv = nn.Conv(5, (2, 2), strides=(2, 2), padding="VALID")
    p = conv.init(jax.random.key(1), x)
    k = p["params"]["kernel"]  # [2, 2, 3, 5] (kh, kw, cin, cout)
    dense_w = k.reshape(12, 5)  # row order (kh, kw, cin) = space_to_depth's channel order
    ours = space_to_depth(x) @ dense_w + p["params"]["bias"][None, None, None, :]
    np.testing.assert_allclose(ours, conv.apply(p, x), rtol=1e-5, atol=1e-5)


def test_qnetwork_shapes(key):
    net = pong.QNetwork(features=(4, 8), hidden=16)
    params = net.init(key, jnp.zeros((1, 32, 32, 4)))
    assert net.apply(params, jnp.zeros((5, 32, 32, 4))).shape == (5, 3)
    assert net.apply(params, jnp.zeros((32, 32, 4))).shape == (3,)


def test_update_buffer_round_robin_next_obs_and_target_copies(key):
    """One compiled update: the replay buffer, the next-stack frames, the target network."""
    env = pong.Pong()
    _, init, update = pong.make_dqn(env, SMALL)
    step = jax.jit(update)
    s = init(key)
    leaf = lambda t: np.asarray(jax.tree_util.tree_leaves(t)[0])  # noqa: E731
    obs_seen, frames_next, same_target = [], [], []
    for _ in range(4):  # 8 transitions into a buffer of 5
        obs_seen.append(np.asarray(jnp.round(s.env_state.obs * 255)).astype(np.uint8))
        s, m = step(s)
        frames_next.append(np.asarray(jnp.round(s.env_state.obs[..., -1] * 255)))
        same_target.append(np.array_equal(leaf(s.target_params), leaf(s.params)))
    b = s.buffer
    assert int(b.size) == 5 and int(b.pos) == 8 % 5
    flat_obs = np.concatenate(obs_seen)  # transition i was written at row i % 5
    for i in range(3, 8):
        np.testing.assert_array_equal(np.asarray(b.obs[i % 5]), flat_obs[i])
        np.testing.assert_array_equal(np.asarray(b.next_frame[i % 5]),
                                      np.concatenate(frames_next)[i])
    assert int(s.step) == 4
    assert np.isfinite(float(m["loss"]))  # learning started after 2 updates
    # no learning in updates 1-2 (params = target); learning from update 3, copy at update 3
    assert same_target == [True, True, True, False]


def test_checkpoint_roundtrip(key, tmp_path):
    env = pong.Pong()
    net = pong.QNetwork(features=(4, 8), hidden=16)
    params = net.init(key, jnp.zeros((1, 32, 32, 4)))
    pong.save_dqn(tmp_path / "q.msgpack", params, SMALL, step=7)
    net2, params2, step = pong.load_dqn(tmp_path / "q.msgpack", env, features=(4, 8), hidden=16)
    assert step == 7 and net2 == net
    obs = jax.random.uniform(key, (3, 32, 32, 4))
    np.testing.assert_allclose(net.apply(params2, obs), net.apply(params, obs), rtol=2e-2,
                               atol=2e-2)  # float16 on disk
    with pytest.raises(ValueError):
        pong.load_dqn(tmp_path / "q.msgpack", env)  # the default architecture differs


@pytest.mark.slow
def test_train_runs_and_checkpoint_roundtrip(key, tmp_path):
    env = pong.Pong()
    state, hist = pong.train(env, SMALL, key=key, num_updates=6, chunk_size=3, verbose=False,
                             checkpoint_dir=tmp_path)
    assert hist["points_won"].shape == (6,) and int(state.step) == 6
    assert (tmp_path / "ckpt_6.msgpack").is_file()
    net, params, step = pong.load_dqn(tmp_path / "ckpt_6.msgpack", env, features=(4, 8),
                                      hidden=16)
    assert step == 6 and net.features == (4, 8) and net.hidden == 16
    obs = jax.random.uniform(key, (3, 32, 32, 4))
    q_ref = net.apply(state.params, obs)
    np.testing.assert_allclose(net.apply(params, obs), q_ref, rtol=2e-2, atol=2e-2)  # float16
    with pytest.raises(ValueError):
        pong.load_dqn(tmp_path / "ckpt_6.msgpack", env)  # default architecture differs


def test_learning_curve_known_answer():
    hist = {"points_won": np.array([1, 0, 0, 1, 1, 1.0]),
            "points_lost": np.array([1, 1, 0, 0, 0, 1.0])}
    c = pong.learning_curve(hist, num_envs=4, window=3)
    assert c["updates"] == [3, 6] and c["env_steps"] == [12, 24]
    np.testing.assert_allclose(c["score21"], [-7.0, 10.5])


def test_diverged_parameters_stop_training_naming_the_kept_checkpoint(tmp_path):
    from benchmarks.pong._dqn import _stop_if_diverged

    good = {"w": np.ones((2, 2), np.float32), "step": np.array(3, np.int32)}
    _stop_if_diverged("dqn.train", 5, good, None)  # finite: nothing happens
    bad = {"w": np.array([[1.0, np.nan]], np.float32), "step": np.array(3, np.int32)}
    with pytest.raises(ValueError, match=r"dqn.train: training diverged: the Q-network's "
                       r"parameters became non-finite by update 10; training stopped, last good "
                       r"checkpoint kept: .*ckpt_5.msgpack"):
        _stop_if_diverged("dqn.train", 10, bad, tmp_path / "ckpt_5.msgpack")
    with pytest.raises(ValueError, match=r"\(no checkpoint written\)"):
        _stop_if_diverged("dqn.train", 10, {"w": np.array([np.inf], np.float32)}, None)


@pytest.mark.slow
def test_train_stops_before_checkpointing_a_diverged_state(key, tmp_path):
    env = pong.Pong()
    state, _ = pong.train(env, SMALL, key=key, num_updates=3, chunk_size=3, verbose=False,
                          checkpoint_dir=tmp_path)
    nan = state._replace(params=jax.tree_util.tree_map(lambda x: x * jnp.nan, state.params))
    with pytest.raises(ValueError, match="training diverged"):
        pong.train(env, SMALL, key=key, num_updates=3, chunk_size=3, verbose=False,
                   checkpoint_dir=tmp_path, state=nan)
    assert sorted(p.name for p in tmp_path.glob("ckpt_*")) == ["ckpt_3.msgpack"]
