"""Symbol detectors: the positions of the paddles and the ball, found in one frame.

Letters: H frame height, W frame width, B batch.

Each object has its own grey level in the rendered frames (`_render`), so a detector is a
mask of the pixels at that level and the mean of the masked pixel centres. Pure JAX:
jittable and vmappable, no host round trip.

References: thesis sec. 5.5.2 ("positions which are extracted from each frame by a
predefined detector").
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxabs.pimachine.pong._render import AGENT_VALUE, BALL_VALUE, OPPONENT_VALUE

__all__ = ["Detection", "detect", "SYMBOL_NAMES"]

# Names of the detected symbols, the memory variables of the pi-machine traces.
SYMBOL_NAMES = ("agent", "opponent", "ball-x", "ball-y")
_TOL = 0.05


class Detection(NamedTuple):
    """Detected symbols of one frame (add a leading `[B]` / `[T]` under vmap)."""

    positions: jax.Array  # [4] float32: agent_y, opponent_y, ball_x, ball_y (pixels)
    visible: jax.Array  # [3] bool: agent, opponent, ball found in the frame


def _centroid(mask: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    h, w = mask.shape
    m = mask.astype(jnp.float32)
    count = jnp.sum(m)
    safe = jnp.maximum(count, 1.0)
    r = (jnp.arange(h, dtype=jnp.float32) + 0.5)[:, None]
    c = (jnp.arange(w, dtype=jnp.float32) + 0.5)[None, :]
    y = jnp.sum(m * r) / safe
    x = jnp.sum(m * c) / safe
    return x, y, count > 0


def detect(frame: jax.Array) -> Detection:
    """Finds the agent's paddle, the opponent's paddle and the ball in a frame.

    Args:
      frame: `[H, W]` float frame (or `[H, W, F]`: the newest frame, last, is used).

    Returns:
      A `Detection`. Positions are pixel-centre means of each object's pixels: within half
      a pixel of the true state for the paddles (its vertical centre) and the ball. An
      object that is not visible (the ball after a miss) gets position 0 and
      `visible = False`; `pong.make_trace` carries the last seen position forward.

    Example:
      >>> env = Pong()
      >>> s = env.reset(jax.random.key(0))
      >>> d = detect(s.obs)
      >>> d.positions.shape
      (4,)
    """
    frame = jnp.asarray(frame)
    if frame.ndim == 3:
        frame = frame[:, :, -1]
    if frame.ndim != 2:
        raise ValueError(f"detect: `frame` must be [H, W] or [H, W, F], got shape {frame.shape}.")
    _, ay, a_ok = _centroid(jnp.abs(frame - AGENT_VALUE) < _TOL)
    _, oy, o_ok = _centroid(jnp.abs(frame - OPPONENT_VALUE) < _TOL)
    bx, by, b_ok = _centroid(jnp.abs(frame - BALL_VALUE) < _TOL)
    pos = jnp.stack([ay, oy, bx, by]).astype(jnp.float32)
    return Detection(positions=pos, visible=jnp.stack([a_ok, o_ok, b_ok]))
