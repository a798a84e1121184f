"""A jitted pixel renderer of Pong frames, Atari style (no anti-aliasing).

Letters: H frame height, W frame width (both `PongConfig.size`).

Each object is drawn at integer pixels, as on the Atari: a paddle of length L centred at
`y` covers rows `floor(y - L/2 + 1/2) ... + L - 1` of its column, the 1-pixel ball covers
pixel `(floor(ball_y), floor(ball_x))` (nothing when it is outside the court). Objects
have distinct grey levels (`OPPONENT_VALUE`, `AGENT_VALUE`, `BALL_VALUE`) composed with
`max`, so the detectors can tell them apart, and the centre of each drawn object is within
half a pixel of the true position.

References: thesis sec. 5.5.2 (Fig. 42).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

if TYPE_CHECKING:
    from jaxabs.pimachine.pong._env import PongConfig

__all__ = ["render_frame", "paddle_top", "OPPONENT_VALUE", "AGENT_VALUE", "BALL_VALUE"]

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
