"""A pure-JAX Pong following Brax's `Env` protocol, observed through stacked pixel frames.

Letters: H frame height, W frame width (both `PongConfig.size`, 32 by default), F stacked
frames (`PongConfig.num_frames`, 4), S = 6 true-state symbols.

Written here because gymnax is not a dependency: a faithful small Atari Pong. Two vertical
paddles (the opponent on the left, the agent on the right), a ball that bounces off the top
and bottom walls and leaves with an angle set by where it hits a paddle (as in Atari Pong),
and a built-in opponent AI that follows the ball with limited speed, aiming at a random
point of its paddle for every return. A point is won when the ball passes the other
paddle; the game ends when one side has `points_to_win` (21) points. The score of a game is
the agent's points minus the opponent's, in `[-21, 21]` (Atari Pong's score).

Conventions (pixel units, `y` grows downwards, pixel `(r, c)` covers `[c, c+1) x [r, r+1)`):

- `state.info["symbols"]` is the true state `[agent_y, opponent_y, ball_x, ball_y,
  ball_vx, ball_vy]` (float32 `[6]`; paddle positions are their centres);
- actions are ALE's `NOOP, RIGHT, LEFT` = `0, 1, 2`, i.e. the thesis's `move(0)`,
  `move(1)`, `move(-1)`: the agent's paddle moves by `theta * paddle_speed`
  (`action_theta(a)`);
- an agent step is `frame_skip` (2) physics frames with the action repeated, as in Atari
  DQN; reward is +1 when the agent wins a point, -1 when it loses one;
- `state.info["score"]` is `[agent_points, opponent_points]` (int32);
- `done` when a side reaches `points_to_win` or after `max_steps`; after `done` the state is
  absorbing (reward 0, nothing moves);
- `state.obs` is the stack of the last F frames `[H, W, F]` float32 (newest last).

References: thesis sec. 5.5.2 (Fig. 42), the ATARI Pong experiment.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jaxabs import _validate as _v

try:  # Brax's protocol classes when Brax is installed (it is a jaxabs dependency) ...
    from brax.envs.base import Env, State
except ImportError:  # ... and the same protocol where it is not (e.g. a bare GPU image).
    import abc
    from typing import Any

    from flax import struct

    @struct.dataclass
    class State:  # noqa: D101 (Brax's `State` fields)
        pipeline_state: Any
        obs: Any
        reward: Any
        done: Any
        metrics: dict = struct.field(default_factory=dict)
        info: dict = struct.field(default_factory=dict)

    class Env(abc.ABC):  # noqa: D101 (Brax's `Env` protocol)
        @abc.abstractmethod
        def reset(self, rng): ...

        @abc.abstractmethod
        def step(self, state, action): ...

        @property
        def unwrapped(self):
            return self


__all__ = ["PongConfig", "Pong", "action_theta", "dynamics", "render_frame", "paddle_top",
           "NUM_ACTIONS", "THETAS", "OPPONENT_VALUE", "AGENT_VALUE", "BALL_VALUE"]


# ---- the renderer ------------------------------------------------------------
# A jitted pixel renderer of Pong frames, Atari style (no anti-aliasing).
#
# Letters: H frame height, W frame width (both `PongConfig.size`).
#
# Each object is drawn at integer pixels, as on the Atari: a paddle of length L centred at
# `y` covers rows `floor(y - L/2 + 1/2) ... + L - 1` of its column, the 1-pixel ball covers
# pixel `(floor(ball_y), floor(ball_x))` (nothing when it is outside the court). Objects
# have distinct grey levels (`OPPONENT_VALUE`, `AGENT_VALUE`, `BALL_VALUE`) composed with
# `max`, so the detectors can tell them apart, and the centre of each drawn object is within
# half a pixel of the true position.
#
# References: thesis sec. 5.5.2 (Fig. 42).

OPPONENT_VALUE = 0.5
AGENT_VALUE = 0.75
BALL_VALUE = 1.0


def paddle_top(y: jax.Array, length: int) -> jax.Array:
    """First row (int32) of a paddle of `length` pixels centred at `y`."""
    return jnp.floor(y - 0.5 * length + 0.5).astype(jnp.int32)


def render_frame(symbols: jax.Array, config: PongConfig) -> jax.Array:
    """Renders one frame.

    Args:
      symbols: `[6]` true state `[agent_y, opponent_y, ball_x, ball_y, vx, vy]`
        (velocities are not drawn).
      config: the game's `PongConfig` (frame size, paddle length and columns).

    Returns:
      `[H, W]` float32 frame, 0 background, `OPPONENT_VALUE` / `AGENT_VALUE` paddles,
      `BALL_VALUE` ball.
    """
    n, length = config.size, config.paddle_length
    rows = jnp.arange(n, dtype=jnp.int32)[:, None]  # [H, 1]
    cols = jnp.arange(n, dtype=jnp.int32)[None, :]  # [1, W]

    def paddle(y, col, value):
        top = paddle_top(y, length)
        on = (rows >= top) & (rows < top + length) & (cols == col)
        return jnp.where(on, value, 0.0)

    bx, by = symbols[2], symbols[3]
    inside = (bx >= 0) & (bx < n) & (by >= 0) & (by < n)
    ball = (rows == jnp.floor(by).astype(jnp.int32)) & (cols == jnp.floor(bx).astype(jnp.int32))
    frame = jnp.maximum(
        paddle(symbols[0], config.agent_col, AGENT_VALUE),
        paddle(symbols[1], config.opponent_col, OPPONENT_VALUE),
    )
    frame = jnp.maximum(frame, jnp.where(ball & inside, BALL_VALUE, 0.0))
    return frame.astype(jnp.float32)


# ---- the environment ---------------------------------------------------------

NUM_ACTIONS = 3
# theta of move(theta) per action index: NOOP, RIGHT (move(1)), LEFT (move(-1)).
THETAS = (0.0, 1.0, -1.0)


@dataclasses.dataclass(frozen=True)
class PongConfig:
    """Static settings of the game (hashable; changing one recompiles).

    Attributes:
      size: frame height and width in pixels (the court).
      num_frames: frames stacked in the observation.
      frame_skip: physics frames per agent step, the action repeated (Atari DQN's frame
        skip); the observation stacks the frames at the agent's steps.
      paddle_length: paddle length in pixels (rendered as that many rows).
      paddle_speed: agent paddle speed (pixels per step at `|theta| = 1`).
      opponent_speed: the opponent AI's maximum speed (pixels per step).
      ball_speed: horizontal ball speed (pixels per step).
      max_vy: vertical ball speed after a hit at the very end of a paddle.
      serve_vy: serves leave with `vy` uniform in `[-serve_vy, serve_vy]`.
      speedup: the ball's horizontal speed is multiplied by this at every paddle hit...
      max_ball_speed: ...up to this (a serve starts again at `ball_speed`).
      points_to_win: points that end a game.
      max_steps: steps after which a game is truncated.
      opponent_col / agent_col: the paddles' pixel columns.
    """

    size: int = 32
    num_frames: int = 4
    frame_skip: int = 2
    paddle_length: int = 5
    paddle_speed: float = 1.0
    opponent_speed: float = 0.5
    ball_speed: float = 1.0
    max_vy: float = 1.5
    serve_vy: float = 0.5
    speedup: float = 1.1
    max_ball_speed: float = 2.0
    points_to_win: int = 21
    max_steps: int = 10_000

    @property
    def opponent_col(self) -> int:
        return 2

    @property
    def agent_col(self) -> int:
        return self.size - 3

    @property
    def half(self) -> float:
        return 0.5 * self.paddle_length


def action_theta(action: jax.Array) -> jax.Array:
    """`theta` of `move(theta)` for action indices (0 -> 0, 1 -> 1, 2 -> -1), float32."""
    return jnp.asarray(THETAS, jnp.float32)[action]


def _raw_key(key: jax.Array) -> jax.Array:
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key


def _serve(key: jax.Array, cfg: PongConfig) -> jax.Array:
    """`[ball_x, ball_y, vx, vy]` of a serve from the centre line in a random direction."""
    k_y, k_vy, k_dir = jax.random.split(key, 3)
    n = float(cfg.size)
    y = jax.random.uniform(k_y, (), jnp.float32, 0.25 * n, 0.75 * n)
    vy = jax.random.uniform(k_vy, (), jnp.float32, -cfg.serve_vy, cfg.serve_vy)
    direction = jnp.where(jax.random.bernoulli(k_dir), 1.0, -1.0).astype(jnp.float32)
    return jnp.stack([jnp.float32(0.5 * n), y, direction * cfg.ball_speed, vy])


def _paddle_hit(bx, by, vx, vy, nbx, paddle_y, face, sign, cfg):
    """Ball crossing a paddle's face this step: `(hit, new_x, new_y, new_vx, new_vy)`.

    `face` is the x the ball's leading edge touches; `sign` is +1 for the agent (ball moving
    right), -1 for the opponent. The crossing point is interpolated along the step.
    """
    edge = face - 0.5 * sign  # ball centre x at contact
    crossing = (sign * vx > 0) & (sign * (bx - edge) <= 0) & (sign * (nbx - edge) > 0)
    frac = jnp.where(crossing, (edge - bx) / jnp.where(vx == 0, 1.0, vx), 0.0)
    y_hit = jnp.clip(by + frac * vy, 0.5, cfg.size - 0.5)
    offset = y_hit - paddle_y
    reach = cfg.half + 0.5
    hit = crossing & (jnp.abs(offset) <= reach)
    new_vy = cfg.max_vy * jnp.clip(offset / reach, -1.0, 1.0)
    rest = 1.0 - frac
    new_vx = -sign * jnp.minimum(jnp.abs(vx) * cfg.speedup, cfg.max_ball_speed)
    new_x = edge + rest * new_vx
    new_y = y_hit + rest * new_vy
    return hit, new_x, new_y, new_vx, new_vy


def _reflect_walls(y, vy, cfg):
    lo, hi = 0.5, cfg.size - 0.5
    y1 = jnp.where(y < lo, 2 * lo - y, y)
    vy1 = jnp.where(y < lo, -vy, vy)
    y2 = jnp.where(y1 > hi, 2 * hi - y1, y1)
    vy2 = jnp.where(y1 > hi, -vy1, vy1)
    return jnp.clip(y2, lo, hi), vy2


def dynamics(symbols: jax.Array, aim: jax.Array, theta: jax.Array, key: jax.Array,
             cfg: PongConfig) -> tuple[jax.Array, jax.Array, jax.Array]:
    """One step of the game's physics.

    Args:
      symbols: `[6]` true state `[agent_y, opponent_y, ball_x, ball_y, vx, vy]`.
      aim: `[]` the opponent's aim offset (where on its paddle it tries to meet the ball).
      theta: `[]` the agent's `move(theta)` parameter.
      key: raw PRNG key for a possible serve and the opponent's next aim.
      cfg: game settings.

    Returns:
      `(symbols [6], aim [], point [])` with `point` +1 / -1 / 0 (agent won / lost / none).
    """
    ay, oy, bx, by, vx, vy = (symbols[i] for i in range(6))
    lo, hi = cfg.half, cfg.size - cfg.half
    ay = jnp.clip(ay + jnp.clip(theta, -1.0, 1.0) * cfg.paddle_speed, lo, hi)
    target = by + aim
    oy = jnp.clip(oy + jnp.clip(target - oy, -cfg.opponent_speed, cfg.opponent_speed), lo, hi)

    nbx, nby = bx + vx, by + vy
    hit_a, xa, ya, vxa, vya = _paddle_hit(bx, by, vx, vy, nbx, ay, float(cfg.agent_col), 1.0,
                                          cfg)
    hit_o, xo, yo, vxo, vyo = _paddle_hit(bx, by, vx, vy, nbx, oy,
                                          float(cfg.opponent_col + 1), -1.0, cfg)
    nbx = jnp.where(hit_a, xa, jnp.where(hit_o, xo, nbx))
    nby = jnp.where(hit_a, ya, jnp.where(hit_o, yo, nby))
    nvx = jnp.where(hit_a, vxa, jnp.where(hit_o, vxo, vx))
    nvy = jnp.where(hit_a, vya, jnp.where(hit_o, vyo, vy))
    nby, nvy = _reflect_walls(nby, nvy, cfg)

    point = jnp.where(nbx > cfg.size, -1.0, jnp.where(nbx < 0.0, 1.0, 0.0)).astype(jnp.float32)
    k_serve, k_aim = jax.random.split(key)
    serve = _serve(k_serve, cfg)
    ball = jnp.stack([nbx, nby, nvx, nvy])
    ball = jnp.where(point != 0, serve, ball)
    new_aim = jax.random.uniform(k_aim, (), jnp.float32, -cfg.half, cfg.half)
    aim = jnp.where(hit_a | (point != 0), new_aim, aim)
    return jnp.concatenate([jnp.stack([ay, oy]), ball]).astype(jnp.float32), aim, point


class Pong(Env):
    """Pong in pure JAX (Brax `Env` protocol) with pixel observations.

    Example:
      >>> env = Pong()
      >>> s = env.reset(jax.random.key(0))
      >>> s = env.step(s, jnp.int32(1))  # move(1)
      >>> s.obs.shape, s.info["symbols"].shape
      ((32, 32, 4), (6,))
    """

    def __init__(self, config: PongConfig = PongConfig()):
        if not isinstance(config, PongConfig):
            raise TypeError(f"Pong: `config` must be a PongConfig, got {type(config).__name__}.")
        for f in dataclasses.fields(config):  # every field typed, finite and positive
            value = getattr(config, f.name)
            if f.type == "int":
                _v.check_int("Pong", f"config.{f.name}", value, min=1)
            elif f.type == "float":
                _v.check_float("Pong", f"config.{f.name}", value, min=0, min_open=True)
        if config.size < 12:
            raise ValueError(f"Pong: `config.size` must be >= 12, got {config.size}.")
        self.config = config

    def render(self, symbols: jax.Array) -> jax.Array:
        """The `[H, W]` frame of a true state `[6]` (see `render_frame`)."""
        return render_frame(symbols, self.config)

    def reset(self, rng: jax.Array) -> State:
        """Paddles centred, a serve in a random direction. Returns a Brax `State`."""
        cfg = self.config
        k_serve, k_aim, k_next = jax.random.split(rng, 3)
        centre = jnp.float32(0.5 * cfg.size)
        symbols = jnp.concatenate([jnp.stack([centre, centre]), _serve(k_serve, cfg)])
        frame = self.render(symbols)
        obs = jnp.repeat(frame[:, :, None], cfg.num_frames, axis=2)
        info = {
            "symbols": symbols,
            "aim": jax.random.uniform(k_aim, (), jnp.float32, -cfg.half, cfg.half),
            "score": jnp.zeros((2,), jnp.int32),
            "steps": jnp.zeros((), jnp.int32),
            "key": _raw_key(k_next),
        }
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=None, obs=obs, reward=zero, done=zero, metrics={}, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        """One step under `action` (int `[]`: 0 NOOP, 1 move(1), 2 move(-1))."""
        return self.step_move(state, action_theta(jnp.reshape(action, ()).astype(jnp.int32)))

    def step_move(self, state: State, theta: jax.Array) -> State:
        """One step of the action `move(theta)` for any real `theta []` (clipped to [-1, 1]).

        `step(state, a)` is `step_move(state, action_theta(a))`; programs emitting
        `move(theta)` with a continuous theta play through this.
        """
        cfg = self.config
        was_done = state.done > 0.5
        info = state.info
        key, *k_frames = jax.random.split(info["key"], cfg.frame_skip + 1)
        theta = jnp.reshape(theta, ()).astype(jnp.float32)
        symbols, aim, score = info["symbols"], info["aim"], info["score"]
        point = jnp.zeros((), jnp.float32)
        for k_frame in k_frames:  # frame skip: the action is repeated (static unroll)
            over = jnp.max(score) >= cfg.points_to_win
            sym2, aim2, pt = dynamics(symbols, aim, theta, k_frame, cfg)
            symbols = jnp.where(over, symbols, sym2)
            aim = jnp.where(over, aim, aim2)
            pt = jnp.where(over, 0.0, pt)
            point = point + pt
            score = score + jnp.stack([pt > 0, pt < 0]).astype(jnp.int32)
        steps = info["steps"] + 1
        done = (jnp.max(score) >= cfg.points_to_win) | (steps >= cfg.max_steps)
        frame = self.render(symbols)
        obs = jnp.concatenate([state.obs[:, :, 1:], frame[:, :, None]], axis=2)

        def keep(old, new):
            return jnp.where(was_done, old, new)

        new_info = dict(info)
        new_info.update(
            symbols=keep(info["symbols"], symbols),
            aim=keep(info["aim"], aim),
            score=keep(info["score"], score),
            steps=keep(info["steps"], steps),
            key=key,
        )
        return state.replace(
            obs=keep(state.obs, obs),
            reward=jnp.where(was_done, 0.0, point).astype(jnp.float32),
            done=jnp.where(was_done | done, 1.0, 0.0).astype(jnp.float32),
            info=new_info,
        )

    @property
    def observation_size(self) -> tuple[int, int, int]:
        """Observation shape `(H, W, F)`."""
        return (self.config.size, self.config.size, self.config.num_frames)

    @property
    def action_size(self) -> int:
        """Number of discrete actions (NOOP, RIGHT = move(1), LEFT = move(-1))."""
        return NUM_ACTIONS

    @property
    def backend(self) -> str:
        return "jax"
