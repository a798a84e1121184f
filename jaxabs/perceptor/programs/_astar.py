"""The thesis's A* task program for the grid world (sec. 4.5.2.2), on the host and in pure JAX.

Letters: B batch, S symbols + goal (6 for go to pose, 5 for collect wood), N = 100
search states `(x, y, heading)`.

The planner searches the graph of poses `(x, y, heading)` of the 5x5 world
(`GridWorld`'s actions: 4 moves that keep the heading, 3 in-place rotations, all
of cost 1) for a shortest path to the goal and returns the path's first action.

- go to pose: the input row is `[x, y, heading, gx, gy, gheading]` (perceived
  pose, then the goal the program knows); the goal is that pose. If the
  perceived pose already is the goal the program returns `AT_GOAL_ACTION` (0).
- collect wood: the input row is `[x, y, heading, x_w, y_w]`; the wood cell is
  an obstacle and the goals are the poses next to it that face it. At a goal
  the program returns the pick action (7).

Shortest paths are not unique; both planners break ties the same way, so they
agree exactly: among the first actions of all shortest paths they return the
first in `action_order(row)`, which lists the two moves along the axis with the
larger remaining gap to the target cell (the goal, or the wood block) first,
then the two other moves, then the rotations. Paths thus run roughly
diagonally and every perceived symbol matters along the way (with a fixed
order, say "north first", `x` would only be used once `y` is right).

`astar()` is a plain-Python A* (binary heap, Manhattan heuristic to the goal
cells, consistent hence optimal; labels `(cost, first action)` compared
lexicographically, and the search runs until the frontier's f exceeds the
optimal cost so ties are resolved completely), wrapped with `host_program`
(one host call per time step for the whole batch; plans are memoised per
distinct input row). `astar_jax()` is the fast path: batched single-target
shortest paths by min-plus relaxation (Bellman-Ford) on the 100-state graph.

References: thesis sec. 4.5.2.2, 4.5.3.1; python-astar (the thesis's planner,
whose default heuristic is infinite: we pass the Manhattan distance).
"""

from __future__ import annotations

import functools
import heapq
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs._host_program import HostProgram, host_program
from jaxabs.perceptor.envs._gridworld import MOVES, NUM_HEADINGS
from jaxabs.perceptor.envs._gridworld_render import GRID_SIZE

__all__ = ["AT_GOAL_ACTION", "PICK_ACTION", "action_order", "astar", "astar_jax", "plan"]

AT_GOAL_ACTION = 0
"""Go to pose: the action returned when the perceived pose already is the goal."""
PICK_ACTION = 7
NUM_MOVE_ACTIONS = 7  # 4 moves + 3 rotations
NUM_STATES = GRID_SIZE * GRID_SIZE * NUM_HEADINGS
_TASKS = ("go_to_pose", "collect_wood")


def _succ(pose: tuple[int, int, int], action: int, wood) -> tuple[int, int, int]:
    x, y, h = pose
    if action < 4:
        nx, ny = x + MOVES[action][0], y + MOVES[action][1]
        if not (0 <= nx < GRID_SIZE and 0 <= ny < GRID_SIZE) or (wood is not None
                                                                 and (nx, ny) == wood):
            return pose
        return (nx, ny, h)
    return (x, y, (h + action - 3) % NUM_HEADINGS)


def _goals(row: tuple[int, ...], task: str) -> frozenset:
    if task == "go_to_pose":
        return frozenset({tuple(row[3:6])})
    xw, yw = row[3], row[4]
    out = set()
    for h, (dx, dy) in enumerate(MOVES):
        gx, gy = xw - dx, yw - dy
        if 0 <= gx < GRID_SIZE and 0 <= gy < GRID_SIZE:
            out.add((gx, gy, h))
    return frozenset(out)


def action_order(row) -> tuple[int, ...]:
    """Tie-breaking order of the 7 move/rotate actions for an input row (see module doc)."""
    dx, dy = abs(int(row[3]) - int(row[0])), abs(int(row[4]) - int(row[1]))
    return (1, 3, 0, 2, 4, 5, 6) if dx > dy else (0, 2, 1, 3, 4, 5, 6)


@functools.lru_cache(maxsize=1 << 16)
def plan(row: tuple[int, ...], task: str = "go_to_pose") -> tuple[int, int]:
    """A* from the pose in `row` to the task's goal: `(first action, path cost)`.

    Args:
        row: `(x, y, heading, gx, gy, gheading)` (go to pose) or
            `(x, y, heading, x_w, y_w)` (collect wood), ints (0-based).
        task: `"go_to_pose"` or `"collect_wood"`.

    Returns:
        The first action, in `action_order(row)`, among the first actions of all
        shortest paths (`AT_GOAL_ACTION` / `PICK_ACTION` at the goal, with cost 0),
        and the path cost.

    Example:
        >>> plan((0, 0, 0, 2, 0, 0))
        (1, 2)
    """
    row = tuple(int(v) for v in row)
    start = row[:3]
    wood = (row[3], row[4]) if task == "collect_wood" else None
    goals = _goals(row, task)
    if start in goals:
        return (AT_GOAL_ACTION if task == "go_to_pose" else PICK_ACTION), 0
    cells = [(g[0], g[1]) for g in goals]

    def heuristic(p):  # Manhattan distance to the nearest goal cell (consistent)
        return min(abs(p[0] - cx) + abs(p[1] - cy) for cx, cy in cells)

    rank = {a: i for i, a in enumerate(action_order(row))}
    best = {start: (0, -1)}  # pose -> (cost, rank of the first action)
    heap = [(heuristic(start), 0, -1, start)]
    found = None  # (cost, first action)
    while heap:
        f, g, first, pose = heapq.heappop(heap)
        if found is not None and f > found[0]:
            break
        if best[pose] != (g, first):
            continue  # stale entry
        if pose in goals:
            if found is None or (g, first) < found:
                found = (g, first)
            continue
        for a in range(NUM_MOVE_ACTIONS):
            nxt = _succ(pose, a, wood)
            if nxt == pose:
                continue
            label = (g + 1, rank[a] if pose == start else first)
            if nxt not in best or label < best[nxt]:
                best[nxt] = label
                heapq.heappush(heap, (label[0] + heuristic(nxt), label[0], label[1], nxt))
    if found is None:
        raise ValueError(f"plan: no path from {start} to {sorted(goals)}.")
    return action_order(row)[found[1]], found[0]


def _check_task(task: str, fn: str) -> None:
    if task not in _TASKS:
        raise ValueError(f"{fn}: `task` must be one of {_TASKS}, got {task!r}.")


def _row_size(task: str) -> int:
    return 6 if task == "go_to_pose" else 5


def _clip_rows(rows: np.ndarray, task: str) -> np.ndarray:
    hi = np.array([GRID_SIZE - 1, GRID_SIZE - 1, NUM_HEADINGS - 1, GRID_SIZE - 1,
                   GRID_SIZE - 1, NUM_HEADINGS - 1][: _row_size(task)])
    return np.clip(rows, 0, hi)


def astar(task: str = "go_to_pose", *, name: str = "astar") -> HostProgram:
    """The A* program as a black-box host program.

    Args:
        task: `"go_to_pose"` (input rows `[x, y, heading, gx, gy, gheading]`) or
            `"collect_wood"` (rows `[x, y, heading, x_w, y_w]`).
        name: program name in error messages.

    Returns:
        A `HostProgram` mapping int `[B, 6]` (or `[B, 5]`) to int32 actions `[B]`.
        One host call per time step for the whole batch; each distinct row is
        planned once (memoised).

    Example:
        >>> prog = astar()
        >>> jax.jit(prog)(jnp.array([[0, 0, 0, 0, 3, 1]])).tolist()
        [0]
    """
    _check_task(task, "astar")
    size = _row_size(task)

    def program(rows: np.ndarray) -> np.ndarray:
        rows = np.asarray(rows)
        if rows.ndim != 2 or rows.shape[1] != size:
            raise ValueError(f"astar({task!r}): rows must be [B, {size}], got {rows.shape}.")
        rows = _clip_rows(np.rint(rows).astype(np.int64), task)
        uniq, inverse = np.unique(rows, axis=0, return_inverse=True)
        acts = np.array([plan(tuple(r), task)[0] for r in uniq.tolist()], np.int32)
        return acts[np.reshape(inverse, (-1,))]

    return host_program(program, (), jnp.int32, name=name)


def _base_successors() -> np.ndarray:
    """`[N, 7]` successor state index of each pose under each action (no obstacle)."""
    out = np.zeros((NUM_STATES, NUM_MOVE_ACTIONS), np.int32)
    for x in range(GRID_SIZE):
        for y in range(GRID_SIZE):
            for h in range(NUM_HEADINGS):
                for a in range(NUM_MOVE_ACTIONS):
                    nx, ny, nh = _succ((x, y, h), a, None)
                    out[_index(x, y, h), a] = _index(nx, ny, nh)
    return out


def _index(x, y, h):
    return (y * GRID_SIZE + x) * NUM_HEADINGS + h


_SUCC = _base_successors()
_POSES = np.array([[x, y, h] for y in range(GRID_SIZE) for x in range(GRID_SIZE)
                   for h in range(NUM_HEADINGS)], np.int32)  # [N, 3], row i is pose i


def _plan_one(row: jax.Array, task: str, iterations: int) -> jax.Array:
    """Pure-JAX first action for one input row `[S]` (see `astar_jax`)."""
    succ = jnp.asarray(_SUCC)
    poses = jnp.asarray(_POSES)
    x, y, h = row[0], row[1], row[2]
    start = _index(x, y, h)
    if task == "go_to_pose":
        goal = (poses[:, 0] == row[3]) & (poses[:, 1] == row[4]) & (poses[:, 2] == row[5])
        at_goal_action = AT_GOAL_ACTION
    else:
        xw, yw = row[3], row[4]
        # Moves into the wood cell leave the agent in place.
        nxt = poses[succ]  # [N, 7, 3]
        into = (nxt[:, :, 0] == xw) & (nxt[:, :, 1] == yw) & (jnp.arange(7) < 4)[None, :]
        succ = jnp.where(into, jnp.arange(NUM_STATES)[:, None], succ)
        dx = jnp.asarray(MOVES, jnp.int32)[poses[:, 2]]  # [N, 2] heading direction
        goal = (poses[:, 0] + dx[:, 0] == xw) & (poses[:, 1] + dx[:, 1] == yw)
        at_goal_action = PICK_ACTION
    big = jnp.int32(10_000)
    dist = jnp.where(goal, 0, big).astype(jnp.int32)

    def relax(_, d):  # min-plus product with the unit-cost edges
        return jnp.minimum(d, 1 + jnp.min(d[succ], axis=1))

    dist = jax.lax.fori_loop(0, iterations, relax, dist)
    # Tie-breaking as `action_order`: rank of each action, x-axis moves first if |dx| > |dy|.
    x_first = jnp.abs(row[3] - x) > jnp.abs(row[4] - y)
    rank = jnp.where(x_first, jnp.array([2, 0, 3, 1, 4, 5, 6]), jnp.array([0, 2, 1, 3, 4, 5, 6]))
    action = jnp.argmin(dist[succ[start]] * 8 + rank).astype(jnp.int32)
    return jnp.where(dist[start] == 0, at_goal_action, action).astype(jnp.int32)


def astar_jax(task: str = "go_to_pose", *, iterations: int = 12) -> Callable[[jax.Array],
                                                                             jax.Array]:
    """Pure-JAX twin of `astar`: the same map `rows [B, S] -> actions [B]` (int32), no callback.

    Distances to the goal set of every pose are computed by `iterations` rounds
    of min-plus relaxation on the 100-state graph (the longest shortest path in
    the 5x5 world has 9 edges: 4 + 4 moves and a rotation; 8 for collect wood,
    so 12 rounds are exact, as the tests check on every state); the action is the
    first action in `action_order` whose successor is one step closer.

    Example:
        >>> astar_jax()(jnp.array([[0, 0, 0, 2, 0, 0]])).tolist()
        [1]
    """
    _check_task(task, "astar_jax")
    size = _row_size(task)
    hi = jnp.asarray([GRID_SIZE - 1, GRID_SIZE - 1, NUM_HEADINGS - 1, GRID_SIZE - 1,
                      GRID_SIZE - 1, NUM_HEADINGS - 1][:size], jnp.int32)

    def program(rows: jax.Array) -> jax.Array:
        rows = jax.lax.stop_gradient(jnp.asarray(rows))
        if rows.ndim != 2 or rows.shape[1] != size:
            raise ValueError(f"astar_jax({task!r}): rows must be [B, {size}], got {rows.shape}.")
        rows = jnp.clip(jnp.round(rows).astype(jnp.int32), 0, hi[None, :])
        return jax.vmap(lambda r: _plan_one(r, task, iterations))(rows)

    return program
