"""Pong env, renderer and detectors: physics known answers, jit/vmap, detectors vs truth."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks import pong
from jaxabs.perceptor.envs.pong import AGENT_VALUE, BALL_VALUE, OPPONENT_VALUE, dynamics
from jaxabs.testing import check_jit_vmap

CFG = pong.PongConfig()


def _sym(ay, oy, bx, by, vx, vy):
    return jnp.asarray([ay, oy, bx, by, vx, vy], jnp.float32)


def _raw(seed):
    return jax.random.key_data(jax.random.key(seed))


def test_reset_shapes_and_info(key):
    env = pong.Pong()
    s = env.reset(key)
    assert s.obs.shape == (32, 32, 4) and s.obs.dtype == jnp.float32
    assert env.observation_size == (32, 32, 4) and env.action_size == 3
    assert s.info["symbols"].shape == (6,)
    np.testing.assert_array_equal(s.info["score"], [0, 0])
    assert float(s.reward) == 0.0 and float(s.done) == 0.0
    # the four stacked frames of a reset are equal to the rendered true state
    for i in range(4):
        np.testing.assert_array_equal(s.obs[:, :, i], env.render(s.info["symbols"]))


def test_action_theta():
    np.testing.assert_array_equal(pong.action_theta(jnp.arange(3)), [0.0, 1.0, -1.0])


def test_agent_paddle_moves_and_is_clipped():
    s = _sym(16.0, 16.0, 16.0, 16.0, 1.0, 0.0)
    out, _, _ = dynamics(s, jnp.float32(0), jnp.float32(1.0), _raw(0), CFG)
    assert float(out[0]) == pytest.approx(17.0)
    out, _, _ = dynamics(s, jnp.float32(0), jnp.float32(-1.0), _raw(0), CFG)
    assert float(out[0]) == pytest.approx(15.0)
    top = _sym(2.6, 16.0, 16.0, 16.0, 1.0, 0.0)
    out, _, _ = dynamics(top, jnp.float32(0), jnp.float32(-1.0), _raw(0), CFG)
    assert float(out[0]) == pytest.approx(CFG.half)


def test_opponent_tracks_ball_with_limited_speed():
    s = _sym(16.0, 10.0, 16.0, 20.0, 1.0, 0.0)
    out, _, _ = dynamics(s, jnp.float32(0), jnp.float32(0), _raw(0), CFG)
    assert float(out[1]) == pytest.approx(10.0 + CFG.opponent_speed)
    s = _sym(16.0, 20.1, 16.0, 20.0, 1.0, 0.0)
    out, _, _ = dynamics(s, jnp.float32(0), jnp.float32(0), _raw(0), CFG)
    assert float(out[1]) == pytest.approx(20.0)


def test_paddle_hit_reflects_with_angle():
    # Ball 0.5 px before contact (centre x 28.5 touches the agent's column 29), moving right.
    s = _sym(16.0, 16.0, 28.0, 17.0, 1.0, 0.0)
    out, _, point = dynamics(s, jnp.float32(0), jnp.float32(0), _raw(0), CFG)
    assert float(point) == 0.0
    # contact at x 28.5, y 17: offset +1 of reach 3 -> vy = 1.5 / 3; vx reversed and sped up
    assert float(out[4]) == pytest.approx(-CFG.speedup * CFG.ball_speed)
    assert float(out[5]) == pytest.approx(CFG.max_vy / 3.0)
    assert float(out[2]) == pytest.approx(28.5 - 0.5 * CFG.speedup)
    # same on the opponent's side (contact at x 3.5)
    # (the opponent first moves 0.5 towards the ball: from 17 to 16.5, offset -1.5)
    s = _sym(16.0, 17.0, 4.0, 15.0, -1.0, 0.0)
    out, _, point = dynamics(s, jnp.float32(0), jnp.float32(0), _raw(0), CFG)
    assert float(point) == 0.0 and float(out[4]) == pytest.approx(CFG.speedup)
    assert float(out[5]) == pytest.approx(-CFG.max_vy / 2.0)


def test_missed_ball_scores_and_serves():
    # the ball passes 10 px below the agent's paddle, then leaves the court: -1
    s = _sym(5.0, 16.0, 28.0, 20.0, 1.0, 0.0)
    out, _, point = dynamics(s, jnp.float32(0), jnp.float32(0), _raw(0), CFG)
    assert float(point) == 0.0 and float(out[2]) > 28.5
    s = _sym(5.0, 16.0, 31.5, 20.0, 1.0, 0.0)
    out, _, point = dynamics(s, jnp.float32(0), jnp.float32(0), _raw(0), CFG)
    assert float(point) == -1.0
    assert float(out[2]) == pytest.approx(16.0) and abs(float(out[4])) == CFG.ball_speed
    s = _sym(5.0, 30.0, 0.5, 5.0, -1.0, 0.0)
    _, _, point = dynamics(s, jnp.float32(0), jnp.float32(0), _raw(0), CFG)
    assert float(point) == 1.0


def test_ball_bounces_off_walls():
    s = _sym(16.0, 16.0, 16.0, 1.0, 1.0, -1.0)
    out, _, _ = dynamics(s, jnp.float32(0), jnp.float32(0), _raw(0), CFG)
    assert float(out[3]) == pytest.approx(1.0) and float(out[5]) == pytest.approx(1.0)


def test_step_and_reset_jit_vmap():
    env = pong.Pong()
    keys = [jax.random.key(i) for i in range(2)]
    check_jit_vmap(env.reset, [(k,) for k in keys])
    states = [env.reset(k) for k in keys]
    check_jit_vmap(env.step, [(states[0], jnp.int32(1)), (states[1], jnp.int32(2))])


def _rollout(env, key, num_games, steps, policy):
    def body(s, k):
        a = policy(s.info["symbols"], k)
        s2 = jax.vmap(env.step)(s, a)
        return s2, (s2.obs[..., -1], s2.info["symbols"], s2.reward, s2.done)

    k0, k1 = jax.random.split(key)
    s = jax.vmap(env.reset)(jax.random.split(k0, num_games))
    return jax.jit(lambda s, ks: jax.lax.scan(body, s, ks))(s, jax.random.split(k1, steps))


def _random(sym, k):
    return jax.random.randint(k, (sym.shape[0],), 0, 3)


def _tracker(sym, k):
    d = sym[:, 3] - sym[:, 0]
    return jnp.where(d > 0.5, 1, jnp.where(d < -0.5, 2, 0)).astype(jnp.int32)


def test_score_bookkeeping_and_absorbing_done(key):
    env = pong.Pong(pong.PongConfig(points_to_win=2))
    s, (_, _, rewards, dones) = _rollout(env, key, 4, 500, _random)
    score = np.asarray(s.info["score"])
    r = np.asarray(rewards)
    np.testing.assert_array_equal((r > 0).sum(0), score[:, 0])
    np.testing.assert_array_equal((r < 0).sum(0), score[:, 1])
    assert np.all(np.asarray(s.done) == 1.0) and np.all(score.max(1) == 2)
    d = np.asarray(dones)
    first = d.argmax(0)
    for g in range(4):  # after done: reward 0, done stays 1
        assert np.all(d[first[g]:, g] == 1.0) and np.all(r[first[g] + 1:, g] == 0.0)


def test_render_objects_and_levels():
    frame = np.asarray(pong.render_frame(_sym(10.3, 20.0, 15.2, 7.9, 1.0, 0.0), CFG))
    assert set(np.unique(frame)) == {0.0, OPPONENT_VALUE, AGENT_VALUE, BALL_VALUE}
    rows = np.nonzero(frame[:, CFG.agent_col] == AGENT_VALUE)[0]
    np.testing.assert_array_equal(rows, np.arange(8, 13))  # 5 rows centred at 10.5
    assert np.sum(frame == OPPONENT_VALUE) == 5 and np.sum(frame == BALL_VALUE) == 1
    assert frame[7, 15] == BALL_VALUE
    # a ball outside the court is not drawn
    out = np.asarray(pong.render_frame(_sym(10.0, 20.0, 32.4, 7.9, 1.0, 0.0), CFG))
    assert np.sum(out == BALL_VALUE) == 0


def test_detect_jit_vmap(key):
    env = pong.Pong()
    frames = [env.reset(k).obs for k in jax.random.split(key, 2)]
    check_jit_vmap(pong.detect, [(f,) for f in frames])


def test_detectors_match_true_state(key):
    """Over random-policy games, every detection is within half a pixel of the true state."""
    env = pong.Pong()
    _, (frames, symbols, _, _) = _rollout(env, key, 6, 300, _random)
    det = jax.vmap(jax.vmap(pong.detect))(frames)
    pos, vis = np.asarray(det.positions), np.asarray(det.visible)
    sym = np.asarray(symbols)
    assert vis[..., :2].all()
    inside = (sym[..., 2] >= 0) & (sym[..., 2] < 32)
    np.testing.assert_array_equal(vis[..., 2], inside)  # ball seen iff in the court
    err_paddles = np.abs(pos[..., :2] - sym[..., :2])
    err_ball = np.abs(pos[..., 2:] - sym[..., 2:4])[inside]
    # the ball can hide one pixel of a paddle only while it passes it after a miss
    assert np.mean(err_paddles <= 0.5 + 1e-5) > 0.995 and err_paddles.max() <= 1.0 + 1e-5
    assert err_ball.max() <= 0.5 + 1e-5
    assert inside.mean() > 0.9


def test_detect_rejects_bad_shape():
    with pytest.raises(ValueError, match="frame"):
        pong.detect(jnp.zeros((4,)))


def test_tracking_beats_opponent_random_loses(key):
    """The game is winnable by following the ball, and a random policy loses."""
    env = pong.Pong(pong.PongConfig(points_to_win=3))
    s_t, _ = _rollout(env, key, 6, 700, _tracker)
    s_r, _ = _rollout(env, key, 6, 700, _random)
    sc_t, sc_r = np.asarray(s_t.info["score"]), np.asarray(s_r.info["score"])
    assert np.mean(sc_t[:, 0] - sc_t[:, 1]) > 1.0
    assert np.mean(sc_r[:, 0] - sc_r[:, 1]) < -1.0


def test_step_move_is_step_with_real_theta(key):
    env = pong.Pong()
    s = env.reset(key)
    for a in range(3):
        pong_a = env.step(s, jnp.int32(a))
        move_a = env.step_move(s, pong.action_theta(jnp.int32(a)))
        np.testing.assert_array_equal(pong_a.info["symbols"], move_a.info["symbols"])
    half = env.step_move(s, jnp.float32(0.5))  # two frames of 0.5 px
    moved = float(half.info["symbols"][0] - s.info["symbols"][0])
    assert moved == pytest.approx(0.5 * CFG.paddle_speed * CFG.frame_skip)
