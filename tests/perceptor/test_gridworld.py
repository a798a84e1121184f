"""GridWorld env and its 2.5D renderer: distinct renders, occlusion, rewards, pick stochasticity."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs.perceptor.envs._gridworld import OPTIMAL_RETURN_GO_TO_POSE, GridWorld
from jaxabs.perceptor.envs._gridworld_render import GridRenderSpec, render_grid
from jaxabs.perceptor.programs._astar import astar_jax
from jaxabs.testing import check_jit_vmap

POSES = np.array(list(itertools.product(range(5), range(5), range(4))), np.int32)  # [100, 3]
_render_chunk = jax.jit(jax.vmap(lambda s: render_grid(s)))


def _render_batch(rows, chunk=100):
    """Renders `rows [M, 3|5]` in fixed-size chunks (one compile per symbol length)."""
    rows = np.asarray(rows)
    pad = (-len(rows)) % chunk
    padded = np.concatenate([rows, np.repeat(rows[:1], pad, 0)])
    out = [np.asarray(_render_chunk(jnp.asarray(padded[i:i + chunk])))
           for i in range(0, len(padded), chunk)]
    return np.concatenate(out)[: len(rows)]


def _wood_rows(poses, cells):
    return np.array([[*p, xw, yw] for p in poses for (xw, yw) in cells
                     if (xw, yw) != (p[0], p[1])], np.int32)


def _distinct(images) -> int:
    flat = np.asarray(images).reshape(len(images), -1)
    return len(np.unique(np.round(flat, 4), axis=0))


def test_render_shape_and_range():
    img = render_grid(jnp.array([2, 0, 1]))
    assert img.shape == GridRenderSpec().shape == (64, 64, 3)
    assert img.dtype == jnp.float32
    assert float(img.min()) >= 0.0 and float(img.max()) <= 1.0


def test_every_pose_renders_distinctly():
    assert _distinct(_render_batch(POSES)) == 100


CELLS = [(x, y) for x in range(5) for y in range(5)]


def test_collect_wood_states_render_distinctly():
    """Every pose with the block in a back and a front cell, and every block cell next to
    four poses (including the block right in front of / behind the agent)."""
    rows = np.unique(np.concatenate([_wood_rows(POSES, [(2, 4), (1, 0)]),
                                     _wood_rows(POSES[[36, 37, 38, 43]], CELLS)]), axis=0)
    assert _distinct(_render_batch(rows)) == len(rows)


@pytest.mark.slow
def test_every_collect_wood_state_renders_distinctly():
    rows = _wood_rows(POSES, CELLS)  # [2400, 5]
    assert rows.shape == (2400, 5)
    assert _distinct(_render_batch(rows)) == 2400


def test_goal_arrow_renders_each_goal_distinctly():
    pose = jnp.array([0, 0, 0])
    goals = jnp.asarray([g for g in POSES if (g[0], g[1]) != (0, 0)])
    imgs = jax.vmap(lambda g: render_grid(pose, g))(goals)
    assert _distinct(imgs) == len(goals) == 96
    assert not np.allclose(np.asarray(imgs[0]), np.asarray(render_grid(pose)))


def test_occlusion_near_object_hides_far_one():
    spec = GridRenderSpec()
    behind = np.asarray(render_grid(jnp.array([2, 2, 0, 2, 1])))  # wood in front of agent
    alone = np.asarray(render_grid(jnp.array([2, 2, 0, 4, 4])))
    wood_only = np.asarray(render_grid(jnp.array([0, 4, 0, 2, 1])))
    # The agent's feet (bottom centre of its front face) are hidden by the wood block.
    col = spec.margin + int(2.5 * spec.cell)
    feet = spec.ground_top + 3 * spec.depth - 3
    np.testing.assert_allclose(behind[feet, col], wood_only[feet, col])
    assert not np.allclose(alone[feet, col], behind[feet, col])
    # Its head stays visible: the top rows of the agent are as without the wood.
    top = spec.ground_top + 3 * spec.depth - int(0.2 * spec.depth) - spec.agent_height - 2
    np.testing.assert_allclose(behind[top, col], alone[top, col])


SMALL = GridRenderSpec(cell=6, depth=5, agent_height=7, wood_height=5, margin=1, ground_top=10)


def test_render_jit_vmap():
    assert SMALL.shape == (36, 32, 3)
    check_jit_vmap(lambda s: render_grid(s, None, SMALL), [(jnp.array([1, 2, 3, 4, 0]),),
                                                            (jnp.array([3, 0, 1, 0, 4]),)])


def test_reset_distribution():
    env = GridWorld(observation="symbols")
    s = jax.vmap(env.reset)(jax.random.split(jax.random.key(1), 2000))
    sym, goal = np.asarray(s.info["symbols"]), np.asarray(s.info["goal"])
    assert sym.shape == (2000, 3) and goal.shape == (2000, 3)
    assert np.all((sym[:, 0] != goal[:, 0]) | (sym[:, 1] != goal[:, 1]))
    assert set(np.unique(sym[:, 2])) == {0, 1, 2, 3} and sym.min() >= 0 and sym.max() <= 4
    cw = GridWorld("collect_wood", observation="symbols")
    s = jax.vmap(cw.reset)(jax.random.split(jax.random.key(2), 2000))
    sym = np.asarray(s.info["symbols"])
    assert sym.shape == (2000, 5) and s.info["goal"].shape == (2000, 0)
    assert np.all((sym[:, 0] != sym[:, 3]) | (sym[:, 1] != sym[:, 4]))
    # Agent cell roughly uniform over the 25 cells (2000 / 25 = 80 each).
    counts = np.bincount(sym[:, 0] + 5 * sym[:, 1], minlength=25)
    assert counts.min() > 40 and counts.max() < 130


def _state(env, symbols, goal):
    s = env.reset(jax.random.key(0))
    info = dict(s.info)
    info["symbols"] = jnp.asarray(symbols, jnp.int32)
    info["goal"] = jnp.asarray(goal, jnp.int32).reshape((-1,))
    return s.replace(obs=env.render(info["symbols"], info["goal"]), info=info)


def test_symbolic_observation_is_one_hot():
    env = GridWorld(show_goal=True, observation="symbols")
    s = _state(env, [1, 2, 3], [4, 0, 1])
    assert env.observation_size == (28,) and s.obs.shape == (28,)
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(s.obs)),
                                  [1, 5 + 2, 10 + 3, 14 + 4, 19 + 0, 24 + 1])


def test_go_to_pose_step_rewards():
    env = GridWorld()
    step = jax.jit(env.step)
    s = _state(env, [0, 0, 0], [2, 0, 1])
    s1 = step(s, 1)  # east: closer
    assert float(s1.reward) == pytest.approx(0.5) and s1.info["symbols"].tolist() == [1, 0, 0]
    s2 = step(s1, 3)  # west: farther
    assert float(s2.reward) == pytest.approx(-0.5)
    s3 = step(s2, 2)  # south: off the grid, stays
    assert float(s3.reward) == pytest.approx(-0.5) and s3.info["symbols"].tolist() == [0, 0, 0]
    s4 = step(step(s3, 1), 1)  # reach the goal position with the wrong heading
    assert float(s4.reward) == pytest.approx(0.5 + 5.0) and float(s4.done) == 0.0
    s5 = step(step(s4, 3), 1)  # leave and come back: no second +5
    assert float(s5.reward) == pytest.approx(0.5)
    s6 = step(s5, 4)  # rotate 90 deg clockwise to east: goal pose, +5, done
    assert float(s6.reward) == pytest.approx(-0.5 + 5.0) and float(s6.done) == 1.0
    s7 = step(s6, 0)  # absorbing
    assert float(s7.reward) == 0.0 and float(s7.done) == 1.0
    assert s7.info["symbols"].tolist() == s6.info["symbols"].tolist()
    np.testing.assert_array_equal(np.asarray(s7.obs), np.asarray(s6.obs))


def test_rotations_and_arrival_with_right_heading():
    env = GridWorld()
    s = _state(env, [1, 1, 0], [1, 2, 0])
    assert [int(env.step(s, a).info["symbols"][2]) for a in (4, 5, 6)] == [1, 2, 3]
    s1 = env.step(s, 0)  # arrive with the goal heading: +1 -0.5 +5 +5
    assert float(s1.reward) == pytest.approx(10.5) and float(s1.done) == 1.0


def test_optimal_mean_return_is_exact():
    """A* on the true pose from every (start, goal) pair: the mean return is 271/24."""
    env = GridWorld(observation="symbols")
    prog = astar_jax()
    pairs = np.array([[*p, *g] for p in POSES for g in POSES if (p[0], p[1]) != (g[0], g[1])],
                     np.int32)
    s0 = jax.vmap(lambda r: _state(env, r[:3], r[3:]))(jnp.asarray(pairs))

    def body(s, _):
        a = prog(jnp.concatenate([s.info["symbols"], s.info["goal"]], -1))
        s = jax.vmap(env.step)(s, a)
        return s, s.reward

    _, rewards = jax.jit(lambda s: jax.lax.scan(body, s, None, length=12))(s0)
    returns = np.asarray(rewards.sum(0))
    d = np.abs(pairs[:, 0] - pairs[:, 3]) + np.abs(pairs[:, 1] - pairs[:, 4])
    wrong = pairs[:, 2] != pairs[:, 5]
    np.testing.assert_allclose(returns, 0.5 * d + 10.0 - 0.5 * wrong, atol=1e-5)
    assert returns.mean() == pytest.approx(OPTIMAL_RETURN_GO_TO_POSE, abs=1e-4)


def test_pick_is_stochastic_with_probability_half():
    env = GridWorld("collect_wood", observation="symbols")
    s = _state(env, [2, 2, 1, 3, 2], [])  # facing east, block to the east

    def pick(k):
        info = dict(s.info)
        info["rng"] = k
        return env.step(s.replace(info=info), 7)

    out = jax.jit(jax.vmap(pick))(jax.random.split(jax.random.key(3), 2000))
    done = np.asarray(out.done)
    rate = done.mean()
    assert abs(rate - 0.5) < 3 * np.sqrt(0.25 / 2000)
    np.testing.assert_allclose(np.asarray(out.reward), np.where(done > 0, 4.5, -0.5))
    # Picking while not facing the block never succeeds.
    s_away = _state(env, [2, 2, 0, 3, 2], [])
    fails = jax.vmap(lambda k: env.step(s_away.replace(info={**s_away.info, "rng": k}), 7))(
        jax.random.split(jax.random.key(4), 200))
    assert float(fails.done.max()) == 0.0


def test_collect_wood_block_is_an_obstacle_and_rewards():
    env = GridWorld("collect_wood")
    s = _state(env, [2, 2, 0, 3, 2], [])
    s1 = env.step(s, 1)  # east into the block: stays
    assert s1.info["symbols"].tolist() == [2, 2, 0, 3, 2] and float(s1.reward) == -0.5
    s2 = env.step(s, 3)  # west: farther from the block
    assert float(s2.reward) == -0.5
    s3 = env.step(s2, 1)  # back east: closer
    assert float(s3.reward) == 0.5


def test_truncation_at_max_steps():
    env = GridWorld(max_steps=3, observation="symbols")
    s = _state(env, [0, 0, 0], [4, 4, 2])
    for _ in range(3):
        s = env.step(s, 2)
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 1.0


def test_bad_arguments():
    with pytest.raises(ValueError, match="task"):
        GridWorld("fly")
    with pytest.raises(ValueError, match="max_steps"):
        GridWorld(max_steps=0)
    with pytest.raises(ValueError, match="show_goal"):
        GridWorld("collect_wood", show_goal=True)
    with pytest.raises(ValueError, match="observation"):
        GridWorld(observation="depth")
    with pytest.raises(ValueError, match="symbols"):
        render_grid(jnp.zeros((4,), jnp.int32))
