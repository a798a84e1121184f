"""Trace construction: a recorded game becomes detected symbols and move(theta) actions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks import pong
from benchmarks.pong._trace import _forward_fill


def _tracker_theta(pos):
    """move toward the ball: theta = sign-ish of (ball_y - agent_y) on detected symbols."""
    return jnp.clip(pos[:, 3] - pos[:, 0], -1.0, 1.0)


@pytest.fixture(scope="module")
def game():
    env = pong.Pong(pong.PongConfig(points_to_win=2))
    policy = pong.detector_policy(_tracker_theta)
    return pong.record_game(env, policy, key=jax.random.key(3), max_steps=2000)


def test_record_game_is_one_whole_game(game):
    t = game.frames.shape[0]
    assert 50 < t < 2000
    assert game.symbols.shape == (t, 6) and game.actions.shape == (t,)
    pts_won, pts_lost = int(np.sum(game.rewards > 0)), int(np.sum(game.rewards < 0))
    assert max(pts_won, pts_lost) == 2 and game.score == pts_won - pts_lost
    assert game.rewards[-1] != 0  # the last recorded step wins or loses the final point
    # frames are the rendering of the true state the agent acted on
    env = pong.Pong(pong.PongConfig(points_to_win=2))
    for i in (0, t // 2, t - 1):
        np.testing.assert_array_equal(game.frames[i], env.render(jnp.asarray(game.symbols[i])))


def test_make_trace_detected_symbols_and_thetas(game):
    tr = pong.make_trace(game)
    t = game.frames.shape[0]
    assert set(tr.variables) == set(pong.SYMBOL_NAMES)
    assert all(v.shape == (t, 1) and v.dtype == np.float32 for v in tr.variables.values())
    assert tr.actions == ["move"] * t and tr.thetas.shape == (t, 1)
    # move(1) / move(-1) / move(0) for RIGHT / LEFT / NOOP
    np.testing.assert_array_equal(tr.thetas[:, 0], np.array([0.0, 1.0, -1.0])[game.actions])
    # detections agree with the true state within half a pixel where the ball is in the court
    sym = game.symbols
    inside = (sym[:, 2] >= 0) & (sym[:, 2] < 32)
    np.testing.assert_allclose(tr.variables["agent"][:, 0], sym[:, 0], atol=0.5 + 1e-5)
    np.testing.assert_allclose(tr.variables["opponent"][:, 0], sym[:, 1], atol=0.5 + 1e-5)
    np.testing.assert_allclose(tr.variables["ball-x"][inside, 0], sym[inside, 2], atol=0.5 + 1e-5)
    np.testing.assert_allclose(tr.variables["ball-y"][inside, 0], sym[inside, 3], atol=0.5 + 1e-5)
    # the policy was a function of the detected symbols: the trace explains it exactly
    pos = np.concatenate([tr.variables[n] for n in pong.SYMBOL_NAMES], axis=1)
    expected = np.asarray(pong.nearest_action(_tracker_theta(jnp.asarray(pos))))
    assert np.mean(expected == game.actions) > 0.97  # except where the ball was hidden


def test_forward_fill_known_answer():
    vals = jnp.asarray([[1.0], [2.0], [3.0], [4.0], [5.0]])
    seen = jnp.asarray([False, True, False, False, True])
    np.testing.assert_array_equal(_forward_fill(vals, seen)[:, 0], [2.0, 2.0, 2.0, 2.0, 5.0])


def test_nearest_action():
    th = jnp.asarray([-2.0, -0.6, -0.4, 0.0, 0.49, 0.51, 3.0])
    np.testing.assert_array_equal(pong.nearest_action(th), [2, 2, 0, 0, 0, 1, 1])


def test_make_trace_rejects_empty(game):
    bad = game._replace(frames=game.frames[:0])
    with pytest.raises(ValueError, match="frames"):
        pong.make_trace(bad)


def test_to_pm_trace(game):
    pm = pytest.importorskip("jaxabs.pimachine")
    if not hasattr(pm, "Trace"):
        pytest.skip("the pi-machine core (pm.Trace) is not in this tree")
    tr = pong.to_pm_trace(pong.make_trace(game))
    assert isinstance(tr, pm.Trace) and tr.length == game.frames.shape[0]
    assert tr.var_dims == {n: 1 for n in pong.SYMBOL_NAMES}
    tr4 = pong.to_pm_trace(pong.make_trace(game), names=pong.POSITION_NAMES)
    assert tr4.var_dims == {n: 1 for n in pong.POSITION_NAMES}
    with pytest.raises(ValueError, match="names"):
        pong.to_pm_trace(pong.make_trace(game), names=["paddle"])


def test_detector_policy_modes():
    obs = jnp.zeros((2, 32, 32, 4))
    theta = lambda pos: jnp.asarray([0.3, -0.2])  # noqa: E731
    np.testing.assert_array_equal(pong.detector_policy(theta)(None, obs), [0, 0])
    np.testing.assert_array_equal(pong.detector_policy(theta, mode="sign")(None, obs), [1, 2])
    np.testing.assert_allclose(pong.detector_policy(theta, mode="continuous")(None, obs),
                               [0.3, -0.2])
    with pytest.raises(ValueError, match="mode"):
        pong.detector_policy(theta, mode="soft")


def test_make_trace_approaching_context(game):
    full = pong.make_trace(game)
    app = pong.make_trace(game, context="approaching")
    keep = full.variables["ball-vx"][:, 0] > 0
    assert 0 < len(app.actions) == keep.sum() < len(full.actions)
    np.testing.assert_array_equal(app.variables["ball-y"], full.variables["ball-y"][keep])
    np.testing.assert_array_equal(app.thetas, full.thetas[keep])
    # where kept, the true ball velocity points at the agent (except at hits and serves)
    assert np.mean(game.symbols[keep, 4] > 0) > 0.9
    with pytest.raises(ValueError, match="context"):
        pong.make_trace(game, context="late")


def test_trace_motion_matches_true_velocity(game):
    """ball-vx / ball-vy are the ball's steps between frames: frame_skip x its velocity."""
    tr = pong.make_trace(game)
    sym = game.symbols
    v = np.concatenate([tr.variables["ball-vx"], tr.variables["ball-vy"]], axis=1)
    assert v.dtype == np.float32 and not v[0].any()  # the first stack repeats one frame
    d_true = sym[1:, 2:4] - sym[:-1, 2:4]
    # steps without a hit, bounce or serve: the true displacement is 2 x (vx, vy)
    smooth = np.all(np.abs(d_true - 2 * sym[:-1, 4:6]) < 1e-4, axis=1)
    smooth &= (sym[:-1, 2] > 1) & (sym[1:, 2] < 31)
    assert smooth.mean() > 0.7
    np.testing.assert_allclose(v[1:][smooth], d_true[smooth], atol=1.0 + 1e-5)
    # serves (jumps back to the centre) are not motion
    serve = np.abs(sym[1:, 2] - sym[:-1, 2]) > 5
    assert serve.any() and not v[1:][serve].any()


def test_detect_symbols_is_detect_plus_motion(game):
    """The policy's detector sees what the trace records: stack = (previous, newest) frame."""
    tr = pong.make_trace(game)
    t = int(np.argmax(np.abs(tr.variables["ball-vy"][:, 0]) > 0.5))
    assert t > 0
    obs = jnp.stack([game.frames[t - 1], game.frames[t - 1], game.frames[t - 1],
                     game.frames[t]], axis=-1)
    got = np.asarray(jax.jit(pong.detect_symbols)(obs))
    want = np.array([tr.variables[n][t, 0] for n in pong.SYMBOL_NAMES])
    np.testing.assert_allclose(got, want, atol=1e-5)
    with pytest.raises(ValueError, match="obs"):
        pong.detect_symbols(jnp.zeros((32, 32, 1)))
