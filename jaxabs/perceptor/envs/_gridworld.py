"""The 5x5 Minecraft-like grid world of the thesis (sec. 4.5.2-4.5.3), Brax `Env` protocol.

Letters: H, W image size (64 x 64 by default), 3 RGB channels.

Two tasks:

- `"go_to_pose"`: the agent must reach a goal pose `[x, y, heading]` drawn at
  reset (goal position different from the start position). Rewards (sec.
  4.5.2.1): -0.5 per step, +1 when a move brings the agent closer (Manhattan)
  to the goal position, +5 the first time it reaches the goal position, +5
  when it stands on it with the goal heading (which ends the episode). The
  optimal mean return is `OPTIMAL_RETURN_GO_TO_POSE` = 11.29 (thesis: about 11.35).
- `"collect_wood"`: a wood block stands on a cell; the agent must face it from
  a neighbouring cell and pick it. The pick succeeds with probability 0.5 when
  the block is directly in front (sec. 4.5.3.1). Rewards: -0.5 per step, +1
  when a move brings the agent closer to the block, +5 for the wood picked
  (which ends the episode).

Actions (int32): 0-3 move north (+y), east (+x), south (-y), west (-x) without
changing the heading (a move off the grid or into the wood block leaves the
agent in place); 4-6 rotate in place by 90, 180, 270 degrees clockwise; 7 pick
(collect wood only). Headings: 0 north, 1 east, 2 south, 3 west.

`state.info["symbols"]` holds the true symbols: `[x, y, heading]` (go to pose)
or `[x, y, heading, x_w, y_w]` (collect wood), int32 with 5, 5, 4, 5, 5
categories (eq. 53-54, 0-based). `state.info["goal"]` is the goal pose `[3]`
(go to pose) or an empty `[0]` array (collect wood): the A* program knows it.
After `done` the state is absorbing (no change, reward 0, `done` stays 1).

References: thesis sec. 4.5.2.1, 4.5.3.1, Fig. 27, 32.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from jaxabs import _validate as _v
from jaxabs.perceptor.envs._gridworld_render import (
    DEFAULT_SPEC,
    GRID_SIZE,
    GridRenderSpec,
    render_grid,
)

__all__ = ["GridWorld", "OPTIMAL_RETURN_GO_TO_POSE", "MOVES", "NUM_HEADINGS"]

NUM_HEADINGS = 4
MOVES = ((0, 1), (1, 0), (0, -1), (-1, 0))
"""`(dx, dy)` of actions 0-3 (north, east, south, west); also the heading directions."""

OPTIMAL_RETURN_GO_TO_POSE = 271.0 / 24.0
"""Exact optimal mean return of go to pose (11.2917; the thesis reports about 11.35)."""

_TASKS = ("go_to_pose", "collect_wood")


class GridWorld(Env):
    """The 2.5D Minecraft-like 5x5 grid world (Brax `Env` protocol, pure JAX).

    Args:
        task: `"go_to_pose"` or `"collect_wood"`.
        max_steps: episode length before truncation (default 12 for go to pose,
            16 for collect wood; optimal paths need at most 9 moves).
        show_goal: draw the goal pose as a red arrow on the ground (go to pose;
            the policy-gradient baseline's way of seeing the goal, sec. 4.5.2.4).
        pick_prob: success probability of a pick with the block in front (0.5).
        render_spec: pixel geometry (64x64 RGB by default).
        observation: `"pixels"` (the 2.5D image `[H, W, 3]`, default) or `"symbols"`
            (one-hot true symbols, then the one-hot goal when `show_goal`, `[D]`; a
            cheap symbolic view for tests and oracles).

    Example:
        >>> env = GridWorld("collect_wood")
        >>> s = env.step(env.reset(jax.random.key(0)), jnp.int32(7))
        >>> s.obs.shape, s.info["symbols"].shape
        ((64, 64, 3), (5,))
    """

    def __init__(self, task: str = "go_to_pose", *, max_steps: int | None = None,
                 show_goal: bool = False, pick_prob: float = 0.5,
                 render_spec: GridRenderSpec = DEFAULT_SPEC, observation: str = "pixels"):
        if not isinstance(task, str) or task not in _TASKS:
            raise ValueError(f"GridWorld: `task` must be one of {_TASKS}, got {task!r}.")
        if max_steps is None:
            max_steps = 12 if task == "go_to_pose" else 16
        if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"GridWorld: `max_steps` must be a positive int, got {max_steps!r}.")
        _v.check_float("GridWorld", "pick_prob", pick_prob)
        _v.check_bool("GridWorld", "show_goal", show_goal)
        if not 0.0 <= pick_prob <= 1.0:
            raise ValueError(f"GridWorld: `pick_prob` must be in [0, 1], got {pick_prob}.")
        if show_goal and task != "go_to_pose":
            raise ValueError("GridWorld: `show_goal` only applies to task='go_to_pose'.")
        if observation not in ("pixels", "symbols"):
            raise ValueError(f"GridWorld: `observation` must be 'pixels' or 'symbols', got "
                             f"{observation!r}.")
        self.observation = observation
        self.task = task
        self.max_steps = max_steps
        self.show_goal = show_goal
        self.pick_prob = float(pick_prob)
        self.render_spec = render_spec

    # Protocol ------------------------------------------------------------------

    @property
    def observation_size(self) -> tuple[int, ...]:
        """`(H, W, 3)` (pixels) or `(D,)` (symbols)."""
        if self.observation == "symbols":
            return (sum(self.symbol_sizes) + (14 if self.show_goal else 0),)
        return self.render_spec.shape

    @property
    def action_size(self) -> int:
        """Number of discrete actions: 7 (go to pose) or 8 (collect wood, with pick)."""
        return 7 if self.task == "go_to_pose" else 8

    @property
    def num_actions(self) -> int:
        return self.action_size

    @property
    def symbol_sizes(self) -> tuple[int, ...]:
        """Categories of each symbol: `(5, 5, 4)` or `(5, 5, 4, 5, 5)`."""
        base = (GRID_SIZE, GRID_SIZE, NUM_HEADINGS)
        return base if self.task == "go_to_pose" else base + (GRID_SIZE, GRID_SIZE)

    @property
    def goal_size(self) -> int:
        """Length of `info["goal"]`: 3 (go to pose) or 0."""
        return 3 if self.task == "go_to_pose" else 0

    @property
    def backend(self) -> str:
        return "jax"

    @property
    def max_episode_steps(self) -> int:
        return self.max_steps

    def render(self, symbols: jax.Array, goal: jax.Array) -> jax.Array:
        """The observation of `symbols` (and `goal` if `show_goal`): `[H, W, 3]` float32.

        With `observation="symbols"`, the one-hot encoding `[D]` instead.
        """
        if self.observation == "symbols":
            parts = [jax.nn.one_hot(symbols[i], n) for i, n in enumerate(self.symbol_sizes)]
            if self.show_goal:
                parts += [jax.nn.one_hot(goal[i], n) for i, n in enumerate((5, 5, 4))]
            return jnp.concatenate(parts).astype(jnp.float32)
        return render_grid(symbols, goal if self.show_goal else None, self.render_spec)

    def reset(self, rng: jax.Array) -> State:
        """Draws the agent's pose, the goal pose or the wood block, uniformly.

        Go to pose: goal position uniform among the 24 cells other than the start,
        goal heading uniform. Collect wood: block uniform among the 24 other cells.
        """
        k_pose, k_other, k_head, k_env = jax.random.split(rng, 4)
        cell = jax.random.randint(k_pose, (), 0, GRID_SIZE * GRID_SIZE)
        heading = jax.random.randint(k_head, (), 0, NUM_HEADINGS)
        # A different cell: offset by 1..24 modulo 25.
        other = jnp.mod(cell + jax.random.randint(k_other, (), 1, GRID_SIZE * GRID_SIZE),
                        GRID_SIZE * GRID_SIZE)
        pose = jnp.stack([cell % GRID_SIZE, cell // GRID_SIZE, heading]).astype(jnp.int32)
        ox, oy = other % GRID_SIZE, other // GRID_SIZE
        if self.task == "go_to_pose":
            g_head = jax.random.randint(jax.random.fold_in(k_head, 1), (), 0, NUM_HEADINGS)
            goal = jnp.stack([ox, oy, g_head]).astype(jnp.int32)
            symbols = pose
        else:
            goal = jnp.zeros((0,), jnp.int32)
            symbols = jnp.concatenate([pose, jnp.stack([ox, oy]).astype(jnp.int32)])
        info = {"symbols": symbols, "goal": goal, "rng": k_env,
                "steps": jnp.zeros((), jnp.int32),
                "reached": jnp.zeros((), jnp.bool_),
                "truncation": jnp.zeros((), jnp.float32)}
        return State(pipeline_state=None, obs=self.render(symbols, goal),
                     reward=jnp.zeros((), jnp.float32), done=jnp.zeros((), jnp.float32),
                     metrics={}, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        """One step under an int action in `[0, action_size)` (see the module doc)."""
        action = jnp.reshape(jnp.asarray(action), ()).astype(jnp.int32)
        info = state.info
        sym, goal = info["symbols"], info["goal"]
        x, y, h = sym[0], sym[1], sym[2]
        moves = jnp.asarray(MOVES, jnp.int32)
        is_move = action < 4
        d = moves[jnp.clip(action, 0, 3)]
        nx = jnp.where(is_move, x + d[0], x)
        ny = jnp.where(is_move, y + d[1], y)
        inside = (nx >= 0) & (nx < GRID_SIZE) & (ny >= 0) & (ny < GRID_SIZE)
        if self.task == "go_to_pose":
            blocked = ~inside
            tx, ty = goal[0], goal[1]
        else:
            tx, ty = sym[3], sym[4]
            blocked = ~inside | ((nx == tx) & (ny == ty))
        nx, ny = jnp.where(blocked, x, nx), jnp.where(blocked, y, ny)
        is_rot = (action >= 4) & (action <= 6)
        nh = jnp.where(is_rot, jnp.mod(h + action - 3, NUM_HEADINGS), h)
        dist0 = jnp.abs(x - tx) + jnp.abs(y - ty)
        dist1 = jnp.abs(nx - tx) + jnp.abs(ny - ty)
        reward = -0.5 + jnp.where(dist1 < dist0, 1.0, 0.0)
        k_pick, k_next = jax.random.split(info["rng"])
        reached = info["reached"]
        if self.task == "go_to_pose":
            at_pos = (nx == tx) & (ny == ty)
            reward = reward + jnp.where(at_pos & ~reached, 5.0, 0.0)
            success = at_pos & (nh == goal[2])
            reward = reward + jnp.where(success, 5.0, 0.0)
            reached = reached | at_pos
            new_sym = jnp.stack([nx, ny, nh]).astype(jnp.int32)
        else:
            facing = (x + moves[h][0] == tx) & (y + moves[h][1] == ty)
            lucky = jax.random.uniform(k_pick) < self.pick_prob
            success = (action == 7) & facing & lucky
            reward = reward + jnp.where(success, 5.0, 0.0)
            new_sym = jnp.stack([nx, ny, nh, tx, ty]).astype(jnp.int32)
        steps = info["steps"] + 1
        trunc = (steps >= self.max_steps) & ~success
        done = success | trunc
        was_done = state.done > 0.5
        new_sym = jnp.where(was_done, sym, new_sym)
        obs = jnp.where(was_done, state.obs, self.render(new_sym, goal))
        new_info = dict(info)
        new_info.update(
            symbols=new_sym, rng=k_next,
            steps=jnp.where(was_done, info["steps"], steps),
            reached=jnp.where(was_done, info["reached"], reached),
            truncation=jnp.where(was_done, info["truncation"], trunc.astype(jnp.float32)))
        return state.replace(
            obs=obs, reward=jnp.where(was_done, 0.0, reward).astype(jnp.float32),
            done=jnp.where(was_done | done, 1.0, 0.0).astype(jnp.float32), info=new_info)
