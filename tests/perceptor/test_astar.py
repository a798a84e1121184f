"""A* program: host A* == pure-JAX min-plus planner on every state, optimality vs BFS."""

import collections
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import HostProgramError, host_program_errors
from jaxabs.perceptor.programs._astar import (
    AT_GOAL_ACTION,
    PICK_ACTION,
    action_order,
    astar,
    astar_jax,
    plan,
)
from jaxabs.testing import TraceCounter

POSES = list(itertools.product(range(5), range(5), range(4)))
GO_ROWS = np.array([p + g for p in POSES for g in POSES], np.int32)  # [10000, 6]
WOOD_ROWS = np.array([p + (xw, yw) for p in POSES for xw in range(5) for yw in range(5)],
                     np.int32)  # [2500, 5]
MOVES = ((0, 1), (1, 0), (0, -1), (-1, 0))


def _step(pose, a, wood):
    x, y, h = pose
    if a < 4:
        nx, ny = x + MOVES[a][0], y + MOVES[a][1]
        if not (0 <= nx < 5 and 0 <= ny < 5) or (nx, ny) == wood:
            return pose
        return (nx, ny, h)
    return (x, y, (h + a - 3) % 4)


def _bfs_to_goals(goals, wood):
    """Distances to the goal set by BFS on the reversed graph (a brute-force reference)."""
    preds = collections.defaultdict(list)
    for p in POSES:
        for a in range(7):
            preds[_step(p, a, wood)].append(p)
    dist = {g: 0 for g in goals}
    queue = collections.deque(goals)
    while queue:
        q = queue.popleft()
        for p in preds[q]:
            if p not in dist:
                dist[p] = dist[q] + 1
                queue.append(p)
    return dist


def _reference(row, task):
    """First action (in `action_order`) of a shortest path, from BFS distances."""
    start = tuple(int(v) for v in row[:3])
    if task == "go_to_pose":
        goals, wood = [tuple(int(v) for v in row[3:6])], None
        at_goal = AT_GOAL_ACTION
    else:
        wood = (int(row[3]), int(row[4]))
        goals = [(wood[0] - dx, wood[1] - dy, h) for h, (dx, dy) in enumerate(MOVES)
                 if 0 <= wood[0] - dx < 5 and 0 <= wood[1] - dy < 5]
        at_goal = PICK_ACTION
    dist = _bfs_to_goals(goals, wood)
    if dist[start] == 0:
        return at_goal, 0
    for a in action_order(row):
        nxt = _step(start, a, wood)
        if nxt != start and dist.get(nxt, 10**9) == dist[start] - 1:
            return a, dist[start]
    raise AssertionError("no shortest-path action")


def test_action_order_prefers_the_larger_gap():
    assert action_order((0, 0, 0, 3, 1, 0))[:2] == (1, 3)  # |dx| = 3 > |dy| = 1
    assert action_order((0, 0, 0, 1, 1, 0))[:2] == (0, 2)
    assert sorted(action_order((0, 0, 0, 4, 0))) == list(range(7))
    assert plan((0, 0, 0, 3, 1, 0)) == (1, 4)  # east first
    assert plan((0, 0, 0, 1, 3, 0)) == (0, 4)  # north first


def test_plan_examples():
    assert plan((0, 0, 0, 2, 0, 0)) == (1, 2)  # two moves east
    assert plan((0, 0, 0, 0, 0, 2)) == (5, 1)  # rotate 180 in place
    assert plan((1, 1, 3, 1, 1, 3)) == (AT_GOAL_ACTION, 0)
    assert plan((2, 2, 1, 3, 2), "collect_wood") == (PICK_ACTION, 0)
    assert plan((4, 2, 3, 2, 2), "collect_wood") == (3, 1)  # one step west, then pick
    # The block is an obstacle: from (1, 2) facing east to reach the east side of (2, 2).
    action, cost = plan((1, 2, 1, 2, 2), "collect_wood")
    assert (action, cost) == (PICK_ACTION, 0)
    assert plan((1, 2, 0, 2, 2), "collect_wood") == (4, 1)  # rotate to face east


@pytest.mark.parametrize("task,rows", [("go_to_pose", GO_ROWS[::7]), ("collect_wood", WOOD_ROWS)])
def test_host_astar_matches_bfs_reference(task, rows):
    for row in rows:
        assert plan(tuple(row.tolist()), task) == _reference(row, task), row


@pytest.mark.parametrize("task,rows", [("go_to_pose", GO_ROWS), ("collect_wood", WOOD_ROWS)])
def test_host_astar_equals_jax_planner_on_every_state(task, rows):
    host = np.asarray(jax.jit(astar(task))(jnp.asarray(rows)))
    pure = np.asarray(jax.jit(astar_jax(task))(jnp.asarray(rows)))
    np.testing.assert_array_equal(host, pure)
    assert host.dtype == np.int32 and host.min() >= 0 and host.max() <= 7


def test_host_program_one_call_per_step_under_vmap_and_scan():
    prog = astar()
    rows = jnp.asarray(GO_ROWS[:64].reshape(4, 16, 6))

    def rollout(r):
        def body(r, _):  # the input changes every step, so the call cannot be hoisted
            return jnp.roll(r, 1, axis=1), jax.vmap(prog)(r)

        return jax.lax.scan(body, r, None, length=3)[1]

    out = jax.jit(rollout)(rows)
    assert out.shape == (3, 4, 16)
    assert prog.calls == 3
    np.testing.assert_array_equal(np.asarray(out[0]),
                                  np.asarray(astar_jax()(rows.reshape(64, 6))).reshape(4, 16))


def test_astar_jax_jit_vmap_no_retrace():
    counter = TraceCounter(astar_jax("collect_wood"))
    jitted = jax.jit(counter)
    rows = jnp.asarray(WOOD_ROWS[:64])
    first = np.asarray(jitted(rows))
    second = np.asarray(jitted(jnp.asarray(WOOD_ROWS[64:128])))
    assert counter.count == 1
    batched = jax.jit(jax.vmap(astar_jax("collect_wood")))(rows.reshape(4, 16, 5))
    np.testing.assert_array_equal(np.asarray(batched).reshape(-1), first)
    ref = [plan(tuple(r), "collect_wood")[0] for r in WOOD_ROWS[64:128].tolist()]
    np.testing.assert_array_equal(second, ref)


def test_bad_inputs():
    with pytest.raises(ValueError, match="task"):
        astar("swim")
    with pytest.raises(ValueError, match="rows"):
        astar_jax()(jnp.zeros((3, 5), jnp.int32))
    with pytest.raises(HostProgramError, match=r"^host program 'astar' raised ValueError: "
                       r"astar\('collect_wood'\): rows must be \[B, 5\], got \(3, 6\)"):
        with host_program_errors():
            jax.jit(astar("collect_wood"))(jnp.zeros((3, 6), jnp.int32))
